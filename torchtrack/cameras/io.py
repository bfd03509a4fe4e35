"""Reading and writing camera sets: `load_cameras` (format detected by content) and
`save_cameras` (torchtrack's own YAML / JSON).

Supported inputs (one file, or a folder; see `load_cameras`):

- Brown/HumanEva (Bouguet) `.cal`: fc(2) cc(2) alpha_c kc(5) R(9, row-major) T(3) [omc(3)].
- OpenCV FileStorage XML or YAML: CameraMatrix, DistortionCoeffs (k1 k2 p1 p2 [k3]),
  Rotation (Rodrigues 3-vector or 3x3), Translation, optionally the image size.
- A 3x4 projection matrix, 12 numbers row-major (bare text or the text of one XML element, as
  `<camera>...</camera>`), decomposed into K (positive diagonal, skew kept), R (det +1), t;
  no distortion.
- torchtrack's own format, written by `save_cameras`.
"""
from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import yaml

from torchtrack.cameras.cameras import Cameras
from torchtrack.cameras.formats import CalibrationFormatError, CameraRecord, parse_foreign

__all__ = ["CalibrationFormatError", "DEFAULT_IMAGE_SIZE", "FORMAT_NAME", "FORMAT_VERSION",
           "load_cameras", "save_cameras"]

DEFAULT_IMAGE_SIZE = (640, 480)
"""(width, height) used where neither the file nor the caller gives an image size (.cal files
and projection matrices never do): the size of the Brown/HumanEva and PARSEC data."""

FORMAT_NAME = "torchtrack.cameras"
FORMAT_VERSION = 1

_CANDIDATE_SUFFIXES = {".cal", ".xml", ".yml", ".yaml", ".json", ".txt"}
_MAX_CANDIDATE_BYTES = 1 << 20


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part.lower()
            for part in re.split(r"(\d+)", path.name)]


# ------------------------------------------------------------------------ own format
def _own_document(cameras: Cameras) -> dict:
    cams = cameras.to(device="cpu", dtype=torch.float64)
    views = []
    for i, name in enumerate(cams.names):
        views.append({
            "name": name,
            "image_size": [int(v) for v in cams.image_size[i].tolist()],
            "K": cams.K[i].tolist(),
            "dist": cams.dist[i].tolist(),
            "R": cams.R[i].tolist(),
            "t": cams.t[i].tolist(),
        })
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "units": "mm",
        "convention": "x_cam = R x_world + t; dist = (k1, k2, p1, p2, k3); "
                      "image_size = (width, height); pixel centre of top-left pixel (0, 0)",
        "cameras": views,
    }


def save_cameras(cameras: Cameras, path: str | Path) -> Path:
    """Write `cameras` in torchtrack's own format, YAML (.yaml/.yml) or JSON (.json).

    The document holds `format: torchtrack.cameras`, `version: 1`, `units: mm` and one entry
    per view with name, image_size (width, height), K (3x3), dist (5), R (3x3) and t (3), in
    float64 written exactly (shortest round-trip repr), so `load_cameras` restores the values
    bit for bit (as float64).

    Returns:
        The path written.
    """
    if not isinstance(cameras, Cameras):
        raise TypeError(f"save_cameras: expected Cameras, got {type(cameras).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    document = _own_document(cameras)
    if suffix in (".yaml", ".yml"):
        text = yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=100)
    elif suffix == ".json":
        text = json.dumps(document, indent=2) + "\n"
    else:
        raise ValueError(f"save_cameras: expected a .yaml, .yml or .json path, got {path}")
    path.write_text(text, encoding="utf-8")
    return path


def _parse_own(document: dict, path: Path) -> Cameras:
    if document.get("format") != FORMAT_NAME:
        raise CalibrationFormatError(
            f"{path}: expected format: {FORMAT_NAME}, got {document.get('format')!r}")
    version = document.get("version")
    if version != FORMAT_VERSION:
        raise CalibrationFormatError(
            f"{path}: unsupported {FORMAT_NAME} version {version!r} (expected {FORMAT_VERSION})")
    if document.get("units", "mm") != "mm":
        raise CalibrationFormatError(f"{path}: expected units: mm, got {document.get('units')!r}")
    views = document.get("cameras")
    if not isinstance(views, list) or not views:
        raise CalibrationFormatError(f"{path}: expected a non-empty list under 'cameras'")
    arrays = {"K": (3, 3), "dist": (5,), "R": (3, 3), "t": (3,), "image_size": (2,)}
    fields: dict[str, list] = {key: [] for key in arrays}
    names = []
    for i, view in enumerate(views):
        if not isinstance(view, dict):
            raise CalibrationFormatError(f"{path}: camera {i} is not a mapping")
        for key, shape in arrays.items():
            try:
                value = np.asarray(view[key], dtype=np.float64)
            except (KeyError, TypeError, ValueError):
                raise CalibrationFormatError(
                    f"{path}: camera {i}: expected {key} of shape {list(shape)}") from None
            if value.shape != shape:
                raise CalibrationFormatError(
                    f"{path}: camera {i}: expected {key} of shape {list(shape)}, got "
                    f"{list(value.shape)}")
            fields[key].append(value)
        names.append(str(view.get("name", f"cam{i + 1}")))
    tensors = {key: torch.from_numpy(np.stack(values)) for key, values in fields.items()}
    tensors["image_size"] = tensors["image_size"].round().long()
    return Cameras(names=tuple(names), **tensors)


# ------------------------------------------------------------------------- one file
def _read_file(path: Path) -> Cameras | CameraRecord:
    """A file's cameras: own format -> Cameras; any foreign format -> one CameraRecord."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise CalibrationFormatError(f"{path}: not a text calibration file") from None
    stripped = text.lstrip()
    if stripped.startswith("{"):
        try:
            document = json.loads(text)
        except json.JSONDecodeError as err:
            raise CalibrationFormatError(f"{path}: invalid JSON: {err}") from None
        if not isinstance(document, dict):
            raise CalibrationFormatError(f"{path}: expected a JSON object")
        return _parse_own(document, path)
    if not stripped.startswith(("<", "%YAML")):
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError:
            document = None  # e.g. OpenCV's !!opencv-matrix tags: handled below
        if isinstance(document, dict) and "format" in document:
            return _parse_own(document, path)
    return parse_foreign(text, path)


# --------------------------------------------------------------------------- folders
def _candidates(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in _CANDIDATE_SUFFIXES
                   and p.stat().st_size <= _MAX_CANDIDATE_BYTES), key=_natural_key)


def _folder_views(folder: Path, skipped: list[str] | None = None
                  ) -> list[tuple[str, Cameras | CameraRecord]]:
    """Cameras in the files directly inside `folder` (not recursing).

    Every complete camera file is one view (named by its stem) and an own-format file adds
    its views. A folder holding no complete camera but exactly one intrinsics-only and one
    extrinsics-only file gives one view merged from both (named after the folder). Files
    that are not calibration files are skipped.
    """
    complete: list[tuple[str, Cameras | CameraRecord]] = []
    intrinsics, extrinsics = [], []
    for path in _candidates(folder):
        try:
            item = _read_file(path)
        except CalibrationFormatError as err:
            if skipped is not None:
                skipped.append(str(err))
            continue
        if isinstance(item, Cameras) or item.complete:
            complete.append((path.stem, item))
        elif item.has_intrinsics and not item.has_extrinsics:
            intrinsics.append(item)
        elif item.has_extrinsics and not item.has_intrinsics:
            extrinsics.append(item)
    if complete:
        return complete
    if len(intrinsics) == 1 and len(extrinsics) == 1:
        a, b = intrinsics[0], extrinsics[0]
        merged = CameraRecord(K=a.K, dist=a.dist if a.dist is not None else b.dist, R=b.R, t=b.t,
                              image_size=a.image_size or b.image_size)
        return [(folder.name, merged)]
    return []


def _load_folder(folder: Path) -> list[tuple[str, Cameras | CameraRecord]]:
    skipped: list[str] = []
    direct = _folder_views(folder, skipped)
    if direct:
        return direct
    subfolders = sorted((p for p in folder.iterdir() if p.is_dir()), key=_natural_key)
    found = [(sub, _folder_views(sub, skipped)) for sub in subfolders]
    found = [(sub, views) for sub, views in found if views]
    if not found:
        reasons = "".join(f"\n  skipped {reason}" for reason in skipped[:8])
        raise CalibrationFormatError(
            f"{folder}: no camera calibration found (expected .cal, OpenCV XML/YAML, 3x4 "
            f"projection matrix or torchtrack files, directly or in subfolders){reasons}")
    if len(found) == 1:  # one calibration subfolder (e.g. CALIB/, calibration/)
        return found[0][1]
    if all(len(views) == 1 and not isinstance(views[0][1], Cameras) for _, views in found):
        # One camera per subfolder (e.g. cam1/config.xml ... cam4/config.xml).
        return [(sub.name, views[0][1]) for sub, views in found]
    raise CalibrationFormatError(
        f"{folder}: ambiguous: several subfolders hold camera sets: "
        f"{[sub.name for sub, _ in found]}; pass one of them")


# ---------------------------------------------------------------------------- public
def _image_sizes(image_size, count: int) -> list[tuple[int, int]] | None:
    if image_size is None:
        return None
    sizes = np.asarray(image_size)
    if sizes.shape == (2,):
        sizes = np.broadcast_to(sizes, (count, 2))
    if sizes.shape != (count, 2) or not np.all(np.equal(np.round(sizes), sizes)) \
            or np.any(sizes <= 0):
        raise ValueError(f"load_cameras: expected image_size (width, height) or {count} such "
                         f"positive integer pairs, got {image_size!r}")
    return [(int(w), int(h)) for w, h in sizes]


def load_cameras(
    path: str | Path,
    image_size: Sequence[int] | Sequence[Sequence[int]] | None = None,
    unit_mm: float = 1.0,
) -> Cameras:
    """Load a camera set, detecting the format by content (see the module docstring).

    `path` may be:

    - one file: an own-format file (all its views), or a single foreign camera;
    - a folder of per-camera files (`.cal`, `.xml`, `.yml`, `.yaml`, `.json`, `.txt`; one view
      per file, named by the file's stem, in natural order: Camera2 before Camera10), files
      that are not calibrations being skipped;
    - a folder whose subfolders hold one camera each (views named by subfolder, e.g.
      utrecht4's cam1/config.xml ... cam4/config.xml; a subfolder with only an intrinsics file
      and an extrinsics file is merged), or whose single calibration subfolder holds the set
      (a Brown sequence folder with CALIB/, dancer8 with calibration/).

    Args:
        path: file or folder.
        image_size: (width, height) for every view, or one pair per view. Overrides sizes
            stored in the files. Where neither gives one, DEFAULT_IMAGE_SIZE = (640, 480).
        unit_mm: length of the foreign files' world unit in mm; multiplies their translations
            (e.g. 1000 for a projection matrix in metres, as dancer8). The own format is always
            mm and ignores it.

    Returns:
        Cameras in float64 on the CPU (use `.to()`).

    Raises:
        FileNotFoundError: `path` does not exist.
        CalibrationFormatError (a ValueError): the content is not a supported calibration;
            the message names the file and what was expected.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"load_cameras: no such file or folder: {path}")
    if not unit_mm > 0:
        raise ValueError(f"load_cameras: expected unit_mm > 0, got {unit_mm}")
    if path.is_dir():
        views = _load_folder(path)
    else:
        item = _read_file(path)
        views = [(path.stem, item)]
    sets = []
    for name, item in views:
        if isinstance(item, Cameras):
            sets.append(item)
            continue
        if not item.complete:
            missing = [k for k in ("K", "R", "t") if getattr(item, k) is None]
            raise CalibrationFormatError(
                f"{path}: camera {name!r} is incomplete: missing {missing} (expected intrinsics "
                f"CameraMatrix and extrinsics Rotation, Translation)")
        dist = item.dist if item.dist is not None else np.zeros(5)
        size = item.image_size or DEFAULT_IMAGE_SIZE
        sets.append(Cameras(
            K=torch.from_numpy(np.asarray(item.K, dtype=np.float64)[None].copy()),
            dist=torch.from_numpy(np.asarray(dist, dtype=np.float64)[None].copy()),
            R=torch.from_numpy(np.asarray(item.R, dtype=np.float64)[None].copy()),
            t=torch.from_numpy(np.asarray(item.t, dtype=np.float64)[None] * unit_mm),
            image_size=torch.tensor([size], dtype=torch.int64),
            names=(name,),
        ))
    cameras = Cameras.cat(sets)
    sizes = _image_sizes(image_size, cameras.num_views)
    if sizes is not None:
        cameras = Cameras(K=cameras.K, dist=cameras.dist, R=cameras.R, t=cameras.t,
                          image_size=torch.tensor(sizes, dtype=torch.int64), names=cameras.names)
    return cameras
