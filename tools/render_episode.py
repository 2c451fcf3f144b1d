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

import numpy as np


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
    if args.fps < 1:
        p.error(f"--fps {args.fps}: must be at least 1")
    if args.out.exists() and not args.force:
        p.error(f"{args.out} exists: choose another --out or pass --force")
    if args.out.suffix.lower() not in (".gif", ".mp4"):
        p.error("--out must end in .gif or .mp4")
    from densesumo.env import DenseMergeEnv
    from densesumo.policy import make_policy
    from densesumo.render import render_frame

    policy = make_policy(args.policy)
    from training.presets import ALIGNED

    extra = ALIGNED if args.aligned else {}
    env = DenseMergeEnv(lanes=args.lanes, n_vehicles=args.n_vehicles, drivers=args.drivers,
                        stop_and_go=args.stop_and_go, gap_min=args.gap_min, control=policy.control, **extra)
    try:
        policy.reset(args.seed)
        obs, _ = env.reset(seed=args.seed)
        title = f"{policy.name}  seed {args.seed}  {args.drivers}  {'E2' if args.stop_and_go else 'E1'}"
        frames = [render_frame(env.snapshot(), title)]
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs, env))
            frames.append(render_frame(env.snapshot(), title))
            if term or trunc:
                break
    finally:
        env.close()
    frames += [frames[-1]] * args.fps  # hold the last frame a second
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.suffix.lower() == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for f in frames]
        imgs[0].save(args.out, save_all=True, append_images=imgs[1:], duration=int(1000 / args.fps), loop=0)
    else:
        try:
            import imageio.v2 as imageio
        except ImportError:
            p.error("MP4 needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg); use .gif")
        imageio.mimwrite(args.out, [np.asarray(f) for f in frames], fps=args.fps)
    print(f"{info['outcome']} after {info['steps']} steps ({info['steps'] * 0.2:.1f} s); wrote {args.out} "
          f"({len(frames)} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
