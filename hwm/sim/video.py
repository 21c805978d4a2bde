"""Save rollouts as mp4: the cameras side by side with the step's text burned in below.

Text is drawn with PIL (shipped with matplotlib) in a band under the images, so it never hides
the scene. Frames are scaled up by an integer factor (nearest neighbour) so that 128 px cameras and
the text stay legible. Encoding uses PyAV (H.264, or MPEG-4 where libx264 is missing).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from hwm.sim.errors import SimError


class VideoWriter:
    """Incremental mp4 writer: ``add(images, text)`` per frame, then ``close()`` (or ``with``)."""

    def __init__(self, path: str | Path, fps: int = 20, scale: int = 2, text_lines: int = 5):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise SimError(f"video path must end in .mp4, got {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.scale, self.text_lines = fps, max(1, int(scale)), text_lines
        self._container: av.container.OutputContainer | None = None
        self._stream = None
        self._font = _font(12 if self.scale < 2 else 14)
        self.frames = 0

    def _open(self, width: int, height: int) -> None:
        self._container = av.open(str(self.path), mode="w")
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        self._stream = self._container.add_stream(codec, rate=self.fps)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            self._stream.options = {"crf": "23", "preset": "veryfast"}

    def compose(self, images: Sequence[np.ndarray], text: str = "") -> np.ndarray:
        """One video frame (uint8 HWC): images side by side, scaled, with a text band."""
        if not images:
            raise SimError("a video frame needs at least one image")
        h = max(im.shape[0] for im in images)
        row = np.concatenate([_pad_to(im, h) for im in images], axis=1)
        if self.scale > 1:
            row = row.repeat(self.scale, axis=0).repeat(self.scale, axis=1)
        line_h = self._font.size + 4 if hasattr(self._font, "size") else 14
        band_h = line_h * self.text_lines + 6
        width = row.shape[1]
        band = Image.new("RGB", (width, band_h), (16, 16, 20))
        draw = ImageDraw.Draw(band)
        chars = max(20, int(width / (0.6 * line_h)))
        lines = [seg for para in text.splitlines() for seg in (textwrap.wrap(para, chars) or [""])]
        for i, line in enumerate(lines[: self.text_lines]):
            draw.text((4, 3 + i * line_h), line, fill=(235, 235, 235), font=self._font)
        frame = np.concatenate([row, np.asarray(band)], axis=0)
        # yuv420p needs even sizes.
        return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]

    def add(self, images: Sequence[np.ndarray], text: str = "") -> None:
        frame = self.compose(images, text)
        if self._container is None:
            self._open(frame.shape[1], frame.shape[0])
        elif (frame.shape[1], frame.shape[0]) != (self._stream.width, self._stream.height):
            raise SimError("all frames of a video must have the same size")
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            self._container = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _pad_to(im: np.ndarray, h: int) -> np.ndarray:
    if im.shape[0] == h:
        return im
    pad = np.zeros((h - im.shape[0], im.shape[1], 3), np.uint8)
    return np.concatenate([im, pad], axis=0)


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
        return ImageFont.load_default()


def save_video(path: str | Path, frames: Sequence[Sequence[np.ndarray]],
               texts: Sequence[str] | None = None, fps: int = 20, scale: int = 2) -> Path:
    """Write ``frames`` (each a list of camera images) with optional per-frame text to mp4."""
    with VideoWriter(path, fps=fps, scale=scale) as w:
        for i, images in enumerate(frames):
            w.add(images, texts[i] if texts else "")
    return Path(path)
