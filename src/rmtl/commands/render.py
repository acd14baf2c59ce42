"""``rmtl render``: write the camera views of one reset (PNG) or an episode (GIF/MP4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "render",
        help="write the camera views of one reset (PNG) or an episode (GIF/MP4)",
        description="Render every configured view of one reset side by side, labelled; with "
        "--episode, a short animation of a scripted or random episode.",
    )
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d in [0, 1]")
    p.add_argument("--seed", type=int, default=0, help="reset seed")
    p.add_argument(
        "--out", default="views.png", help="output file (.png; .gif/.mp4 with --episode)"
    )
    p.add_argument(
        "--episode",
        choices=["scripted", "random"],
        default=None,
        help="render a whole episode driven by the scripted picker or random actions",
    )
    p.add_argument("--resolution", type=int, default=224, help="per-view size in pixels")
    p.add_argument(
        "--views", default=None, help="comma-separated camera names (default: the task's views)"
    )
    p.add_argument("--task", default=None, help="task to render (default: fetch_lift; rmtl tasks)")
    p.add_argument("--no-visual-domain", action="store_true", help="stock Fetch appearance")


def run(args) -> int:
    import imageio.v2 as imageio

    from rmtl.config.schema import MAX_RESOLUTION, MIN_RESOLUTION
    from rmtl.envs.make import make_env
    from rmtl.eval.render import label_views
    from rmtl.tasks import UnknownTaskError, get_task

    try:
        task = get_task(getattr(args, "task", None))
    except UnknownTaskError as exc:
        raise RmtlError(f"--task: {exc}") from None
    bank = task.cameras

    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    if not MIN_RESOLUTION <= args.resolution <= MAX_RESOLUTION:
        raise RmtlError(
            f"--resolution must be in {MIN_RESOLUTION}..{MAX_RESOLUTION} px, got {args.resolution}"
        )
    names = args.views.split(",") if args.views else list(task.default_views)
    unknown = [n for n in names if n not in bank]
    if unknown:
        raise RmtlError(f"--views: unknown camera(s) {unknown}; known: {', '.join(bank)}")
    out = Path(args.out)
    if args.episode is None and out.suffix.lower() != ".png":
        raise RmtlError(
            f"--out {out}: a single reset is written as .png (use --episode for .gif/.mp4)"
        )
    if args.episode and out.suffix.lower() not in (".gif", ".mp4"):
        raise RmtlError(f"--out {out}: an episode is written as .gif or .mp4")
    out.parent.mkdir(parents=True, exist_ok=True)
    env = make_env(
        task,
        cameras=names,
        resolution=args.resolution,
        visual_domain=not args.no_visual_domain,
        phases=False,
    )
    try:
        obs, info = env.reset(seed=args.seed, options={"difficulty": args.difficulty})
        title = f"{task.name}  seed {args.seed}  d={args.difficulty:.2f}"
        if args.episode is None:
            imageio.imwrite(out, label_views(env.render_views(), names, title))
            print(f"wrote {out} ({len(names)} views at {args.resolution} px)")
            return 0
        picker = task.make_expert("expert")
        rng = np.random.default_rng(args.seed)
        frames = [label_views(env.render_views(), names, f"{title}  t=0")]
        for t in range(1, env.max_episode_steps + 1):
            if args.episode == "scripted":
                action = picker(obs)
            else:
                action = rng.uniform(-1, 1, size=4)
            obs, _, terminated, truncated, info = env.step(action)
            tag = "  SUCCESS" if info["rmtl/success"] else ""
            frames.append(label_views(info["rmtl/frames"], names, f"{title}  t={t}{tag}"))
            if terminated or truncated:
                break
        if out.suffix.lower() == ".mp4":
            try:
                imageio.mimwrite(out, frames, fps=8)
            except Exception as exc:  # noqa: BLE001
                raise RmtlError(
                    f"could not write MP4 ({exc}); pip install imageio-ffmpeg or use .gif"
                ) from exc
        else:
            imageio.mimwrite(out, frames, duration=0.125, loop=0)
        print(f"wrote {out} ({len(frames)} frames, success={bool(info['rmtl/success'])})")
        return 0
    finally:
        env.close()
