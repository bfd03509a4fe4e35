"""Parsers of foreign calibration files into numpy camera records (no torch, no cv2).

Each parser takes a file's text and returns a `CameraRecord` (float64 numpy arrays in
torchtrack's convention: x_cam = R x_world + t) or raises `CalibrationFormatError`. Foreign
conventions are converted here and nowhere else. `torchtrack.cameras.io` dispatches to them.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

__all__ = [
    "CalibrationFormatError",
    "CameraRecord",
    "rodrigues_to_matrix",
    "matrix_to_rodrigues",
    "decompose_projection_matrix",
    "parse_cal",
    "parse_projection_matrix",
    "read_opencv_storage",
    "opencv_record",
]


class CalibrationFormatError(ValueError):
    """A calibration file that cannot be read; the message names the file and what was
    expected."""


@dataclass(frozen=True, eq=False)
class CameraRecord:
    """One camera as parsed from a file, float64 numpy, or a partial one (None fields).

    Attributes:
        K: [3, 3] intrinsics or None. dist: [5] (k1, k2, p1, p2, k3) or None.
        R: [3, 3] world-to-camera rotation or None. t: [3] translation in file units or None.
        image_size: (width, height) if the file states it, else None.
    """

    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    image_size: tuple[int, int] | None = None

    @property
    def has_intrinsics(self) -> bool:
        return self.K is not None

    @property
    def has_extrinsics(self) -> bool:
        return self.R is not None and self.t is not None

    @property
    def complete(self) -> bool:
        return self.has_intrinsics and self.has_extrinsics


# ------------------------------------------------------------------------------ geometry
def rodrigues_to_matrix(omega: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] of a Rodrigues (axis * angle) vector [3]."""
    omega = np.asarray(omega, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(omega))
    if theta < 1e-12:
        wx = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]],
                       [-omega[1], omega[0], 0]])
        return np.eye(3) + wx
    k = omega / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx)


def matrix_to_rodrigues(R: np.ndarray) -> np.ndarray:
    """Rodrigues vector [3] of a rotation matrix [3, 3] (angle in [0, pi])."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    theta = float(np.arccos(cos))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-12:
        return axis / 2
    if np.pi - theta < 1e-6:  # near pi: axis from the symmetric part
        S = (R + np.eye(3)) / 2
        k = np.sqrt(np.clip(np.diag(S), 0, None))
        i = int(np.argmax(k))
        k = S[i] / k[i]
        return k / np.linalg.norm(k) * theta
    return axis / (2 * np.sin(theta)) * theta


def decompose_projection_matrix(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a 3x4 projection matrix P ~ K [R | t] (any nonzero scale, either sign).

    Returns:
        K [3, 3] upper-triangular with positive diagonal and K[2, 2] = 1 (skew kept),
        R [3, 3] proper rotation (det +1), t [3], such that P = lambda K [R | t], lambda != 0.
    """
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    M = P[:, :3]
    det = np.linalg.det(M)
    magnitude = float(np.abs(M).max())
    if not np.isfinite(det) or magnitude == 0 or abs(det) < 1e-12 * magnitude**3:
        raise ValueError("the left 3x3 block of P is singular; not a finite camera")
    if det < 0:  # P is defined up to scale: flip its sign so that R has det +1
        P = -P
        M = -M
    # RQ decomposition M = K R via QR of the row/column-reversed transpose.
    flip = np.eye(3)[::-1]
    Q, U = np.linalg.qr((flip @ M).T)
    K = flip @ U.T @ flip
    R = flip @ Q.T
    signs = np.diag(np.sign(np.diag(K)))  # make diag(K) positive; signs @ signs = I
    K = K @ signs
    R = signs @ R
    scale = K[2, 2]
    t = np.linalg.solve(K, P[:, 3])
    K = K / scale
    K[1, 0] = K[2, 0] = K[2, 1] = 0.0
    K[2, 2] = 1.0
    return K, R, t


# ---------------------------------------------------------------------------------- .cal
def _numbers(text: str) -> np.ndarray | None:
    """All whitespace-separated numbers of `text`, or None if any token is not a number."""
    tokens = text.split()
    try:
        return np.array([float(tok) for tok in tokens], dtype=np.float64)
    except ValueError:
        return None


def parse_cal(text: str, path: Path | str) -> CameraRecord:
    """Brown/HumanEva (Bouguet) `.cal`: fc(2) cc(2) alpha_c kc(5) R(9, row-major) T(3)
    [omc(3)], whitespace-separated; omc (the Rodrigues vector of R) is ignored."""
    values = _numbers(text)
    if values is None or values.size not in (22, 25):
        got = "non-numeric text" if values is None else f"{values.size} numbers"
        raise CalibrationFormatError(
            f"{path}: expected a Brown .cal file of 22 or 25 numbers (fc(2) cc(2) alpha_c kc(5) "
            f"R(9) T(3) [omc(3)]), got {got}")
    fx, fy, cx, cy, alpha = values[:5]
    K = np.array([[fx, fx * alpha, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraRecord(K=K, dist=values[5:10].copy(), R=values[10:19].reshape(3, 3).copy(),
                        t=values[19:22].copy())


# ------------------------------------------------------------------- projection matrices
def parse_projection_matrix(values: np.ndarray, path: Path | str) -> CameraRecord:
    """A 3x4 projection matrix given as 12 numbers, row-major; no distortion."""
    try:
        K, R, t = decompose_projection_matrix(values)
    except ValueError as err:
        raise CalibrationFormatError(f"{path}: invalid 3x4 projection matrix: {err}") from None
    return CameraRecord(K=K, dist=np.zeros(5), R=R, t=t)


# --------------------------------------------------------------------- OpenCV FileStorage
_KEYS = {
    "K": ("cameramatrix", "camera_matrix", "k", "intrinsic", "intrinsics", "intrinsicmatrix",
          "intrinsic_matrix", "m"),
    "dist": ("distortioncoeffs", "distortion_coefficients", "distortion_coeffs", "dist_coeffs",
             "distcoeffs", "distortion", "dist", "d"),
    "R": ("rotation", "rotationmatrix", "rotation_matrix", "rvec", "r", "om"),
    "t": ("translation", "translationvector", "translation_vector", "tvec", "t"),
}


def _xml_value(element: ET.Element, path: Path | str):
    """An OpenCV XML node: an opencv-matrix as a [rows, cols] array, else its text/numbers."""
    if element.get("type_id") == "opencv-matrix":
        fields = {child.tag: (child.text or "") for child in element}
        try:
            rows, cols = int(fields["rows"]), int(fields["cols"])
            data = np.array(fields["data"].split(), dtype=np.float64)
        except (KeyError, ValueError) as err:
            raise CalibrationFormatError(
                f"{path}: malformed opencv-matrix <{element.tag}> (expected rows, cols, dt, "
                f"data): {err}") from None
        if data.size != rows * cols:
            raise CalibrationFormatError(
                f"{path}: opencv-matrix <{element.tag}> has {data.size} values, expected "
                f"rows x cols = {rows * cols}")
        return data.reshape(rows, cols)
    if len(element):
        return None  # nested map/sequence: not used for calibration
    text = (element.text or "").strip()
    numbers = _numbers(text)
    if numbers is not None and numbers.size:
        return numbers if numbers.size > 1 else float(numbers[0])
    return text


class _OpenCVYamlLoader(yaml.SafeLoader):
    """pyyaml loader that accepts OpenCV's `!!opencv-matrix` (and `!!opencv-nd-matrix`)."""


def _construct_opencv_matrix(loader, node):
    mapping = loader.construct_mapping(node, deep=True)
    data = np.asarray(mapping.get("data", []), dtype=np.float64)
    if "rows" in mapping and "cols" in mapping:
        return data.reshape(int(mapping["rows"]), int(mapping["cols"]))
    if "sizes" in mapping:
        return data.reshape([int(s) for s in mapping["sizes"]])
    return data


for _tag in ("tag:yaml.org,2002:opencv-matrix", "tag:yaml.org,2002:opencv-nd-matrix"):
    _OpenCVYamlLoader.add_constructor(_tag, _construct_opencv_matrix)


def read_opencv_storage(text: str, path: Path | str) -> dict:
    """Top-level entries of an OpenCV FileStorage XML or YAML text (matrices as arrays)."""
    stripped = text.lstrip()
    if stripped.startswith("<"):
        try:
            root = ET.fromstring(text)
        except ET.ParseError as err:
            raise CalibrationFormatError(f"{path}: not well-formed XML: {err}") from None
        if root.tag != "opencv_storage":
            raise CalibrationFormatError(
                f"{path}: expected an OpenCV FileStorage XML (<opencv_storage>), got <{root.tag}>")
        return {child.tag: _xml_value(child, path) for child in root}
    # OpenCV writes "%YAML:1.0" (not valid YAML 1.1): drop directive lines before parsing.
    body = "\n".join(line for line in text.splitlines() if not line.startswith("%YAML"))
    try:
        content = yaml.load(body, Loader=_OpenCVYamlLoader)
    except yaml.YAMLError as err:
        raise CalibrationFormatError(
            f"{path}: not valid YAML (expected OpenCV FileStorage or torchtrack YAML): {err}"
        ) from None
    if not isinstance(content, dict):
        raise CalibrationFormatError(
            f"{path}: expected a YAML mapping of OpenCV entries, got {type(content).__name__}")
    return {key: (np.asarray(v, dtype=np.float64) if isinstance(v, list) else v)
            for key, v in content.items()}


def _find(entries: dict, what: str):
    lowered = {str(key).lower(): value for key, value in entries.items()}
    for key in _KEYS[what]:
        if key in lowered and lowered[key] is not None:
            return key, lowered[key]
    return None, None


def _image_size(entries: dict, path: Path | str) -> tuple[int, int] | None:
    lowered = {str(key).lower().replace("_", ""): value for key, value in entries.items()}
    for key in ("imagesize", "imgsize", "resolution", "size"):
        if key in lowered:
            value = np.asarray(lowered[key], dtype=np.float64).reshape(-1)
            if value.size != 2:
                raise CalibrationFormatError(
                    f"{path}: expected {key} as 2 numbers (width, height), got {value.size}")
            return int(value[0]), int(value[1])
    for wk, hk in (("imagewidth", "imageheight"), ("width", "height"), ("imgwidth", "imgheight")):
        if wk in lowered and hk in lowered:
            return int(float(lowered[wk])), int(float(lowered[hk]))
    return None


def _distortion(value, path: Path | str) -> np.ndarray:
    coeffs = np.asarray(value, dtype=np.float64).reshape(-1)
    if coeffs.size == 0:
        return np.zeros(5)
    if coeffs.size == 4:
        return np.concatenate([coeffs, [0.0]])
    if coeffs.size == 5:
        return coeffs
    if coeffs.size in (8, 12, 14) and not np.any(coeffs[5:]):
        return coeffs[:5].copy()
    raise CalibrationFormatError(
        f"{path}: expected 4 or 5 distortion coefficients (k1, k2, p1, p2[, k3]), got "
        f"{coeffs.size} (the rational / thin-prism / tilted models are not supported)")


def opencv_record(entries: dict, path: Path | str) -> CameraRecord:
    """A (possibly partial) camera from OpenCV FileStorage entries.

    Recognised keys (case-insensitive): CameraMatrix / camera_matrix / K; DistortionCoeffs /
    distortion_coefficients / D (4 or 5 values, OpenCV order); Rotation / R / rvec (a 3-vector
    Rodrigues or a 3x3 matrix); Translation / T / tvec (3 values); the image size from
    image_width + image_height, ImageSize / Resolution (w, h), or Width + Height.
    """
    _, K = _find(entries, "K")
    _, dist = _find(entries, "dist")
    rkey, R = _find(entries, "R")
    _, t = _find(entries, "t")
    if K is not None:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise CalibrationFormatError(f"{path}: expected a 3x3 camera matrix, got {K.shape}")
        if K[2, 2] == 0:
            raise CalibrationFormatError(f"{path}: camera matrix has K[2, 2] = 0")
        K = K / K[2, 2]
        if np.any(K[[1, 2, 2], [0, 0, 1]] != 0):
            raise CalibrationFormatError(
                f"{path}: expected an upper-triangular camera matrix, got {K.tolist()}")
    if R is not None:
        R = np.asarray(R, dtype=np.float64)
        if R.size == 3:
            R = rodrigues_to_matrix(R)
        elif R.size == 9:
            R = R.reshape(3, 3)
        else:
            raise CalibrationFormatError(
                f"{path}: expected {rkey} as a Rodrigues 3-vector or a 3x3 matrix, got "
                f"{R.size} values")
    if t is not None:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if t.size != 3:
            raise CalibrationFormatError(f"{path}: expected a 3-vector translation, got {t.size}")
    return CameraRecord(K=K, dist=None if dist is None else _distortion(dist, path), R=R, t=t,
                        image_size=_image_size(entries, path))


# --------------------------------------------------------------------------- dispatching
_XML_NUMBERS = re.compile(r"^\s*(<\?xml[^>]*\?>)?\s*<(\w+)[^>]*>(?P<body>[^<]*)</\2>\s*$", re.S)


def parse_foreign(text: str, path: Path | str) -> CameraRecord:
    """Detect a single-camera foreign format by content and parse it.

    OpenCV FileStorage XML/YAML (by `<opencv_storage>` or `%YAML` / known keys), a 3x4
    projection matrix (12 numbers, bare or as the text of one XML element), or a Brown
    `.cal` (22 or 25 numbers).
    """
    numbers = _numbers(text)
    if numbers is None:
        match = _XML_NUMBERS.match(text)
        if match:
            numbers = _numbers(match.group("body"))
    if numbers is not None:
        if numbers.size == 12:
            return parse_projection_matrix(numbers, path)
        if numbers.size in (22, 25):
            return parse_cal(text, path)
        raise CalibrationFormatError(
            f"{path}: a list of {numbers.size} numbers is neither a 3x4 projection matrix (12) "
            f"nor a Brown .cal (22 or 25)")
    entries = read_opencv_storage(text, path)
    record = opencv_record(entries, path)
    if record.K is None and record.R is None and record.t is None:
        raise CalibrationFormatError(
            f"{path}: no camera found: expected OpenCV entries CameraMatrix, DistortionCoeffs, "
            f"Rotation, Translation; got {sorted(entries)}")
    return record
