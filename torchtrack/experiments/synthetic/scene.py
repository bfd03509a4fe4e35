"""The synthetic room: floor, walls, ceiling and clutter boxes, traced analytically.

World Z up, mm, floor z = 0, the room a box [-h, h] x [-h, h] x [0, height] centred at the
origin. Textures (wooden floor planks, wallpaper stripes, skirting boards, picture frames,
boxes with their own colours) give the background the edges real rooms have. The boxes stand
against the walls, between the corner cameras' lines of sight, and are lower than the cameras'
rays to the middle of the room, so they never hide the person's usual area from a camera.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from torchtrack.experiments.synthetic.textures import fractal_noise, grid_lines, hash2, stripes, value_noise

__all__ = ["Room", "RoomHit", "default_room", "trace_room", "FLOOR", "WALL", "CEILING", "BOX"]

FLOOR, WALL, CEILING, BOX = 0, 1, 2, 3
"""Surface kinds of `RoomHit.surface` (a box's index b is BOX + b)."""

# (x0, y0, x1, y1, height) mm, and colour; against the walls, off the room's diagonals
_BOXES = (
    ((700.0, 2100.0, 1500.0, 2500.0, 750.0), (0.55, 0.30, 0.18)),    # low cabinet, +y wall
    ((-1700.0, 2150.0, -900.0, 2500.0, 1100.0), (0.30, 0.42, 0.30)),  # shelf, +y wall
    ((-2500.0, 500.0, -2050.0, 1400.0, 800.0), (0.62, 0.58, 0.42)),  # chest, -x wall
    ((-2500.0, -1500.0, -2150.0, -900.0, 450.0), (0.25, 0.25, 0.55)),  # bench, -x wall
    ((-600.0, -2500.0, 400.0, -2150.0, 700.0), (0.70, 0.68, 0.62)),   # desk, -y wall
    ((2100.0, -1600.0, 2500.0, -700.0, 1000.0), (0.45, 0.20, 0.22)),  # cupboard, +x wall
    ((2150.0, 600.0, 2500.0, 1300.0, 550.0), (0.36, 0.30, 0.26)),     # crate, +x wall
)


@dataclass(frozen=True, eq=False)
class Room:
    """A box-shaped room with clutter.

    Attributes:
        half_size_mm: half the side of the square floor (the walls are at +-half_size_mm).
        height_mm: ceiling height.
        boxes: [B, 2, 3] axis-aligned boxes (min corner, max corner), world mm.
        box_colours: [B, 3] base albedo of each box in [0, 1].
        wall_colours: [4, 3] albedo of the walls at +x, -x, +y, -y.
        floor_colour: [3] base albedo of the wooden floor.
    """

    half_size_mm: float = 2500.0
    height_mm: float = 2800.0
    boxes: Tensor = field(default_factory=lambda: _default_boxes()[0])
    box_colours: Tensor = field(default_factory=lambda: _default_boxes()[1])
    wall_colours: Tensor = field(default_factory=lambda: torch.tensor(
        [[0.78, 0.74, 0.62], [0.62, 0.70, 0.76], [0.80, 0.70, 0.66], [0.70, 0.76, 0.64]],
        dtype=torch.float64))
    floor_colour: Tensor = field(default_factory=lambda: torch.tensor(
        [0.56, 0.40, 0.25], dtype=torch.float64))

    def __post_init__(self) -> None:
        if not (self.half_size_mm > 0 and self.height_mm > 0):
            raise ValueError(f"Room: expected positive sizes, got half_size_mm={self.half_size_mm}, "
                             f"height_mm={self.height_mm}")
        b = self.boxes
        if b.ndim != 3 or b.shape[1:] != (2, 3):
            raise ValueError(f"Room: expected boxes [B, 2, 3], got {list(b.shape)}")
        if self.box_colours.shape != (b.shape[0], 3):
            raise ValueError(f"Room: expected box_colours [{b.shape[0]}, 3], "
                             f"got {list(self.box_colours.shape)}")
        if bool((b[:, 1] <= b[:, 0]).any()):
            raise ValueError("Room: every box needs max corner > min corner")
        if self.wall_colours.shape != (4, 3) or self.floor_colour.shape != (3,):
            raise ValueError("Room: expected wall_colours [4, 3] and floor_colour [3]")


def _default_boxes() -> tuple[Tensor, Tensor]:
    boxes = torch.tensor([[[x0, y0, 0.0], [x1, y1, h]] for (x0, y0, x1, y1, h), _ in _BOXES],
                         dtype=torch.float64)
    colours = torch.tensor([c for _, c in _BOXES], dtype=torch.float64)
    return boxes, colours


def default_room(clutter: bool = True, size_mm: float = 5000.0) -> Room:
    """The benchmark's 5 x 5 x 2.8 m room; `clutter=False` leaves out the boxes.

    `size_mm`: the side of the square floor; the furniture keeps its size and moves with the
    walls (its horizontal offsets from the walls stay the same).
    """
    if not size_mm > 1000.0:
        raise ValueError(f"default_room: expected size_mm > 1000, got {size_mm}")
    if clutter:
        half = size_mm / 2.0
        if half == 2500.0:
            return Room()
        boxes, colours = _default_boxes()
        shift = torch.sign(boxes[:, :, :2].mean(1, keepdim=True)) * (half - 2500.0)   # toward its walls
        wall = (boxes[:, :, :2].abs() >= 2500.0 - 500.0).any(1, keepdim=True)           # [B, 1, 2] near a wall
        boxes = boxes.clone()
        boxes[:, :, :2] = boxes[:, :, :2] + torch.where(wall, shift, torch.zeros_like(shift))
        return Room(half_size_mm=half, boxes=boxes, box_colours=colours)
    return Room(half_size_mm=size_mm / 2.0, boxes=torch.zeros(0, 2, 3, dtype=torch.float64),
                box_colours=torch.zeros(0, 3, dtype=torch.float64))


@dataclass(frozen=True, eq=False)
class RoomHit:
    """Where M rays from inside the room first meet it.

    Attributes:
        depth: [M] ray parameter t (mm along unit directions).
        points: [M, 3] hit points, world mm.
        normals: [M, 3] unit surface normals facing the ray.
        albedo: [M, 3] surface colour in [0, 1].
        surface: [M] int64: FLOOR, WALL, CEILING, or BOX + box index.
    """

    depth: Tensor
    points: Tensor
    normals: Tensor
    albedo: Tensor
    surface: Tensor


def _safe(d: Tensor) -> Tensor:
    eps = 1e-12
    return torch.where(d.abs() < eps, torch.full_like(d, eps), d)


def trace_room(room: Room, origins: Tensor, directions: Tensor) -> RoomHit:
    """Intersect rays that start inside the room with its surfaces.

    Args:
        room: the scene.
        origins: [M, 3] ray origins inside the room, world mm.
        directions: [M, 3] unit directions.

    Returns:
        RoomHit of the nearest surface per ray (the room is closed, so every ray hits).
    """
    if origins.ndim != 2 or origins.shape[-1] != 3 or directions.shape != origins.shape:
        raise ValueError(f"trace_room: expected origins and directions [M, 3], got "
                         f"{list(origins.shape)} and {list(directions.shape)}")
    dtype, device = directions.dtype, directions.device
    o, d = origins, _safe(directions)
    h = room.half_size_mm
    lo = torch.tensor([-h, -h, 0.0], dtype=dtype, device=device)
    hi = torch.tensor([h, h, room.height_mm], dtype=dtype, device=device)
    # leaving the room's box: per axis the plane ahead
    t_axis = torch.where(d > 0, (hi - o) / d, (lo - o) / d)  # [M, 3]
    t_room, axis = t_axis.min(dim=-1)
    normal = torch.zeros_like(o)
    normal.scatter_(1, axis[:, None], -torch.sign(d.gather(1, axis[:, None])))
    surface = torch.where(axis == 2, torch.where(d[:, 2] < 0, FLOOR, CEILING), WALL)
    depth = t_room
    if room.boxes.shape[0]:
        boxes = room.boxes.to(dtype=dtype, device=device)  # [B, 2, 3]
        t1 = (boxes[None, :, 0] - o[:, None]) / d[:, None]  # [M, B, 3]
        t2 = (boxes[None, :, 1] - o[:, None]) / d[:, None]
        t_min = torch.minimum(t1, t2)
        t_near, near_axis = t_min.max(dim=-1)  # [M, B]
        t_far = torch.maximum(t1, t2).min(dim=-1).values
        valid = (t_near <= t_far) & (t_near > 0)
        t_near = torch.where(valid, t_near, torch.full_like(t_near, float("inf")))
        t_box, box = t_near.min(dim=-1)  # [M]
        in_box = t_box < depth
        box_axis = near_axis.gather(1, box[:, None])  # [M, 1]
        box_normal = torch.zeros_like(o)
        box_normal.scatter_(1, box_axis, -torch.sign(d.gather(1, box_axis)))
        depth = torch.where(in_box, t_box, depth)
        normal = torch.where(in_box[:, None], box_normal, normal)
        surface = torch.where(in_box, BOX + box, surface)
    points = o + depth[:, None] * directions
    albedo = room_albedo(room, points, normal, surface)
    return RoomHit(depth=depth, points=points, normals=normal, albedo=albedo, surface=surface)


def room_albedo(room: Room, points: Tensor, normals: Tensor, surface: Tensor) -> Tensor:
    """Procedural colour of room points (each surface kind's texture on its own points only).

    Args:
        points: [M, 3] world mm on the room's surfaces.
        normals: [M, 3] their unit normals.
        surface: [M] surface kinds (see `RoomHit`).

    Returns:
        [M, 3] albedo in [0, 1].
    """
    albedo = torch.empty_like(points)
    kinds = ((surface == FLOOR, _floor_albedo), (surface == WALL, _wall_albedo),
             (surface == CEILING, _ceiling_albedo), (surface >= BOX, _box_albedo))
    for where, texture in kinds:  # four surface kinds, each on its own subset of points
        idx = where.nonzero().squeeze(1)
        if idx.numel():
            albedo[idx] = texture(room, points[idx], normals[idx], surface[idx])
    return albedo.clamp(0.0, 1.0)


def _floor_albedo(room: Room, points: Tensor, normals: Tensor, surface: Tensor) -> Tensor:
    """Wooden planks 160 mm x 1300 mm along x, staggered, per-plank tint, grain and gaps."""
    dtype, device = points.dtype, points.device
    x, y = points[:, 0], points[:, 1]
    plank_row = torch.floor(y / 160.0)
    shift = 650.0 * torch.remainder(plank_row, 2.0)
    plank_col = torch.floor((x + shift) / 1300.0)
    tint = hash2(plank_col.long(), plank_row.long(), 3, dtype)
    grain = fractal_noise((x + shift) / 90.0, y / 9.0, seed=5)
    gaps = grid_lines(x, y, 1300.0, 160.0, 9.0, offset_rows=True)
    base = room.floor_colour.to(dtype=dtype, device=device)
    floor = base * (0.80 + 0.35 * tint[:, None]) * (0.85 + 0.25 * grain[:, None])
    return floor * (1.0 - 0.6 * gaps[:, None])


def _wall_albedo(room: Room, points: Tensor, normals: Tensor, surface: Tensor) -> Tensor:
    """Striped wallpaper, a white skirting board, and picture frames on some wall cells."""
    dtype, device = points.dtype, points.device
    x, y, z = points.unbind(-1)
    on_x_wall = normals[:, 0].abs() > 0.5
    s = torch.where(on_x_wall, y, x)
    wall_index = torch.where(on_x_wall, torch.where(normals[:, 0] < 0, 0, 1),
                             torch.where(normals[:, 1] < 0, 2, 3))
    wall = room.wall_colours.to(dtype=dtype, device=device)[wall_index]
    paper = stripes(s, 240.0, duty=0.5, soft=0.1)
    speck = value_noise(s / 25.0, z / 25.0, seed=11)
    wall = wall * (0.93 + 0.07 * paper[:, None]) * (0.96 + 0.06 * speck[:, None])
    skirting = (z < 110.0)[:, None]
    wall = torch.where(skirting, torch.full_like(wall, 0.92), wall)
    # picture frames: per 1100 mm cell of the wall, maybe one frame 1350..1950 mm high
    cell = torch.floor((s + 4000.0) / 1100.0)
    key = hash2(cell.long(), wall_index, 23, dtype)
    u = torch.remainder(s + 4000.0, 1100.0)
    inside = (u > 300.0) & (u < 800.0) & (z > 1350.0) & (z < 1950.0) & (key > 0.35)
    border = inside & ~((u > 330.0) & (u < 770.0) & (z > 1380.0) & (z < 1920.0))
    picture = torch.stack((0.25 + 0.6 * key, 0.75 - 0.5 * key, 0.35 + 0.3 * speck), dim=-1)
    picture = picture * (0.6 + 0.4 * stripes(z + 31.0 * key, 140.0)[:, None])
    wall = torch.where(inside[:, None], picture, wall)
    return torch.where(border[:, None], torch.full_like(wall, 0.12), wall)


def _ceiling_albedo(room: Room, points: Tensor, normals: Tensor, surface: Tensor) -> Tensor:
    """Off-white ceiling with faint 600 mm panels."""
    panels = grid_lines(points[:, 0], points[:, 1], 600.0, 600.0, 12.0)
    return torch.full_like(points, 0.88) * (1.0 - 0.25 * panels[:, None])


def _box_albedo(room: Room, points: Tensor, normals: Tensor, surface: Tensor) -> Tensor:
    """Each box's own colour, horizontal boards with dark joints, wood noise, a dark top rim."""
    dtype, device = points.dtype, points.device
    x, y, z = points.unbind(-1)
    b = surface - BOX
    colour = room.box_colours.to(dtype=dtype, device=device)[b]
    top = room.boxes.to(dtype=dtype, device=device)[b, 1, 2]
    boards = grid_lines(x + y, z, 1.0e9, 180.0, 10.0)
    wood = value_noise((x + y) / 60.0, z / 15.0, seed=29)
    box = colour * (0.85 + 0.25 * wood[:, None]) * (1.0 - 0.45 * boards[:, None])
    rim = ((top - z) < 25.0) & (normals[:, 2].abs() < 0.5)
    return torch.where(rim[:, None], box * 0.45, box)
