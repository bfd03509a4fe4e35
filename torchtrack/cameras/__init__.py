"""Batched calibrated cameras: projection, back-projection and calibration file I/O.

    >>> from torchtrack.cameras import Cameras, load_cameras
    >>> cameras = load_cameras("../shared/data/golden/cal")          # doctest: +SKIP
    >>> proj = cameras.project(points)  # [N, P, 3] mm -> uv [V, N, P, 2]  # doctest: +SKIP
"""
from torchtrack.cameras.cameras import Cameras, Projection
from torchtrack.cameras.formats import (
    CalibrationFormatError,
    decompose_projection_matrix,
    matrix_to_rodrigues,
    rodrigues_to_matrix,
)
from torchtrack.cameras.io import DEFAULT_IMAGE_SIZE, load_cameras, save_cameras
from torchtrack.cameras.projection import (
    distort,
    normalized_to_pixels,
    pixels_to_normalized,
    project_points,
    undistort,
    world_to_camera,
)

__all__ = [
    "Cameras",
    "Projection",
    "CalibrationFormatError",
    "DEFAULT_IMAGE_SIZE",
    "load_cameras",
    "save_cameras",
    "distort",
    "undistort",
    "project_points",
    "world_to_camera",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "decompose_projection_matrix",
    "rodrigues_to_matrix",
    "matrix_to_rodrigues",
]
