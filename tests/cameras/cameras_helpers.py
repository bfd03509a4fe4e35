"""Shared builders for the camera tests (not a test module)."""
from __future__ import annotations

import numpy as np
import torch

from torchtrack.cameras import Cameras


def look_at(eye: np.ndarray, target: np.ndarray,
            roll: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera R [3, 3], t [3] of a camera at `eye` looking at `target`, world z up,
    image v pointing roughly down the world z axis."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world
    c, s = np.cos(roll), np.sin(roll)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R
    return R, -R @ eye


def random_cameras(num_views: int = 3, seed: int = 0, skew: bool = True,
                   distortion: bool = True, size: tuple[int, int] = (640, 480)) -> Cameras:
    """Random cameras about 3.5 m from the origin, looking at (0, 0, 900), float64 CPU."""
    rng = np.random.default_rng(seed)
    K, dist, R, t = [], [], [], []
    for _ in range(num_views):
        angle = rng.uniform(0, 2 * np.pi)
        eye = np.array([3500 * np.cos(angle), 3500 * np.sin(angle), rng.uniform(1500, 2800)])
        Rv, tv = look_at(eye, np.array([0.0, 0.0, 900.0]), roll=rng.uniform(-0.2, 0.2))
        fx = rng.uniform(500, 900)
        fy = fx * rng.uniform(0.95, 1.05)
        alpha = rng.uniform(-2e-3, 2e-3) if skew else 0.0
        K.append([[fx, fx * alpha, size[0] / 2 + rng.uniform(-20, 20)],
                  [0, fy, size[1] / 2 + rng.uniform(-20, 20)], [0, 0, 1]])
        if distortion:
            dist.append([rng.uniform(-0.4, -0.1), rng.uniform(0.0, 0.2), rng.uniform(-2e-3, 2e-3),
                         rng.uniform(-2e-3, 2e-3), rng.uniform(-0.03, 0.03)])
        else:
            dist.append([0.0] * 5)
        R.append(Rv)
        t.append(tv)
    as_t = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    return Cameras(K=as_t(K), dist=as_t(dist), R=as_t(R), t=as_t(t),
                   image_size=[list(size)] * num_views)


def random_points(n: int, seed: int = 1) -> np.ndarray:
    """[n, 3] world points in a person-sized box (x, y in +-700 mm, z in 100..1800 mm)."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-700, 700, n), rng.uniform(-700, 700, n),
                     rng.uniform(100, 1800, n)], axis=-1)
