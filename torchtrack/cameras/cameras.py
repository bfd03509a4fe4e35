"""A batched set of V calibrated cameras and its projection / back-projection."""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torchtrack.cameras.fisheye import fisheye_directions, project_points_fisheye
from torchtrack.cameras.projection import (
    pixels_to_normalized,
    project_points,
    undistort,
    world_to_camera,
)
from torchtrack.cameras.validation import camera_problems, depths, scene_centre

__all__ = ["Cameras", "Projection"]


@dataclass(frozen=True, eq=False)
class Projection:
    """World points seen by V cameras.

    Attributes:
        uv: [V, N, P, 2] distorted pixel coordinates (u right, v down; the centre of the
            top-left pixel is (0, 0)).
        depth: [V, N, P] Zc, the depth along the optical axis in mm (negative behind).
        inside: [V, N, P] bool: depth > 0 and the point lies on the image's pixel area,
            -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5, i.e. the nearest pixel
            (floor(u + 0.5), floor(v + 0.5)) is a valid (column, row). Samplers with another
            rounding rule (bodytrack reads img[int(v + 0.5), int(u + 0.5)] with C truncation,
            which also accepts u, v in (-1.5, -0.5)) should apply their own rule to `uv`.
    """

    uv: Tensor
    depth: Tensor
    inside: Tensor


def _shape(x: Tensor) -> list[int]:
    return list(x.shape)


@dataclass(frozen=True, eq=False)
class Cameras:
    """V calibrated cameras, batched: pinhole with Bouguet/OpenCV distortion, or (per view)
    the equidistant fisheye model of OpenCV's `cv2.fisheye`.

    x_cam = R x_world + t (mm); pixels follow `torchtrack.cameras.projection` (pinhole) and
    `torchtrack.cameras.fisheye` (fisheye).

    Attributes:
        K: [V, 3, 3] intrinsics [[fx, fx * alpha_c, cx], [0, fy, cy], [0, 0, 1]].
        dist: [V, 5] distortion: (k1, k2, p1, p2, k3), OpenCV / Bouguet order, for pinhole
            views; (k1, k2, k3, k4, 0) for fisheye views.
        R: [V, 3, 3] world-to-camera rotations.
        t: [V, 3] world-to-camera translations in mm.
        image_size: [V, 2] int64 (width, height) in pixels. The constructor also accepts one
            (width, height) for all views and any integer sequence / tensor, and stores
            [V, 2] int64 on K's device.
        names: V view names; default ("cam1", ..., "camV").
        fisheye: [V] bool, True where a view uses the fisheye model; default all False
            (None, a bool for all views or any bool sequence is accepted).

    K, dist, R and t share one floating dtype and device; image_size and fisheye live on
    that device. A set whose views are all pinhole runs the pinhole operations only (no fisheye
    branch, no device sync to choose one).
    The class holds no state besides its fields: `.to()` and `.select()` return new sets.
    """

    K: Tensor
    dist: Tensor
    R: Tensor
    t: Tensor
    image_size: Tensor
    names: tuple[str, ...] = ()
    fisheye: Tensor | None = None

    def __post_init__(self) -> None:
        K = self.K
        if not isinstance(K, Tensor) or K.ndim != 3 or K.shape[1:] != (3, 3):
            got = _shape(K) if isinstance(K, Tensor) else type(K).__name__
            raise ValueError(f"Cameras: expected K [V, 3, 3], got {got}")
        if not K.is_floating_point():
            raise TypeError(f"Cameras: expected floating K, got {K.dtype}")
        V = K.shape[0]
        expected = {"dist": (V, 5), "R": (V, 3, 3), "t": (V, 3)}
        for name, shape in expected.items():
            value = getattr(self, name)
            if not isinstance(value, Tensor) or tuple(value.shape) != shape:
                got = _shape(value) if isinstance(value, Tensor) else type(value).__name__
                letters = {"dist": "[V, 5]", "R": "[V, 3, 3]", "t": "[V, 3]"}[name]
                raise ValueError(
                    f"Cameras: expected {name} {letters} with V = {V} (from K), got {got}"
                )
            if value.dtype != K.dtype or value.device != K.device:
                raise ValueError(
                    f"Cameras: {name} is {value.dtype} on {value.device} but K is "
                    f"{K.dtype} on {K.device}; convert them together"
                )
        size = self.image_size
        if not isinstance(size, Tensor):
            size = torch.as_tensor(size, dtype=torch.int64)
        if size.shape == (2,):  # one (width, height) for every view
            size = size.expand(V, 2)
        if size.shape != (V, 2):
            raise ValueError(f"Cameras: expected image_size [V, 2] (width, height) with V = {V}, "
                             f"got {_shape(size)}")
        if size.is_floating_point() or size.dtype == torch.bool:
            raise TypeError(f"Cameras: expected integer image_size, got {size.dtype}")
        if V and bool((size <= 0).any()):
            raise ValueError(f"Cameras: image sizes must be positive, got {size.tolist()}")
        size = size.to(device=K.device, dtype=torch.int64).contiguous()
        object.__setattr__(self, "image_size", size)
        names = tuple(self.names) if self.names else tuple(f"cam{i + 1}" for i in range(V))
        if len(names) != V or not all(isinstance(n, str) for n in names):
            raise ValueError(f"Cameras: expected {V} view names (str), got {names!r}")
        if len(set(names)) != V:
            raise ValueError(f"Cameras: view names must be unique, got {names!r}")
        object.__setattr__(self, "names", names)
        fisheye = self.fisheye
        if fisheye is None:
            fisheye = torch.zeros(V, dtype=torch.bool)
        elif isinstance(fisheye, bool):
            fisheye = torch.full((V,), fisheye, dtype=torch.bool)
        elif not isinstance(fisheye, Tensor):
            fisheye = torch.as_tensor(list(fisheye), dtype=torch.bool)
        if fisheye.dtype != torch.bool or fisheye.shape != (V,):
            raise ValueError(f"Cameras: expected fisheye [V] bool with V = {V}, got "
                             f"{fisheye.dtype} {_shape(fisheye)}")
        fisheye = fisheye.to(device=K.device)
        object.__setattr__(self, "fisheye", fisheye)
        # Python flags, so that projecting never syncs a device to choose the model
        count = int(fisheye.sum()) if V else 0
        object.__setattr__(self, "_models", "pinhole" if count == 0 else
                           "fisheye" if count == V else "mixed")
        lower = torch.stack((K[:, 1, 0], K[:, 2, 0], K[:, 2, 1], K[:, 2, 2] - 1.0), dim=-1)
        if V and bool((lower.detach() != 0).any()):
            raise ValueError("Cameras: K must be upper-triangular with K[2, 2] = 1 "
                             f"(rows [fx, s, cx], [0, fy, cy], [0, 0, 1]), got {K.tolist()}")

    # ----------------------------------------------------------------------------- basics
    @property
    def num_views(self) -> int:
        return int(self.K.shape[0])

    def __len__(self) -> int:
        return self.num_views

    @property
    def device(self) -> torch.device:
        return self.K.device

    @property
    def dtype(self) -> torch.dtype:
        return self.K.dtype

    @property
    def width(self) -> Tensor:
        """[V] int64 image widths."""
        return self.image_size[:, 0]

    @property
    def height(self) -> Tensor:
        """[V] int64 image heights."""
        return self.image_size[:, 1]

    def __repr__(self) -> str:
        sizes = [tuple(s) for s in self.image_size.tolist()]
        models = "" if self._models == "pinhole" else \
            f", fisheye={[bool(f) for f in self.fisheye.tolist()]}"
        return (f"Cameras(V={self.num_views}, names={self.names}, image_size={sizes}{models}, "
                f"dtype={self.dtype}, device={self.device})")

    @property
    def any_fisheye(self) -> bool:
        """Whether some view uses the fisheye model (a Python bool: no device sync)."""
        return self._models != "pinhole"

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> Cameras:
        """A copy on `device`; floating fields cast to `dtype` (image_size stays int64)."""
        if dtype is not None and not dtype.is_floating_point:
            raise TypeError(f"Cameras.to: expected a floating dtype, got {dtype}")
        changes = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, Tensor):
                cast = dtype if value.is_floating_point() else None
                changes[field.name] = value.to(device=device, dtype=cast)
        return dataclasses.replace(self, **changes)

    def select(self, views: int | str | Sequence[int | str] | Tensor) -> Cameras:
        """A subset of views, in the order given.

        Args:
            views: one index or name, or a sequence of indices and/or names, or a [V'] int
                tensor of indices (negative indices count from the end). A single view gives
                a set with V' = 1.
        """
        if isinstance(views, Tensor):
            if views.dtype == torch.bool or views.is_floating_point() or views.ndim > 1:
                raise ValueError(f"Cameras.select: expected a [V'] integer tensor, "
                                 f"got {views.dtype} {_shape(views)}")
            views = views.reshape(-1).tolist()
        elif isinstance(views, (int, str)):
            views = [views]
        V = self.num_views
        index = []
        for view in views:
            if isinstance(view, str):
                if view not in self.names:
                    raise KeyError(
                        f"Cameras.select: no view named {view!r}; views are {self.names}")
                index.append(self.names.index(view))
            elif isinstance(view, int) and not isinstance(view, bool):
                if not -V <= view < V:
                    raise IndexError(f"Cameras.select: view index {view} out of range for V = {V}")
                index.append(view % V)
            else:
                raise TypeError(f"Cameras.select: expected view indices or names, got {view!r}")
        idx = torch.tensor(index, dtype=torch.long, device=self.device)
        changes = {f.name: getattr(self, f.name).index_select(0, idx)
                   for f in dataclasses.fields(self) if isinstance(getattr(self, f.name), Tensor)}
        return dataclasses.replace(self, names=tuple(self.names[i] for i in index), **changes)

    @staticmethod
    def cat(sets: Sequence[Cameras]) -> Cameras:
        """Concatenate camera sets along the view dim (names must stay unique)."""
        if not sets:
            raise ValueError("Cameras.cat: expected at least one camera set")
        first = sets[0]
        tensors = {f.name: torch.cat([getattr(s, f.name) for s in sets], dim=0)
                   for f in dataclasses.fields(first) if isinstance(getattr(first, f.name), Tensor)}
        names = tuple(n for s in sets for n in s.names)
        return Cameras(names=names, **tensors)

    # -------------------------------------------------------------------------- geometry
    @property
    def centres(self) -> Tensor:
        """[V, 3] camera centres in world mm, -R^T t."""
        return -torch.einsum("vji,vj->vi", self.R, self.t)

    @property
    def T_cam_world(self) -> Tensor:
        """[V, 4, 4] world-to-camera rigid transforms."""
        T = torch.zeros(self.num_views, 4, 4, dtype=self.dtype, device=self.device)
        T[:, :3, :3] = self.R
        T[:, :3, 3] = self.t
        T[:, 3, 3] = 1.0
        return T

    @property
    def T_world_cam(self) -> Tensor:
        """[V, 4, 4] camera-to-world rigid transforms (inverse of T_cam_world)."""
        Rt = self.R.transpose(-1, -2)
        T = torch.zeros(self.num_views, 4, 4, dtype=self.dtype, device=self.device)
        T[:, :3, :3] = Rt
        T[:, :3, 3] = self.centres
        T[:, 3, 3] = 1.0
        return T

    @property
    def P(self) -> Tensor:
        """[V, 3, 4] projection matrices K [R | t] (distortion not included)."""
        return self.K @ torch.cat((self.R, self.t[:, :, None]), dim=-1)

    def scaled(self, factor: float) -> Cameras:
        """The cameras for images resized by `factor` (e.g. 0.5 for half resolution).

        Pixel areas scale about the image corner (-0.5, -0.5), so the centre convention is
        kept: u' = factor (u + 0.5) - 0.5, i.e. fx' = factor fx, s' = factor s,
        cx' = factor (cx + 0.5) - 0.5 (likewise fy, cy); the distortion (pinhole or fisheye,
        in normalised coordinates) is unchanged. Sizes become round(factor * size), at least
        1 pixel (halves round to even, as Python's round: 641 * 0.5 -> 320), so the image
        rows and columns a resize produces may differ from factor * size by up to half a
        pixel; a resize to exactly W' x H' is factor W' / W (= H' / H).
        """
        if not factor > 0:
            raise ValueError(f"Cameras.scaled: expected factor > 0, got {factor}")
        S = torch.tensor([[factor, 0.0, 0.5 * factor - 0.5], [0.0, factor, 0.5 * factor - 0.5],
                          [0.0, 0.0, 1.0]], dtype=self.dtype, device=self.device)
        size = torch.round(self.image_size.double() * factor).clamp_min(1).long()
        return dataclasses.replace(self, K=S @ self.K, image_size=size)

    # ---------------------------------------------------------------------- projections
    def to_camera(self, points: Tensor) -> Tensor:
        """World to camera coordinates.

        Args:
            points: [N, P, 3] world mm seen by all views, or [V, N, P, 3] per view.

        Returns:
            [V, N, P, 3] camera coordinates in mm.
        """
        return world_to_camera(self._check_points(points, "to_camera"), self.R, self.t)

    def project(self, points: Tensor) -> Projection:
        """Project world points into every view.

        Args:
            points: [N, P, 3] world points in mm seen by all views, or [V, N, P, 3] one set
                per view (e.g. points that depend on the camera). Same dtype/device as the
                cameras.

        Returns:
            Projection with uv [V, N, P, 2], depth [V, N, P], inside [V, N, P].
        """
        points_cam = world_to_camera(self._check_points(points, "project"), self.R, self.t)
        uv = self._project_cam(points_cam)
        depth = points_cam[..., 2]
        size = self.image_size.to(uv.dtype)[:, None, None, :] - 0.5  # [V, 1, 1, 2]
        inside = ((uv >= -0.5) & (uv < size)).all(dim=-1) & (depth > 0)
        return Projection(uv=uv, depth=depth, inside=inside)

    def rays(self, uv: Tensor, iterations: int = 8) -> tuple[Tensor, Tensor]:
        """Back-project pixels to world rays (undistortion by Newton's method: on (x, y) for
        pinhole views, on the angle theta for fisheye views, whose rays may lie beyond 90
        degrees from the axis).

        Args:
            uv: [V, M, 2] distorted pixel coordinates, M per view.
            iterations: Newton steps of the undistortion (see `projection.undistort`; fisheye
                views take at least 10, see `fisheye.fisheye_directions`).

        Returns:
            origins [V, M, 3] (the camera centres, world mm) and directions [V, M, 3], unit
            vectors in the world frame pointing forward (into positive depth).
        """
        if not isinstance(uv, Tensor) or uv.ndim != 3 or uv.shape[0] != self.num_views \
                or uv.shape[-1] != 2:
            got = _shape(uv) if isinstance(uv, Tensor) else type(uv).__name__
            raise ValueError(f"Cameras.rays: expected uv [V, M, 2] with V = {self.num_views}, "
                             f"got {got}")
        self._check_tensor(uv, "rays", "uv")
        xy_d = pixels_to_normalized(uv, self.K[:, None])
        d_cam = None
        if self._models != "fisheye":
            xy = undistort(xy_d, self.dist[:, None], iterations=iterations)  # [V, M, 2]
            d_cam = torch.cat((xy, torch.ones_like(xy[..., :1])), dim=-1)
        if self._models != "pinhole":
            fish = fisheye_directions(xy_d, self.dist[:, None], iterations=max(iterations, 10))
            d_cam = fish if d_cam is None else torch.where(self.fisheye[:, None, None], fish,
                                                           d_cam)
        d_world = torch.einsum("vji,vmj->vmi", self.R, d_cam)
        directions = d_world / torch.linalg.vector_norm(d_world, dim=-1, keepdim=True)
        origins = self.centres[:, None, :].expand_as(directions)
        return origins, directions

    def _project_cam(self, points_cam: Tensor) -> Tensor:
        """[V, *B, 3] camera coordinates -> [V, *B, 2] pixels, each view with its model."""
        if self._models == "pinhole":
            return project_points(points_cam, self.K, self.dist)
        fish = project_points_fisheye(points_cam, self.K, self.dist)
        if self._models == "fisheye":
            return fish
        pin = project_points(points_cam, self.K, self.dist)
        mask = self.fisheye.reshape(-1, *(1,) * (points_cam.ndim - 1))
        return torch.where(mask, fish, pin)

    # ------------------------------------------------------------------------ validation
    def validate(self, points_world=None) -> Cameras:
        """Check every view's values and, optionally, that given points are in front of
        every camera.

        Values: K finite with positive focal lengths, distortion finite (a fisheye view's
        fifth coefficient zero), R a proper rotation (max |R R^T - I| <= 1e-6 and
        |det R - 1| <= 1e-6), t finite (`torchtrack.cameras.validation`). Readers run the
        same checks on load.

        Args:
            points_world: None, or [3] / [M, 3] world points in mm (tensor, array or
                sequence) that must lie in front of every camera (positive depth), e.g. the
                scene centre (`scene_centre()`) or a known floor point. A camera facing away
                from the scene usually means a wrong axis convention (Qualisys' half turn)
                or a wrong unit.

        Returns:
            self, so that `load_cameras(path).validate(centre)` chains.

        Raises:
            ValueError: naming the first offending camera and what is wrong.
        """
        for v, problem in camera_problems(self.K, self.dist, self.R, self.t, self.image_size,
                                          self.fisheye):
            raise ValueError(f"Cameras.validate: camera {self.names[v]!r}: {problem}")
        if points_world is None:
            return self
        points = torch.as_tensor(points_world, dtype=torch.float64).reshape(-1, 3)
        if not bool(torch.isfinite(points).all()):
            raise ValueError(f"Cameras.validate: points_world must be finite, got "
                             f"{points.tolist()}")
        depth = depths(self.R, self.t, points)  # [V, M]
        for v in range(self.num_views):
            bad = torch.nonzero(depth[v] <= 0).reshape(-1)
            if bad.numel():
                m = int(bad[0])
                p = ", ".join(f"{x:.1f}" for x in points[m].tolist())
                raise ValueError(
                    f"Cameras.validate: camera {self.names[v]!r}: the point ({p}) mm lies "
                    f"behind the camera (depth {float(depth[v, m]):.1f} mm); it must be in "
                    f"front of every camera (check the calibration's axis convention and "
                    f"units)")
        return self

    def scene_centre(self) -> Tensor:
        """[3] world point (mm) nearest, in least squares, to every camera's optical axis.

        Cameras of a capture volume look at its middle, so this estimates the scene centre;
        `validate(cameras.scene_centre())` then checks that every camera faces it.

        Raises:
            ValueError: fewer than two views, or (nearly) parallel optical axes.
        """
        return scene_centre(self.R, self.centres)

    # -------------------------------------------------------------------------- checks
    def _check_tensor(self, x: Tensor, where: str, what: str) -> None:
        if x.dtype != self.dtype or x.device != self.device:
            raise ValueError(f"Cameras.{where}: {what} is {x.dtype} on {x.device} but the "
                             f"cameras are {self.dtype} on {self.device}; use cameras.to()")

    def _check_points(self, points: Tensor, where: str) -> Tensor:
        """[N, P, 3] -> [1, N, P, 3]; [V, N, P, 3] as is."""
        if not isinstance(points, Tensor):
            raise TypeError(f"Cameras.{where}: expected a tensor, got {type(points).__name__}")
        V = self.num_views
        if points.ndim == 3 and points.shape[-1] == 3:
            self._check_tensor(points, where, "points")
            return points.unsqueeze(0)
        if points.ndim == 4 and points.shape[0] == V and points.shape[-1] == 3:
            self._check_tensor(points, where, "points")
            return points
        raise ValueError(f"Cameras.{where}: expected points [N, P, 3] or [V, N, P, 3] with "
                         f"V = {V}, got {_shape(points)}")
