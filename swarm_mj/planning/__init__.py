"""The paper's planning layer: discrete-time integrator agents on (N, 3) arrays.

Pure numpy (and scipy for graph components); nothing here imports MuJoCo.
One idea per module:

- `topology`     communication graph from a range, connectivity
- `leader`       leader selection, switching, hand-over and re-election
- `consensus`    aggregation (eq 3-4) and displacement-based formation consensus
- `newton`       the paper's formation control (eq 5-21)
- `repulsion`    inter-agent and obstacle repulsion (eq 14-18)
- `obstacles`    nearest points on boxes and vertical cylinders
- `formations`   formation patterns for any N
- `trajectories` leader references for tracking, goal and aggregation missions
- `planner`      one planner iteration wiring all of the above
"""
