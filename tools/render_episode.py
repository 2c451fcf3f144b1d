#!/usr/bin/env python3
"""Render one episode of a policy to a GIF (or MP4 if imageio-ffmpeg is installed).

    python tools/render_episode.py --policy ppo:models/paper-e1/model.zip --seed 2000000000 --out e1.gif
    python tools/render_episode.py --policy mpc:3,0.5,2 --drivers aggressive --stop-and-go 0.5 --out mpc.gif

Policies are those of ``densesumo evaluate`` (ppo:PATH, mpc:S,CF,CM, mpc-paper:S,CF,CM, rule, rule:sumo,
random, scripted). Frames are drawn from the env's public snapshot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="scripted")
    p.add_argument("--seed", type=int, default=2_000_000_000)
    p.add_argument("--lanes", type=int, default=3)
    p.add_argument("--n-vehicles", type=int, default=60)
    p.add_argument("--drivers", default="mixed")
    p.add_argument("--stop-and-go", type=float, default=0.0)
    p.add_argument("--gap-min", type=float, default=0.5)
    p.add_argument("--out", type=Path, default=Path("episode.gif"))
    p.add_argument("--fps", type=int, default=10, help="frames per second (5 = real time)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--aligned", action="store_true",
                   help="end on the training success rule (aligned in the lane for 5 s: |t| ≤ 0.5 m, "
                        "|φ| ≤ 10°) instead of the paper's lane-tag rule, to show the whole merge")
    args = p.parse_args(argv)
    if args.out.exists() and not args.force:
        p.error(f"{args.out} exists: choose another --out or pass --force")
    from densesumo.errors import UserError
    from densesumo.evaluation.video import render_episode

    try:
        info = render_episode(args.policy, args.seed, args.out, fps=args.fps, aligned=args.aligned,
                              lanes=args.lanes, n_vehicles=args.n_vehicles, drivers=args.drivers,
                              stop_and_go=args.stop_and_go, gap_min=args.gap_min)
    except UserError as exc:
        p.error(str(exc))
    print(f"{info['outcome']} after {info['steps']} steps ({info['steps'] * 0.2:.1f} s); wrote {args.out} "
          f"({info['frames']} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
