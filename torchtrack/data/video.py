"""Frame-exact reading of video files through imageio-ffmpeg.

A video is read by index without ever being loaded whole:

- `VideoReader.read(t)` decodes frame t. The reader keeps one ffmpeg process open and its
  position; reading t = position (sequential access, as when iterating a sequence) costs one
  decoded frame, reading ahead decodes and drops the frames in between, and reading back
  restarts the decoder from the first frame. Timestamp seeking (``-ss``) is not used: with
  the packed-bitstream AVIs of real recordings (utrecht4) ffmpeg's seek lands several frames
  off, while decoding from the start is exact.
- Frames are the pictures ffmpeg decodes, in decoding order, with no frame-rate conversion
  (``-fps_mode passthrough``): ffmpeg's default output rate (the stream's "tbr") would drop
  every other frame of a 50 fps AVI that reports 25 tbr.
- The frame count is the number of decoded pictures, found by one fast decoding pass on first
  use (about 0.2 s for 430 frames of 644 x 486) and cached. Container headers can count
  empty placeholder chunks (utrecht4's AVIs list 428 chunks of which 2 are empty: 426
  pictures), so header counts are not used.
"""
from __future__ import annotations

import re
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np

from torchtrack.data.errors import FrameIndexError, SequenceError

__all__ = ["VIDEO_SUFFIXES", "VideoReader"]

#: Suffixes of the video files a view may be stored as.
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".m4v")


@lru_cache(maxsize=1)
def _passthrough_flag() -> list[str]:
    """The ffmpeg option that keeps every decoded frame (name depends on the version)."""
    import imageio_ffmpeg

    match = re.search(r"(\d+)\.", imageio_ffmpeg.get_ffmpeg_version())
    major = int(match.group(1)) if match else 0
    return ["-fps_mode", "passthrough"] if major >= 5 else ["-vsync", "passthrough"]


_BANNER = ("ffmpeg version", "built with", "configuration:", "lib", "input #", "metadata:", "duration:",
           "stream #", "=== stderr ===", "could not load meta information")


def ffmpeg_reason(err: Exception, path: Path) -> str:
    """A short reason why ffmpeg could not open ``path``: what the file is where it is plainly
    not a video (text, empty), else ffmpeg's own last complaint, without its banner."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError:
        head = b""
    if not head:
        return "the file is empty"
    if all(32 <= b < 127 or b in (9, 10, 13) for b in head):
        return "it is a text file, not a video"
    text = str(err)
    if "moov atom not found" in text:
        return ("its index (moov atom) is missing: the recording was probably cut off before it was "
                "finished")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    useful = [ln for ln in lines if not ln.lower().startswith(_BANNER)]
    return (useful[-1] if useful else (lines[0] if lines else type(err).__name__))[:200]


class VideoReader:
    """Frame t of one video file, decoded on demand (see the module docstring).

    Args:
        path: the video file.

    Not thread-safe (one reader per view per process); picklable (the open decoder is not
    carried over, so DataLoader workers open their own).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise SequenceError(f"{self.path}: video file not found")
        self._meta: dict | None = None
        self._count: int | None = None
        self._frames = None  # open generator of raw frames
        self._position = 0   # index of the frame the generator yields next
        self._last = None    # (t, frame) of the frame read last

    # ------------------------------------------------------------------ metadata
    def _open(self):
        """Start a decoder at frame 0 (and learn the header on the first start)."""
        import imageio_ffmpeg

        try:
            frames = imageio_ffmpeg.read_frames(
                str(self.path), pix_fmt="rgb24",
                output_params=["-map", "0:v:0", *_passthrough_flag()])
            meta = next(frames)
        except (OSError, RuntimeError, StopIteration) as err:
            raise SequenceError(f"{self.path}: not a readable video file ({ffmpeg_reason(err, self.path)})") from None
        if self._meta is None:
            self._meta = meta
        return frames

    @property
    def meta(self) -> dict:
        """ffmpeg's header information: ``size`` (width, height), ``fps``, ``duration``..."""
        if self._meta is None:
            # Keep this decoder: it is the one the first read uses.
            self._frames, self._position = self._open(), 0
        return self._meta

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        width, height = self.meta["size"]
        return int(width), int(height)

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    def __len__(self) -> int:
        if self._count is None:
            self._count = self._count_frames()
        return self._count

    def _count_frames(self) -> int:
        import imageio_ffmpeg

        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(self.path),
               "-map", "0:v:0", *_passthrough_flag(), "-f", "null", "-"]
        result = subprocess.run(cmd, capture_output=True, text=True, errors="replace")
        counts = re.findall(r"frame=\s*(\d+)", result.stderr)
        if result.returncode != 0 or not counts:
            raise SequenceError(f"{self.path}: not a readable video file "
                                f"({ffmpeg_reason(RuntimeError(result.stderr or 'no output'), self.path)})")
        return int(counts[-1])

    # ------------------------------------------------------------------- frames
    def close(self) -> None:
        """Stop the decoder (it is restarted on the next read)."""
        if self._frames is not None:
            self._frames.close()
        self._frames = None
        self._position = 0

    def read(self, t: int) -> np.ndarray:
        """Frame t (0-based) as [H, W, 3] uint8 RGB.

        Raises:
            FrameIndexError: the video ends before frame t.
            SequenceError: the file cannot be decoded.
        """
        if t < 0:
            raise FrameIndexError(f"{self.path}: frame {t} out of range (expected >= 0)")
        if self._last is not None and self._last[0] == t:     # read again (observation, then detection)
            return self._last[1]
        if self._frames is None or t < self._position:
            self.close()
            self._frames = self._open()
        width, height = self.size
        while True:
            try:
                raw = next(self._frames)
            except StopIteration:
                count = self._position
                self.close()
                self._count = count
                raise FrameIndexError(f"{self.path}: frame {t} out of range (the video has "
                                      f"{count} frames)") from None
            except (OSError, RuntimeError) as err:
                self.close()
                raise SequenceError(f"{self.path}: decoding frame {self._position} failed "
                                    f"({err})") from None
            self._position += 1
            if self._position - 1 == t:
                break
        frame = np.frombuffer(raw, dtype=np.uint8)
        if frame.size != width * height * 3:
            raise SequenceError(f"{self.path}: frame {t} has {frame.size} bytes, expected "
                                f"{width} x {height} x 3")
        frame = frame.reshape(height, width, 3)
        self._last = (t, frame)
        return frame

    # ------------------------------------------------------------------- pickling
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_frames"], state["_position"], state["_last"] = None, 0, None
        return state

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
