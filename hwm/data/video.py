"""mp4 video writing and reading with PyAV (H.264, yuv420p)."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np

from hwm.errors import HwmError
from hwm.fileio import atomic_path


def write_video(path: str | Path, frames: np.ndarray, fps: int = 20, crf: int = 18) -> None:
    """Write (T, H, W, 3) uint8 frames. Even sizes are required by yuv420p."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"expected (T, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
    # The suffix stays last: PyAV picks the container from it.
    with atomic_path(path) as tmp, av.open(str(tmp), "w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.height, stream.width = frames.shape[1], frames.shape[2]
        stream.pix_fmt = "yuv420p"
        # A key frame every 2 s keeps seeking cheap; crf 18 is visually lossless at these sizes.
        stream.options = {"crf": str(crf), "preset": "veryfast", "g": str(2 * fps)}
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def read_video(path: str | Path, expected_frames: int | None = None) -> np.ndarray:
    """All frames of a video as (T, H, W, 3) uint8; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise HwmError(f"video file missing: {path}")
    try:
        with av.open(str(path)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (av.error.FFmpegError, ValueError) as err:
        raise HwmError(f"corrupted video file {path}: {err}") from None
    if not frames:
        raise HwmError(f"corrupted video file {path}: no frames")
    if expected_frames is not None and len(frames) != expected_frames:
        raise HwmError(f"truncated video file {path}: {len(frames)} frames, expected {expected_frames}")
    return np.stack(frames)
