"""Learning a formation policy in the ideal model, then flying it in the
physical one, through swarm_mj's PettingZoo environment (docs/rl.md):

    python examples/rl_formation.py [--generations 20] [--population 24] [--out results/rl]

The policy is linear and shared by every agent: its action (the waypoint's
displacement, m) is W f, clipped to the action space, from the agent's local
features f: its place relative to it (where the leader target and its slot
put it), the relative position of its nearest linked neighbour (zero if none),
and 1. W (3 x 7) is learnt by the cross-entropy method (Rubinstein and
Kroese, "The Cross-Entropy Method", 2004; as in Szita and Lorincz, "Learning
Tetris Using the Noisy Cross-Entropy Method", Neural Computation 2006): each
generation draws a population of W from a diagonal Gaussian, scores each on
the same few `formation-square` episodes in the ideal model (the return: the
env's reward summed over agents and iterations), and refits the Gaussian to
the best fifth, with a little noise added so that it does not collapse early.
numpy only; a few minutes at most on 2 cores.

The learnt policy is then flown on unseen seeds in both models, beside the
built-in consensus method on the same seeds: the return, the final formation
error and the collisions of each, and the ideal-against-physical gap. The
figure (learning_curve.png) and report.json go to --out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

SCENARIO = "formation-square"
FEATURES = 7  # place (3), nearest neighbour (3), 1
ELITE_SHARE = 0.2
EXTRA_NOISE = 0.05  # added to the refitted standard deviation (Szita and Lorincz)
TRAIN_ITERATIONS = 80
EVAL_ITERATIONS = 80


def features(obs: np.ndarray) -> np.ndarray:
    """(A, 7) policy features from the env's (A, D) local observations
    (docs/rl.md: own place relative to the agent at columns 10-12, the
    nearest neighbour's relative position at 13-15)."""
    return np.column_stack([obs[:, 10:13], obs[:, 13:16], np.ones(len(obs))])


def act(weights: np.ndarray, obs: dict, bound: float) -> dict:
    """Every live agent's action: W f, clipped to +-bound per axis."""
    names = list(obs)
    moves = np.clip(features(np.stack([obs[a] for a in names])) @ weights.T, -bound, bound)
    return dict(zip(names, moves, strict=True))


def episode(env, policy, seed: int) -> float:
    """The return of one episode: rewards summed over agents and iterations."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while env.agents:
        obs, rewards, _, _, _ = env.step(policy(obs))
        total += sum(rewards.values())
    return total


def train(generations: int, population: int, seeds: list[int], rng: np.random.Generator):
    """The cross-entropy method: (the mean W, per-generation mean and elite returns)."""
    from swarm_mj.env import parallel_env

    env = parallel_env(SCENARIO, "ideal", overrides={"iterations": TRAIN_ITERATIONS})
    bound = env.task.max_step
    mean, std = np.zeros((3, FEATURES)), np.full((3, FEATURES), 0.5)
    elite = max(2, round(ELITE_SHARE * population))
    curve = []
    for g in range(generations):
        draws = mean + std * rng.standard_normal((population, 3, FEATURES))
        # Every candidate of a generation on the same episodes (common random numbers).
        episode_seeds = [seeds[(g * 2 + i) % len(seeds)] for i in range(2)]
        returns = np.array(
            [
                np.mean([episode(env, lambda o, w=w: act(w, o, bound), s) for s in episode_seeds])
                for w in draws
            ]
        )
        best = draws[np.argsort(returns)[-elite:]]
        mean, std = best.mean(axis=0), best.std(axis=0) + EXTRA_NOISE
        curve.append((float(returns.mean()), float(np.sort(returns)[-elite:].mean())))
        print(
            f"generation {g + 1:2d}/{generations}: mean return {curve[-1][0]:8.2f}, "
            f"elite {curve[-1][1]:8.2f}",
            file=sys.stderr,
            flush=True,
        )
    env.close()
    return mean, curve


def evaluate(weights: np.ndarray, seeds: list[int]) -> dict:
    """The learnt policy and the built-in consensus method on `seeds`, both models."""
    from dataclasses import replace

    import swarm_mj
    from swarm_mj.env import parallel_env

    out = {}
    for model in ("ideal", "physical"):
        env = parallel_env(SCENARIO, model, overrides={"iterations": EVAL_ITERATIONS})
        bound = env.task.max_step
        rows = []
        for seed in seeds:
            ret = episode(env, lambda o, b=bound: act(weights, o, b), seed)
            m = env.task.result().metrics
            flown = env.task.scenario
            builtin = swarm_mj.simulate(
                flown.replace(planner=replace(flown.planner, method="consensus")), model
            ).metrics
            rows.append(
                {
                    "seed": seed,
                    "return": ret,
                    "formation_error_final": m["formation_error_final"],
                    "collisions": m["collisions"]["agent_agent"]
                    + m["collisions"]["agent_obstacle"]
                    + m["collisions"]["ground"],
                    "consensus_formation_error_final": builtin["formation_error_final"],
                }
            )
        env.close()
        out[model] = rows
    return out


def plot(curve, evaluation, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    g = np.arange(1, len(curve) + 1)
    a.plot(g, [c[0] for c in curve], "o-", label="population mean")
    a.plot(g, [c[1] for c in curve], "s-", label="elite mean")
    a.set(xlabel="generation", ylabel="episode return (ideal model)", title="Learning")
    a.xaxis.get_major_locator().set_params(integer=True)
    a.grid(alpha=0.3)
    a.legend()
    models = ("ideal", "physical")

    def mean(key):
        return [np.mean([r[key] for r in evaluation[m]]) for m in models]

    learnt, builtin = mean("formation_error_final"), mean("consensus_formation_error_final")
    x = np.arange(2)
    b.bar(x - 0.18, learnt, 0.36, label="learnt linear policy")
    b.bar(x + 0.18, builtin, 0.36, label="built-in consensus")
    b.set_xticks(x, models)
    b.set(ylabel="final formation error", title=f"Unseen seeds ({len(evaluation['ideal'])})")
    b.grid(alpha=0.3, axis="y")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--population", type=int, default=24)
    parser.add_argument("--seed", type=int, default=0, help="the method's own draws")
    parser.add_argument("--eval-seeds", type=int, default=5, help="unseen seeds 1000, 1001, ...")
    parser.add_argument("--out", type=Path, default=Path("results/rl"))
    args = parser.parse_args(argv)
    if args.generations < 1 or args.population < 4 or args.eval_seeds < 1:
        parser.error("--generations >= 1, --population >= 4 and --eval-seeds >= 1")
    start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    weights, curve = train(args.generations, args.population, list(range(20)), rng)
    evaluation = evaluate(weights, list(range(1000, 1000 + args.eval_seeds)))
    summary = {}
    for model, rows in evaluation.items():
        summary[model] = {
            key: float(np.mean([r[key] for r in rows]))
            for key in ("return", "formation_error_final", "consensus_formation_error_final")
        }
        summary[model]["collisions"] = int(sum(r["collisions"] for r in rows))
    gap = summary["physical"]["formation_error_final"] - summary["ideal"]["formation_error_final"]
    args.out.mkdir(parents=True, exist_ok=True)
    report = {
        "scenario": SCENARIO,
        "weights": weights.tolist(),
        "curve": curve,
        "evaluation": evaluation,
        "summary": summary,
        "ideal_physical_gap": gap,
        "wall_s": time.perf_counter() - start,
    }
    (args.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    plot(curve, evaluation, args.out / "learning_curve.png")
    print("| model | return | final formation error | consensus's | collisions |")
    print("|---|---|---|---|---|")
    for model, s in summary.items():
        print(
            f"| {model} | {s['return']:.2f} | {s['formation_error_final']:.4f} "
            f"| {s['consensus_formation_error_final']:.4f} | {s['collisions']} |"
        )
    print(f"ideal-against-physical gap (final formation error): {gap:+.4f}")
    print(f"{report['wall_s']:.0f} s; wrote {args.out / 'learning_curve.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
