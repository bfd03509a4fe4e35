"""The default camera rig of the synthetic benchmark: V cameras around a 5 x 5 m room.

World frame: Z up, millimetres, the floor is z = 0 and the room is centred at the origin.
Cameras sit about 2.5 m high close to the walls (the corners first, then the wall midpoints)
and look at the room's centre at 1 m height, so that a person standing or walking in the
middle of the room fills a good part of every view. Their lenses have barrel distortion like
the Brown/HumanEva cameras (k1 about -0.3, k2 about 0.1, small tangential terms), and each
camera differs a little (distortion, principal point) as real calibrated cameras do.
"""
from __future__ import annotations

import math

import torch

from torchtrack.cameras import Cameras
from torchtrack.cameras.projection import distort

__all__ = ["default_rig", "distance_rig", "look_at", "MAX_VIEWS", "DEFAULT_DISTANCE_MM"]

MAX_VIEWS = 8

# unit positions of the cameras on the room's square: corners first, then the wall midpoints
_PLACES = ((1, 1), (-1, 1), (-1, -1), (1, -1), (1, 0), (0, 1), (-1, 0), (0, -1))
# small per-camera differences: (dk1, dk2, p1, p2, dcx px, dcy px)
_JITTER = (
    (0.000, 0.000, 0.0010, -0.0008, 3.0, -2.0),
    (0.012, -0.008, -0.0006, 0.0005, -2.0, 1.5),
    (-0.010, 0.006, 0.0004, 0.0009, 1.0, 2.5),
    (0.006, 0.004, -0.0009, -0.0004, -3.5, -1.0),
    (-0.004, -0.005, 0.0007, 0.0002, 2.0, -3.0),
    (0.008, 0.002, -0.0003, -0.0007, -1.0, 2.0),
    (-0.007, 0.008, 0.0008, 0.0006, 2.5, 1.0),
    (0.003, -0.003, -0.0005, 0.0003, -2.5, -2.5),
)


def look_at(centres: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """World-to-camera rotations of cameras at `centres` looking at `target`, world Z up.

    Args:
        centres: [V, 3] camera centres in world mm.
        target: [3] the point every camera looks at.

    Returns:
        [V, 3, 3] rotations R (x_cam = R (x_world - centre)); rows: image right (x), image
        down (y), viewing direction (z), the OpenCV convention. The horizon stays level.
    """
    forward = target - centres
    forward = forward / torch.linalg.vector_norm(forward, dim=-1, keepdim=True)
    up = torch.zeros_like(forward)
    up[:, 2] = 1.0
    right = torch.linalg.cross(forward, up, dim=-1)
    norm = torch.linalg.vector_norm(right, dim=-1, keepdim=True)
    if bool((norm < 1e-9).any()):
        raise ValueError("look_at: a camera looks straight up or down; its roll is undefined")
    right = right / norm
    down = torch.linalg.cross(forward, right, dim=-1)
    return torch.stack((right, down, forward), dim=-2)


def default_rig(views: int = 4, size: tuple[int, int] = (640, 480), *,
                room_size_mm: float = 5000.0, height_mm: float = 2500.0,
                wall_distance_mm: float = 200.0, target_height_mm: float = 1000.0,
                fov_deg: float = 65.0, k1: float = -0.3, k2: float = 0.1,
                dtype: torch.dtype = torch.float64,
                device: torch.device | str | None = None) -> Cameras:
    """The synthetic benchmark's calibrated cameras.

    Args:
        views: V in 1..8: 1-4 take the room's corners (+x+y, -x+y, -x-y, +x-y), 5-8 the wall
            midpoints (+x, +y, -x, -y).
        size: (width, height) of every image in pixels.
        room_size_mm: side of the square room centred at the origin.
        height_mm: camera height above the floor (z = 0).
        wall_distance_mm: how far inside the walls the cameras stand (per axis).
        target_height_mm: every camera looks at (0, 0, target_height_mm).
        fov_deg: the true horizontal field of view through the lens (the distortion included:
            the left and right image borders on the central row see rays this far apart).
        k1, k2: radial distortion of the first camera (the others differ by about +-0.01).
        dtype, device: of the returned tensors (no tensor input fixes them here).

    Returns:
        Cameras with V views named cam1..camV, image_size (width, height) each.
    """
    if not (isinstance(views, int) and 1 <= views <= MAX_VIEWS):
        raise ValueError(f"default_rig: expected views in 1..{MAX_VIEWS}, got {views!r}")
    if len(size) != 2 or any(int(s) != s or s < 8 for s in size):
        raise ValueError(f"default_rig: expected size (width, height) of integers >= 8, got {size!r}")
    if not 10.0 <= fov_deg <= 120.0:
        raise ValueError(f"default_rig: expected fov_deg in [10, 120], got {fov_deg}")
    half = room_size_mm / 2.0 - wall_distance_mm
    if not (half > 0 and height_mm > 0):
        raise ValueError("default_rig: the cameras must stand inside the room above the floor, "
                         f"got room_size_mm={room_size_mm}, wall_distance_mm={wall_distance_mm}, "
                         f"height_mm={height_mm}")
    w, h = int(size[0]), int(size[1])
    f64 = dict(dtype=torch.float64)
    places = torch.tensor(_PLACES[:views], **f64)
    centres = torch.cat((places * half, torch.full((views, 1), float(height_mm), **f64)), dim=1)
    target = torch.tensor([0.0, 0.0, float(target_height_mm)], **f64)
    R = look_at(centres, target)
    t = -torch.einsum("vij,vj->vi", R, centres)

    jitter = torch.tensor(_JITTER[:views], **f64)
    dist = torch.zeros(views, 5, **f64)
    dist[:, 0] = k1 + jitter[:, 0]
    dist[:, 1] = k2 + jitter[:, 1]
    dist[:, 2:4] = jitter[:, 2:4]
    # focal length so that the border pixels' rays are fov_deg apart (through the distortion)
    x_u = math.tan(math.radians(fov_deg) / 2.0)
    edge = torch.tensor([[x_u, 0.0], [-x_u, 0.0]], **f64).expand(views, 2, 2)
    x_d = distort(edge, dist[:, None])[..., 0]  # [V, 2]
    fx = (w / 2.0) / (0.5 * (x_d[:, 0] - x_d[:, 1]))
    K = torch.zeros(views, 3, 3, **f64)
    K[:, 0, 0] = fx
    K[:, 1, 1] = fx
    K[:, 0, 2] = (w - 1) / 2.0 + jitter[:, 4]
    K[:, 1, 2] = (h - 1) / 2.0 + jitter[:, 5]
    K[:, 2, 2] = 1.0
    size_t = torch.tensor([[w, h]] * views, dtype=torch.int64)
    cams = Cameras(K=K, dist=dist, R=R, t=t, image_size=size_t,
                   names=tuple(f"cam{i + 1}" for i in range(views)))
    return cams.to(device=device, dtype=dtype)


def _default_distance(room_size_mm: float = 5000.0, height_mm: float = 2500.0,
                      wall_distance_mm: float = 200.0, target_height_mm: float = 1000.0) -> float:
    horizontal = math.sqrt(2.0) * (room_size_mm / 2.0 - wall_distance_mm)
    return math.hypot(horizontal, height_mm - target_height_mm)


#: Distance (mm) from each corner camera of :func:`default_rig` to the point it looks at.
DEFAULT_DISTANCE_MM = _default_distance()


def distance_rig(views: int = 4, size: tuple[int, int] = (640, 480), *, distance_mm: float,
                 fov_deg: float = 65.0, height_mm: float = 2500.0, wall_distance_mm: float = 200.0,
                 target_height_mm: float = 1000.0, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None) -> tuple[Cameras, float]:
    """:func:`default_rig` with the corner cameras ``distance_mm`` from the room's centre.

    The room grows or shrinks with the rig (the cameras stay ``wall_distance_mm`` inside its
    walls); the wall-midpoint cameras (views 5-8) stand nearer, by the room's geometry.

    Args:
        distance_mm: from each corner camera's centre to the point it looks at
            (0, 0, target_height_mm); :data:`DEFAULT_DISTANCE_MM` (about 3.58 m) is the default rig.
        fov_deg, height_mm, wall_distance_mm, target_height_mm, views, size, dtype, device: as
            in :func:`default_rig`.
    Returns:
        (cameras, room_size_mm): the rig and the side of the square room it stands in.
    """
    rise = float(height_mm) - float(target_height_mm)
    if not distance_mm > abs(rise) + 100.0:
        raise ValueError(f"distance_rig: expected distance_mm > {abs(rise) + 100.0:.0f} (the cameras "
                         f"stand {rise:.0f} mm above the point they look at), got {distance_mm}")
    horizontal = math.sqrt(float(distance_mm) ** 2 - rise ** 2)
    room = 2.0 * (horizontal / math.sqrt(2.0) + float(wall_distance_mm))
    cams = default_rig(views, size, room_size_mm=room, height_mm=height_mm,
                       wall_distance_mm=wall_distance_mm, target_height_mm=target_height_mm,
                       fov_deg=fov_deg, dtype=dtype, device=device)
    return cams, room
