"""Animation files: a GIF with Pillow (always there: matplotlib needs it), an MP4 where imageio-ffmpeg is."""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from PIL import Image

FORMATS: tuple[str, ...] = ("gif", "mp4", "png")


def mp4_available() -> bool:
    """Whether imageio-ffmpeg (which brings its own ffmpeg) is installed."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def default_format() -> str:
    """The run folder's animation: MP4 where it can be written, else GIF."""
    return "mp4" if mp4_available() else "gif"


def write_gif(path: Path, frames: Iterable[Image.Image], fps: float) -> int:
    """Frames quantised to the first frame's 256-colour palette (one palette: fast, no flicker); returns count."""
    palette: Image.Image | None = None
    quantised: list[Image.Image] = []
    for frame in frames:
        if palette is None:
            palette = frame.quantize(256, method=Image.Quantize.MEDIANCUT)
        quantised.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
    if not quantised:
        return 0
    quantised[0].save(path, save_all=True, append_images=quantised[1:], duration=int(round(1000 / fps)), loop=0)
    return len(quantised)


def write_mp4(path: Path, frames: Iterable[Image.Image], fps: float) -> int:
    """H.264 through imageio-ffmpeg's ffmpeg; returns the frame count."""
    import imageio_ffmpeg  # type: ignore[import-not-found]

    writer = None
    n = 0
    try:
        for frame in frames:
            if writer is None:
                writer = imageio_ffmpeg.write_frames(str(path), frame.size, fps=fps, macro_block_size=8)
                writer.send(None)
            writer.send(np.ascontiguousarray(np.asarray(frame.convert("RGB"))).tobytes())
            n += 1
    finally:
        if writer is not None:
            writer.close()
    return n
