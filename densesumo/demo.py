"""``densesumo demo`` (``make demo``): the shipped E1 policy, the best MPC and the rule-based ego on a
small ``paper-tables`` run (10 episodes per cell), with the paper's numbers beside ours.

    densesumo demo [--episodes 10] [--workers 2] [--out results/demo]

Writes the report to ``--out`` (a fresh ``results/demo-<time>`` folder by default, so an earlier demo's
results are never overwritten) and renders one episode of the PPO policy to a GIF there.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from densesumo.paths import output_root, shipped

SHIPPED_E1 = shipped("models/paper-e1/model.zip")


def merging_seed(rows_csv: Path, policy: str, tries: int = 30) -> int:
    """A seed on which ``policy`` merges (strict success) in E1 with mixed drivers: from the demo's own rows,
    else the first of the next evaluation seeds it succeeds on (the first one if none)."""
    import csv

    from densesumo.seeds import eval_seeds

    with rows_csv.open(newline="") as f:
        for r in csv.DictReader(f):
            if r["policy"] == policy and r["cell"].startswith("E1/mixed/") and r["strict_success"] == "True":
                return int(r["seed"])
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import env_options, make_policy, run_episode

    pol = make_policy(policy)
    env = DenseMergeEnv(**env_options(pol), end_rule="strict")
    try:
        for seed in eval_seeds(tries):
            if run_episode(pol, env, seed)["strict_success"]:
                return seed
    finally:
        env.close()
    return eval_seeds(1)[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    out = args.out or output_root() / "results" / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    if SHIPPED_E1.is_file():
        ppo = f"ppo:{SHIPPED_E1}"
    else:
        print(f"no shipped policy at {SHIPPED_E1}; using the scripted gap seeker instead", flush=True)
        ppo = "scripted"
    from densesumo.evaluation import cli
    from densesumo.evaluation.sweep import best_variant

    t0 = time.time()
    # the best E1 variant of our MPC sweep (results/mpc_sweep/sweep.csv); the paper's E1 best was MPC(3, 0.5, 2)
    rc = cli.main(["--policies", ppo, best_variant("E1"), "rule", "--experiment", "paper-tables",
                   "--episodes", str(args.episodes), "--workers", str(args.workers), "--out", str(out)])
    if rc:
        return rc
    gif = out / "ppo_merge.gif"
    if not gif.exists():
        from densesumo.evaluation.video import render_episode

        seed = merging_seed(out / "episodes.csv", ppo)
        info = render_episode(ppo, seed, gif, aligned=True)
        print(f"rendered episode {seed} of {ppo} (E1, mixed): {info['outcome']} after {info['steps'] * 0.2:.1f} s")
    print(f"\ndemo done in {time.time() - t0:.0f}s: tables in {out / 'report.md'}, a merge in {gif}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
