"""`dualarm-hil render RUN_DIR`: re-render a run folder's pictures from its trajectories.csv and summary.json.

For a run made with --no-render, a sweep's runs, an old run, or another camera, rate or size; lockstep and
real-time run folders alike (docs/run-output.md). The work is `dualarm_hil.render.launch.render_run`'s.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from dualarm_hil.cli import UserError
from dualarm_hil.cli.arguments import number

HELP = "re-render a run folder's pictures: initial.png, final.png and the animation (docs/run-output.md)"
#: The named cameras of the drawn model (`dualarm_hil.plant.visuals.CAMERAS`; kept here so that --help needs
#: no mujoco, and checked against it by tests/test_render.py).
CAMERAS = ("overview", "arm_a", "arm_b", "hand_a", "hand_b")
#: Largest image (`dualarm_hil.plant.visuals.MAX_SIZE`, the model's offscreen buffer).
MAX_SIZE = (1920, 1080)
MIN_SIDE = 16


def run_dir(text: str) -> Path:
    """A folder holding trajectories.csv and summary.json."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not a folder")
    missing = [name for name in ("trajectories.csv", "summary.json") if not (path / name).is_file()]
    if missing:
        raise argparse.ArgumentTypeError(f"{text!r} has no {' or '.join(missing)}: not a run folder")
    return path


def size(text: str) -> tuple[int, int]:
    """``WxH`` in pixels, each side 16.. the model's offscreen buffer (1920x1080)."""
    match = re.fullmatch(r"\s*(\d{1,5})\s*[xX×]\s*(\d{1,5})\s*", text)
    if not match:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels such as 640x480, got {text!r}")
    w, h = int(match.group(1)), int(match.group(2))
    if not (MIN_SIDE <= w <= MAX_SIZE[0] and MIN_SIDE <= h <= MAX_SIZE[1]):
        raise argparse.ArgumentTypeError(f"must be {MIN_SIDE}..{MAX_SIZE[0]} x {MIN_SIDE}..{MAX_SIZE[1]} pixels, "
                                         f"got {text!r}")
    return w, h


def add_parser(p: argparse.ArgumentParser) -> None:
    """The render options."""
    p.add_argument("run_dir", type=run_dir, metavar="RUN_DIR", help="a run folder (dualarm-hil run --out)")
    p.add_argument("--camera", choices=CAMERAS, default="overview",
                   help="named camera; files of another than overview get -CAMERA in their names [%(default)s]")
    p.add_argument("--fps", type=number(0.0, 100.0, low_open=True, unit="frames/s"), default=10.0, metavar="F",
                   help="animation frames per simulated second, (0, 100] [%(default)s]")
    p.add_argument("--size", type=size, default=(640, 480), metavar="WxH", help="image size [640x480]")
    p.add_argument("--format", choices=("gif", "mp4", "png"), default=None,
                   help="animation format, png: the two stills only [mp4 where imageio-ffmpeg is installed, "
                        "else gif]")


def run(args: argparse.Namespace) -> int:
    """Render with a progress bar; list the files; one line (exit 1) where no GL backend works."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from dualarm_hil.render.encode import default_format, mp4_available
    from dualarm_hil.render.launch import RenderOptions, render_run

    fmt = args.format or default_format()
    if fmt == "mp4" and not mp4_available():
        raise UserError("--format mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); --format gif needs nothing")
    options = RenderOptions(camera=args.camera, fps=args.fps, width=args.size[0], height=args.size[1], format=fmt)
    err = Console(stderr=True)
    with Progress(TextColumn("[bold]rendering"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task("render", total=None)
        outcome = render_run(args.run_dir, options,
                             progress=lambda done, total: bar.update(task, completed=done, total=total))
    for path in outcome.files:
        print(path)
    if outcome.note:
        print(f"dualarm-hil render: {outcome.note}", file=err.file)
        return 1
    return 0
