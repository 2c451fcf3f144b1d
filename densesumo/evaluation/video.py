"""One episode of a policy as a GIF or MP4 (``tools/render_episode.py``, the demo): the evaluation's policies
played in the env, each frame drawn by :func:`densesumo.render.render_frame` from the env's snapshot."""

from __future__ import annotations

from PIL import Image

from densesumo.render import render_frame


def render_episode(policy_spec: str, seed: int, out, *, fps: int = 10, aligned: bool = False,
                   **env_kwargs) -> dict:
    """Play one episode of ``policy_spec`` and write it as a GIF (or MP4 with imageio-ffmpeg) to ``out``.

    ``aligned`` runs the episode until the strict rule ends it (5 s aligned in the target lane,
    ``end_rule="strict"``) instead of the paper's, to show the whole merge. Returns the last step's info.
    """
    from pathlib import Path

    from densesumo.env import DenseMergeEnv
    from densesumo.errors import UserError
    from densesumo.evaluation.policy import env_options, make_policy

    out = Path(out)
    if fps < 1:
        raise UserError(f"fps {fps}: must be at least 1")
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise UserError(f"{out}: must end in .gif or .mp4")
    policy = make_policy(policy_spec)
    if aligned:
        env_kwargs = {"end_rule": "strict", **env_kwargs}
    env = DenseMergeEnv(**env_options(policy), **env_kwargs)
    try:
        policy.reset(seed)
        obs, _ = env.reset(seed=seed)
        drivers = env.scenario.drivers
        title = f"{policy.name}  seed {seed}  {drivers}  {'E2' if env.scenario.stop_and_go else 'E1'}"
        frames = [render_frame(env.snapshot(), title)]
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs, env))
            frames.append(render_frame(env.snapshot(), title))
            if term or trunc:
                break
    finally:
        env.close()
    frames += [frames[-1]] * fps  # hold the last frame a second
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        imgs = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for f in frames]
        imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    else:
        try:
            import imageio.v2 as imageio
        except ImportError as exc:
            raise UserError("MP4 needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg); "
                            "write a .gif instead") from exc
        imageio.mimwrite(out, frames, fps=fps)
    info["frames"] = len(frames)
    return info
