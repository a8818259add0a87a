"""Social foraging through a narrow corridor (paper Fig. 4).

Runs corridor in the ideal model and the physical model (LQR and PID) on the
same seed, and writes under --out (default results/corridor) a report, figures,
metrics, trajectories and videos per scenario, and an index (README.md):

    python scripts/corridor.py [--out DIR] [--controller lqr|pid|se3|both] [--seed N]
        [--no-video] [--size 1280x720] [--fps 30] [--speed X] [--help]

See swarm_mj/studies/experiments.py for the layout of the output.
"""

from swarm_mj.cli.experiments import main

if __name__ == "__main__":
    raise SystemExit(main("corridor"))
