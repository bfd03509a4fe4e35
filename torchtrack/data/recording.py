"""Ordinary multi-view recordings: one video (or image folder) per camera plus a calibration file.

    >>> seq = load_recording("videos", "Calib.qca.txt", scale=0.25)     # doctest: +SKIP

What a recording folder may hold: one entry per camera, either a video file (any suffix of
:data:`~torchtrack.data.video.VIDEO_SUFFIXES`) or a folder of numbered images; other files are
ignored. Views are the entries sorted by name. They are matched to the calibration's cameras by
name where every entry's stem names one camera (case-insensitive, also ignoring a leading
``cam``/``camera`` and zeros: ``cam01.mp4`` matches camera ``cam1`` or ``1``), otherwise in
order; :attr:`RecordingMatch.lines` says which was done.

Each view is fitted to its camera, frame by frame, as it is read:

1. **Crop or pad** to the calibrated size. Decoders of some cameras give a few columns or rows
   fewer than the sensor window they were calibrated on (1080 against 1088): a difference of up
   to ``max_size_mismatch`` pixels per axis is padded (edge-replicated) or cropped at the right
   and bottom, so the calibrated pixel grid is kept; anything larger is an error.
2. **Scale** by ``scale`` with area averaging (PIL's box filter); the intrinsics follow with the
   pixel-centre convention, ``u' = s_x (u + 0.5) - 0.5`` with ``s_x = W' / W`` per axis (the
   exact ratio of the rounded sizes).
3. **Pad** every view to the largest view's size (zeros at the right and bottom) when the
   views differ in size (portrait next to landscape cameras): the tracker batches views as one
   tensor [V, C, H, W]. A camera's ``image_size`` becomes that common size, so the padded area
   is seen as empty image (no foreground, no edges) rather than as outside the view.

Frames are decoded as a stream (one frame of every view at a time), never all at once.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchtrack.cameras import Cameras
from torchtrack.data.errors import SequenceError
from torchtrack.data.images import IMAGE_SUFFIXES
from torchtrack.data.sequence import Sequence
from torchtrack.data.sources import ViewStack, view_source
from torchtrack.data.video import VIDEO_SUFFIXES

__all__ = ["RecordingConfig", "RecordingMatch", "fit_cameras", "load_recording", "match_views",
           "recording_views"]

#: Largest crop or pad (pixels per axis) applied silently-with-a-note between a video and its
#: calibration; beyond it the video is not taken to be of that camera.
MAX_SIZE_MISMATCH = 16


@dataclass(frozen=True)
class RecordingConfig:
    """An ordinary recording to track (``python -m torchtrack.run --videos DIR --calibration FILE``).

    Attributes:
        videos: folder with one video or image folder per camera (None: not a recording).
        calibration: calibration file or folder (any format ``load_cameras`` reads).
        scale: image scale applied on reading (0.25: a quarter of the width and height).
        masks: optional folder of per-view mask folders, used as given.
        fps: frame rate for image folders (videos give their own).
        shape: the subject's body: ``auto`` (from ``--init keypoints:FILE`` where given, else
            the default adult scaled to ``height`` or to the visual hull's tallest extent over
            the first second, :func:`torchtrack.track.api.hull_stature`), ``default`` (the default adult, scaled to ``height`` where given), or a
            ``BodyShapeParameters.txt`` file.
        height: the subject's stature in metres (None: unknown).
    """

    videos: str | None = None
    calibration: str | None = None
    scale: float = 1.0
    masks: str | None = None
    fps: float | None = None
    shape: str = "auto"
    height: float | None = None

    def __post_init__(self):
        if not (self.scale > 0 and self.scale <= 4):
            raise ValueError(f"--scale: expected a number in (0, 4], got {self.scale}")
        if self.height is not None and not 1.0 <= self.height <= 2.5:
            raise ValueError(f"--height: expected the subject's stature in metres (1.0-2.5), got {self.height}")
        if self.videos is not None and self.calibration is None:
            raise ValueError("--videos needs --calibration FILE (the cameras of the recording)")


@dataclass(frozen=True)
class RecordingMatch:
    """How a recording's view files were paired with the calibration's cameras.

    Attributes:
        files: the V view entries (videos or image folders), in view order.
        cameras: the V calibration camera names, in the same order.
        by_name: True when matched by name, False when in order.
        notes: one line per crop/pad/resize decision.
    """

    files: tuple[Path, ...]
    cameras: tuple[str, ...]
    by_name: bool
    notes: tuple[str, ...] = ()

    @property
    def lines(self) -> list[str]:
        """Human-readable lines: the match, then the notes."""
        how = "by name" if self.by_name else "in order (the file names do not name the cameras)"
        out = [f"views matched to cameras {how}:"]
        out += [f"  {f.name} -> {c}" for f, c in zip(self.files, self.cameras)]
        return out + list(self.notes)


def recording_views(folder: str | Path) -> list[Path]:
    """The view entries of a recording folder (videos and image folders), sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SequenceError(f"--videos {folder}: not a folder (expected one video or image folder per camera)")
    entries = []
    for p in sorted(folder.iterdir(), key=lambda p: p.name):
        if p.name.startswith("."):
            continue
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            entries.append(p)
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir()):
            entries.append(p)
    if not entries:
        raise SequenceError(f"--videos {folder}: no videos ({', '.join(VIDEO_SUFFIXES)}) and no image "
                            f"folders in it (expected one per camera)")
    return entries


def _name_key(name: str) -> str:
    """``cam01`` / ``Camera_1`` / ``1`` -> ``1``; other names lower-cased."""
    key = name.lower().strip()
    m = re.fullmatch(r"(?:cam(?:era)?)?[_\- ]?0*(\d+)", key)
    return m.group(1) if m else key


def match_views(files: list[Path], camera_names: tuple[str, ...], where: str = "--videos") -> tuple[list[int], bool]:
    """Camera index of each view file, and whether the match was by name.

    By name where every file's stem names a distinct camera (see the module docstring), else in
    order; the counts must agree either way.
    """
    if len(files) != len(camera_names):
        raise SequenceError(
            f"{where}: {len(files)} views ({', '.join(f.name for f in files)}) but the calibration has "
            f"{len(camera_names)} cameras ({', '.join(camera_names)}); expected one view per camera")
    keys = [_name_key(n) for n in camera_names]
    wanted = [_name_key(f.stem) for f in files]
    if len(set(keys)) == len(keys) and all(w in keys for w in wanted) and len(set(wanted)) == len(wanted):
        return [keys.index(w) for w in wanted], True
    return list(range(len(files))), False


def _scale_intrinsics(K: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """[3, 3] intrinsics of an image resized by (sx, sy) about the corner (-0.5, -0.5)."""
    S = torch.tensor([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]],
                     dtype=K.dtype, device=K.device)
    return S @ K


def fit_cameras(cameras: Cameras, scale: float) -> tuple[Cameras, list[tuple[int, int]]]:
    """Cameras for images resized by ``scale`` and padded to a common size.

    Returns:
        the cameras (intrinsics scaled per axis by the rounded sizes' exact ratios, every
        ``image_size`` the common padded size) and each view's own scaled (width, height).
    """
    if not (scale > 0 and np.isfinite(scale)):
        raise ValueError(f"--scale: expected a positive number, got {scale}")
    sizes, Ks = [], []
    for v, (w, h) in enumerate(cameras.image_size.tolist()):
        w2, h2 = max(1, round(w * scale)), max(1, round(h * scale))
        sizes.append((w2, h2))
        Ks.append(_scale_intrinsics(cameras.K[v], w2 / w, h2 / h))
    canvas = (max(s[0] for s in sizes), max(s[1] for s in sizes))
    fitted = Cameras(K=torch.stack(Ks), dist=cameras.dist, R=cameras.R, t=cameras.t,
                     image_size=torch.tensor([canvas] * cameras.num_views, dtype=torch.int64),
                     names=cameras.names)
    return fitted, sizes


class FittedSource:
    """A view source cropped/padded to its calibrated size, scaled, and padded to a canvas.

    Args:
        source: an image-folder or video source.
        calibrated: (width, height) the camera was calibrated for.
        scaled: (width, height) after scaling.
        canvas: (width, height) common to all views (>= ``scaled``).
    """

    def __init__(self, source, calibrated: tuple[int, int], scaled: tuple[int, int], canvas: tuple[int, int]):
        self.source = source
        self.origin = source.origin
        self.calibrated = calibrated
        self.scaled = scaled
        self.size = canvas
        self.channels = source.channels
        self.exact_length = source.exact_length

    def __len__(self) -> int:
        return len(self.source)

    def name(self, t: int) -> str:
        return self.source.name(t)

    def read(self, t: int, grey: bool = False) -> np.ndarray:
        """[H, W, C] uint8 frame t, fitted as the module docstring says."""
        from PIL import Image

        array = self.source.read(t, grey=grey)
        cw, ch = self.calibrated
        h, w = array.shape[:2]
        if (w, h) != (cw, ch):
            array = array[:ch, :cw]
            pad_h, pad_w = ch - array.shape[0], cw - array.shape[1]
            if pad_h > 0 or pad_w > 0:
                array = np.pad(array, ((0, max(pad_h, 0)), (0, max(pad_w, 0)), (0, 0)), mode="edge")
        if (cw, ch) != self.scaled:
            channels = array.shape[2]
            image = Image.fromarray(array[..., 0] if channels == 1 else array)
            array = np.asarray(image.resize(self.scaled, Image.BOX))
            if array.ndim == 2:
                array = array[..., None]
        if self.scaled != self.size:
            out = np.zeros((self.size[1], self.size[0], array.shape[2]), np.uint8)
            out[: array.shape[0], : array.shape[1]] = array
            array = out
        return np.ascontiguousarray(array)


def _size_note(path: Path, got: tuple[int, int], want: tuple[int, int], limit: int) -> str | None:
    if got == want:
        return None
    dw, dh = want[0] - got[0], want[1] - got[1]
    if abs(dw) > limit or abs(dh) > limit:
        raise SequenceError(
            f"{path}: frames are {got[0]}x{got[1]} (width x height) but its camera is calibrated for "
            f"{want[0]}x{want[1]}; more than {limit} px apart, so this is not that camera's video "
            f"(check the view order or the calibration)")
    what = []
    for d, axis in ((dw, "columns"), (dh, "rows")):
        if d > 0:
            what.append(f"padded {d} {axis} (edge-replicated)")
        elif d < 0:
            what.append(f"cropped {-d} {axis}")
    return (f"note: {path.name} is {got[0]}x{got[1]}, calibrated for {want[0]}x{want[1]}: "
            f"{' and '.join(what)} at the right/bottom")


def load_recording(videos: str | Path, calibration: str | Path | Cameras, *, scale: float = 1.0,
                   masks: str | Path | None = None, fps: float | None = None,
                   max_size_mismatch: int = MAX_SIZE_MISMATCH) -> Sequence:
    """A :class:`~torchtrack.data.Sequence` of an ordinary recording (see the module docstring).

    Args:
        videos: folder with one video or image folder per camera.
        calibration: a calibration file or folder that :func:`~torchtrack.cameras.load_cameras`
            reads, or :class:`~torchtrack.cameras.Cameras`.
        scale: image scale (0.25: a quarter of the width and height).
        masks: optional folder with one folder of foreground PNGs per view (same names or
            order as the views), used as given.
        fps: frame rate where the views are image folders (videos give their own).
        max_size_mismatch: largest crop/pad in pixels per axis.

    Returns:
        the sequence, with ``metadata["match"]`` the :class:`RecordingMatch` (its ``lines``
        are for printing). It has no plates and no masks (unless given): the tracker then
        estimates the background from the recording itself.
    """
    from torchtrack.cameras import load_cameras

    folder = Path(videos)
    files = recording_views(folder)
    if isinstance(calibration, Cameras):
        cameras = calibration
    else:
        calibration = Path(calibration)
        if not calibration.exists():
            raise FileNotFoundError(f"--calibration {calibration}: no such file")
        cameras = load_cameras(calibration)
    order, by_name = match_views(files, cameras.names, where=f"--videos {folder}, --calibration {calibration}")
    cameras = cameras.select(order)
    fitted, sizes = fit_cameras(cameras, scale)
    canvas = tuple(int(v) for v in fitted.image_size[0].tolist())
    notes = []
    sources = []
    for path, calibrated, scaled in zip(files, cameras.image_size.tolist(), sizes):
        source = view_source(path)
        note = _size_note(path, tuple(source.size), tuple(calibrated), max_size_mismatch)
        if note:
            notes.append(note)
        sources.append(FittedSource(source, tuple(calibrated), scaled, canvas))
    if len(set(map(tuple, sizes))) > 1:
        notes.append(f"note: views differ in size; each is padded to {canvas[0]}x{canvas[1]} at the right/bottom")
    rates = {round(s.source.reader.fps, 6) for s in sources if hasattr(s.source, "reader")}
    if len(rates) > 1:
        raise SequenceError(f"--videos {folder}: the videos have different frame rates {sorted(rates)}; "
                            f"expected synchronised views")
    rate = rates.pop() if rates else fps
    if rate is None:
        raise SequenceError(f"--videos {folder}: image folders have no frame rate; pass fps= (--fps)")
    mask_stack = None
    if masks is not None:
        mask_files = recording_views(masks)
        mask_order, _ = match_views(mask_files, cameras.names, where="--masks")
        inverse = [mask_order.index(v) for v in range(len(mask_files))]
        mask_stack = ViewStack([FittedSource(view_source(mask_files[i]), tuple(cameras.image_size[v].tolist()),
                                             sizes[v], canvas) for v, i in enumerate(inverse)],
                               what="masks", grey=True)
    match = RecordingMatch(tuple(files), tuple(cameras.names), by_name, tuple(notes))
    images = ViewStack(sources, what="images")
    return Sequence(images, fitted, float(rate), masks=mask_stack, name=folder.name, path=folder,
                    layout="recording", metadata={"match": match, "scale": float(scale)})
