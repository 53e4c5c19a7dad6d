"""The render worker: ``python -m dualarm_hil.render.worker RUN_DIR ...`` writes a run folder's pictures.

Why a process of its own: MuJoCo picks its OpenGL backend from MUJOCO_GL once, when mujoco is first imported,
and PyOpenGL its platform likewise — a run has imported mujoco long before it renders, so the backend (EGL, then
OSMesa) is tried by starting this worker with MUJOCO_GL set (`render.launch`). A GL driver that crashes takes
only the worker with it, never the run. Exit status: 0 done, 3 no GL context (try another backend), 4 not a
run folder; progress goes to stdout as ``frame I N`` lines, each file written as ``wrote PATH``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

NO_GL = 3
BAD_RUN = 4
#: The most frames an animation gets (a GIF is held in memory until written: ~0.3 MB a 640x480 frame); a longer
#: run is sampled more sparsely, so its animation plays faster than ``--fps`` says.
MAX_FRAMES = 900


def output_names(camera: str, fmt: str) -> tuple[str, str, str | None]:
    """initial.png, final.png and capture.gif (or .mp4) — with ``-CAMERA`` before the dot for another camera."""
    tail = "" if camera == "overview" else f"-{camera}"
    return f"initial{tail}.png", f"final{tail}.png", None if fmt == "png" else f"capture{tail}.{fmt}"


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """The worker's arguments (`render.launch` writes them; users call `dualarm-hil render`)."""
    p = argparse.ArgumentParser(prog="python -m dualarm_hil.render.worker")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--camera", default="overview")
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--size", default="640x480")
    p.add_argument("--format", default="gif", choices=("gif", "mp4", "png"))
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Render; one line on stderr for each way it can fail short of a bug."""
    args = parse(argv)
    width, height = (int(v) for v in args.size.split("x"))
    from dualarm_hil.render.encode import write_gif, write_mp4
    from dualarm_hil.render.frames import FrameRenderer, NoGLContextError
    from dualarm_hil.render.scene import RunFolderError, RunScene

    try:
        scene = RunScene.load(args.run_dir)
    except RunFolderError as exc:
        print(exc, file=sys.stderr)
        return BAD_RUN
    try:
        renderer = FrameRenderer(scene, camera=args.camera, width=width, height=height)
    except NoGLContextError as exc:
        print(f"no OpenGL context: {exc}", file=sys.stderr)
        return NO_GL
    try:
        first, last, anim = output_names(args.camera, args.format)
        times = scene.frame_times(min(args.fps, MAX_FRAMES / max(scene.t_end, 1e-9)))
        total = len(times) + 2
        for i, (name, t) in enumerate(((first, 0.0), (last, scene.t_end))):
            path = args.run_dir / name
            renderer.image(scene.pose(t)).save(path)
            print(f"frame {i + 1} {total}\nwrote {path}", flush=True)
        if anim is not None:
            def counted():  # noqa: ANN202 - a generator of the frames that reports each one
                for j, img in enumerate(renderer.images(times)):
                    print(f"frame {j + 3} {total}", flush=True)
                    yield img

            path = args.run_dir / anim
            (write_mp4 if args.format == "mp4" else write_gif)(path, counted(), args.fps)
            print(f"wrote {path}", flush=True)
    finally:
        renderer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
