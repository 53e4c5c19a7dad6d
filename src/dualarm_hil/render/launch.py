"""Render a run folder headless: start the worker with MUJOCO_GL=egl, then osmesa, and report in one line.

Why here and not in the run: MUJOCO_GL must be set before mujoco makes (or even chooses) its GL context, and a
run has imported mujoco at its start; so each backend is tried in a fresh worker process (`render.worker`).
A MUJOCO_GL the user set is the only one tried. Where none works the outcome's ``note`` says how to get one
(``NO_GL_HINT``) and the caller carries on without pictures: never a traceback, never a failed run.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dualarm_hil.render.worker import BAD_RUN, NO_GL

#: Tried in this order unless MUJOCO_GL is set: Mesa's EGL (software or GPU), then OSMesa.
BACKENDS: tuple[str, ...] = ("egl", "osmesa")
NO_GL_HINT = ("no pictures: no headless OpenGL for MuJoCo (EGL, OSMesa); get one with "
              "`apt-get install libegl-mesa0` (or `libosmesa6`)")
ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class RenderOptions:
    """What to render: camera, frames per second, image size and animation format (``png``: the stills only)."""

    camera: str = "overview"
    fps: float = 10.0
    width: int = 640
    height: int = 480
    format: str = "gif"


@dataclass
class RenderOutcome:
    """The files written, the backend that wrote them, and one line where nothing (or not all) was written."""

    files: list[Path] = field(default_factory=list)
    backend: str | None = None
    note: str | None = None


def worker_command(run_dir: Path, options: RenderOptions) -> list[str]:
    """The worker's command line."""
    return [sys.executable, "-m", "dualarm_hil.render.worker", str(run_dir), "--camera", options.camera,
            "--fps", repr(float(options.fps)), "--size", f"{options.width}x{options.height}",
            "--format", options.format]


def _env(backend: str) -> dict[str, str]:
    """This environment with MUJOCO_GL (and PyOpenGL's platform) set, and this package first on the path."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend in ("egl", "osmesa"):
        env["PYOPENGL_PLATFORM"] = backend
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])
    return env


def backends() -> tuple[str, ...]:
    """The backends to try: the user's MUJOCO_GL alone where set, else `BACKENDS`."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (chosen,) if chosen else BACKENDS


def render_run(run_dir: Path, options: RenderOptions | None = None, *, progress: ProgressFn | None = None,
               tried: Sequence[str] | None = None) -> RenderOutcome:
    """Render ``run_dir``'s pictures; ``progress(done, total)`` after each frame. Never raises for a missing GL."""
    options = options or RenderOptions()
    out = RenderOutcome()
    for backend in tried if tried is not None else backends():
        code, last_error = _run_worker(run_dir, options, backend, out, progress)
        if code == 0:
            out.backend = backend
            return out
        if code == BAD_RUN:
            out.note = f"no pictures: {last_error}"
            return out
        if code != NO_GL or out.files:  # failed after it could render: another backend would not help
            out.note = f"pictures failed ({backend}): {last_error or f'exit status {code}'}"
            return out
    out.note = NO_GL_HINT
    return out


def _run_worker(run_dir: Path, options: RenderOptions, backend: str, out: RenderOutcome,
                progress: ProgressFn | None) -> tuple[int, str]:
    """One worker with ``backend``: its exit status and the last line of its stderr."""
    proc = subprocess.Popen(worker_command(run_dir, options), env=_env(backend), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            word, _, rest = line.strip().partition(" ")
            if word == "frame" and progress is not None:
                done, total = (int(v) for v in rest.split())
                progress(done, total)
            elif word == "wrote":
                out.files.append(Path(rest))
        err = proc.stderr.read() if proc.stderr is not None else ""
        code = proc.wait()
    except BaseException:  # Ctrl-C: take the worker down with us
        proc.kill()
        proc.wait()
        raise
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    return code, lines[-1].strip() if lines else ""
