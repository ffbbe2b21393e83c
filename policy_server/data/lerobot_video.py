"""MP4 camera streams of a LeRobot dataset, written and read with PyAV (FFmpeg).

Frame i of a file is shown at ``i / fps`` seconds (time base ``1 / fps``), so an episode that
starts at frame ``k`` of the file starts at ``from_timestamp = k / fps`` (LeRobot v3.0 keeps
several episodes in one file that way; v2.1 has one file per episode, from 0 s).

Codecs (``VIDEO_CODECS``): ``h264`` (libx264, default: plays everywhere) and ``av1``
(libsvtav1, LeRobot's own default). Quality is FFmpeg's constant rate factor ``crf`` (lower is
closer to lossless; 0 is lossless for libx264 with ``yuv444p``). ``yuv420p`` halves the colour
resolution and needs even width and height; ``yuv444p`` keeps it.
"""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

VIDEO_CODECS: dict[str, str] = {"h264": "libx264", "av1": "libsvtav1"}
PIX_FMTS = ("yuv420p", "yuv444p")
DEFAULT_CRF = 18
DEFAULT_GOP = 2  # keyframe every 2 frames: cheap random access (LeRobot's default g=2)


def check_video_options(codec: str, pix_fmt: str, crf: int, height: int, width: int) -> None:
    """Raise ``ValueError`` naming a bad codec / pixel format / crf / frame size."""
    if codec not in VIDEO_CODECS:
        raise ValueError(f"video codec {codec!r} is not supported; choose one of "
                         f"{sorted(VIDEO_CODECS)}")
    if pix_fmt not in PIX_FMTS:
        raise ValueError(f"pixel format {pix_fmt!r} is not supported; choose one of {PIX_FMTS}")
    if not 0 <= crf <= 51:
        raise ValueError(f"crf must be in [0, 51], got {crf}")
    if pix_fmt == "yuv420p" and (height % 2 or width % 2):
        raise ValueError(f"yuv420p needs even frame sizes, got {height}x{width}; use "
                         "yuv444p for odd sizes")


class VideoWriter:
    """Appends uint8 (H, W, 3) RGB frames to one MP4 file at ``fps`` frames per second."""

    def __init__(self, path: str | Path, fps: int, height: int, width: int, *,
                 codec: str = "h264", pix_fmt: str = "yuv420p", crf: int = DEFAULT_CRF,
                 gop: int = DEFAULT_GOP) -> None:
        import av

        check_video_options(codec, pix_fmt, crf, height, width)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.height, self.width, self.frames = fps, height, width, 0
        self._container = av.open(str(self.path), mode="w")
        self._stream = self._container.add_stream(VIDEO_CODECS[codec], rate=Fraction(fps, 1))
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, pix_fmt
        self._stream.time_base = Fraction(1, fps)
        self._stream.options = {"crf": str(crf), "g": str(gop)}
        self._av = av

    def write(self, frames: np.ndarray) -> None:
        """Append (N, H, W, 3) uint8 frames (shape must match the file's)."""
        if frames.ndim != 4 or frames.shape[1:] != (self.height, self.width, 3):
            raise ValueError(f"{self.path}: frames must be (N, {self.height}, {self.width}, 3), "
                             f"got {frames.shape}")
        for img in frames:
            frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            frame.pts = self.frames
            frame.time_base = Fraction(1, self.fps)
            self._container.mux(self._stream.encode(frame))
            self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        self._container.mux(self._stream.encode(None))
        self._container.close()


def codec_info(path: str | Path) -> dict:
    """LeRobot's ``video.*`` info of a written file (height, width, codec, pix_fmt, fps,
    channels, is_depth_map, has_audio)."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return {"video.height": s.height, "video.width": s.width,
                "video.codec": s.codec.canonical_name,
                "video.pix_fmt": s.pix_fmt, "video.is_depth_map": False,
                "video.fps": int(s.base_rate), "video.channels": 3,
                "has_audio": bool(c.streams.audio)}


def decode_ranges(path: str | Path, fps: int,
                  ranges: list[tuple[float, int]]) -> list[np.ndarray]:
    """Decode one file once and cut it into segments.

    Args:
        path: MP4 file.
        fps: frame rate of the dataset (frames are ``1 / fps`` s apart).
        ranges: per segment ``(from_timestamp s, number of frames)``.

    Returns:
        Per segment uint8 (n, H, W, 3) RGB frames.

    Raises:
        ValueError: the file is unreadable or lacks a frame of a segment (named).
    """
    import av

    half = 0.5 / fps
    out: list[np.ndarray | None] = [None] * len(ranges)
    filled = [np.zeros(n, dtype=bool) for _, n in ranges]
    order = sorted(range(len(ranges)), key=lambda i: ranges[i][0])
    try:
        with av.open(str(path)) as c:
            stream = c.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in c.decode(stream):
                t = float(frame.pts * frame.time_base)
                for i in order:
                    start, n = ranges[i]
                    k = int(round((t - start) * fps))
                    if 0 <= k < n and abs(t - start - k / fps) < half:
                        if out[i] is None:
                            out[i] = np.empty((n, frame.height, frame.width, 3), np.uint8)
                        out[i][k] = frame.to_ndarray(format="rgb24")
                        filled[i][k] = True
                        break
    except av.error.FFmpegError as exc:
        raise ValueError(f"{path}: not a readable video ({exc})") from None
    for i, ((start, n), ok) in enumerate(zip(ranges, filled)):
        if not ok.all():
            raise ValueError(f"{path}: no frame for {int((~ok).sum())} of {n} frames of the "
                             f"segment from {start:.4f} s (first missing: frame "
                             f"{int(np.flatnonzero(~ok)[0])})")
    return out  # type: ignore[return-value]
