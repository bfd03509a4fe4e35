"""Soft silhouettes of the cone model, with no mesh.

Each cone seen by a camera is its projected outline, the convex quad p0, p1, p2, p3 of
:mod:`torchtrack.likelihood.trapezoids` (the framework's trapezoid). Per pixel centre x of the
output grid and cone l the exact 2D signed distance s_l(x) to that quad (negative inside,
:func:`~torchtrack.likelihood.sdf.convex_polygon_sdf`) gives a coverage probability
p_l = sigmoid(-s_l / tau); the cones are combined by the SoftRas / PyTorch3D rule
``1 - prod_l (1 - p_l)``, computed in log space, ``1 - exp(sum_l logsigmoid(s_l / tau))``
(log(1 - sigmoid(-x)) = logsigmoid(x)). ``tau = 0`` gives the exact hard mask
``any_l s_l <= 0``.

Decisions where the design is silent:

- Resolution: the output grid [H, W] covers the whole image; the centre of output pixel
  (c, r) sits at image coordinates ((c + 0.5) W_img / W - 0.5, (r + 0.5) H_img / H - 0.5),
  the mapping of area pooling (:func:`~torchtrack.likelihood.silhouette_metrics.downsample_mask`) and of
  :meth:`Cameras.scaled`. Corners are mapped into output pixels first, so distances and
  ``tau`` are measured in *output* pixels.
- Support: a cone is evaluated only on the pixels within ``support * tau`` output pixels of
  its bounding box (one window size per pass, the largest box, so it stays batched); beyond
  it p < sigmoid(-support) (3.4e-4 for the default 8) is taken as 0. ``support=math.inf``
  evaluates every cone on the full image (exact, slower).
- Chunking: poses are processed ``chunk`` at a time (default: as many as keep one pass below
  about 2**23 cone-pixel-edge values), the only Python loop; results are concatenated.
- Caps: off by default (the Brown cones have flat ends and project to trapezoids). With
  ``caps=True`` each cone's outline is the union (min of SDFs) of its quad and two discs whose
  diameters are the end edges p0-p3 and p1-p2.
- Invisible cones: a cone with a corner at depth <= 0 (behind the camera) or a non-finite
  corner is dropped (covers nothing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from torchtrack.body.model import BodyModel, BodyState
from torchtrack.cameras import Cameras
from torchtrack.likelihood.trapezoids import trapezoid_corners_world

from .sdf import _safe_sqrt, convex_polygon_inside_grid, convex_polygon_sdf_grid

__all__ = ["SilhouetteRenderer", "visible_trapezoids", "render_silhouettes",
           "render_silhouettes_from_trapezoids"]

#: Automatic chunking keeps one pass below about this many cone x pixel x edge values.
CHUNK_ELEMENTS = 2 ** 23


# ----------------------------------------------------------------------------- checks
def _shape(x) -> str:
    return str(list(x.shape)) if isinstance(x, Tensor) else type(x).__name__


def _check_size(size, where: str) -> tuple[int, int]:
    try:
        H, W = (int(s) for s in size)
        ok = all(float(s) == int(s) for s in size)
    except (TypeError, ValueError):
        ok = False
    if not ok or H <= 0 or W <= 0:
        raise ValueError(f"{where}: expected size (H, W) of two positive integers, got {size!r}")
    return H, W


def _check_tau(tau, where: str) -> float:
    if isinstance(tau, Tensor):
        if tau.numel() != 1:
            raise ValueError(f"{where}: expected a scalar tau, got {_shape(tau)}")
        tau = float(tau)
    if not isinstance(tau, (int, float)) or not math.isfinite(tau) or tau < 0:
        raise ValueError(f"{where}: expected tau >= 0 (pixels), got {tau!r}")
    return float(tau)


def _image_scale(image_size, V: int, size: tuple[int, int], ref: Tensor, where: str) -> Tensor:
    """[V, 2] factors (W / W_img, H / H_img) that map image pixel areas onto the output grid."""
    H, W = size
    out = torch.tensor([W, H], dtype=ref.dtype, device=ref.device)
    if image_size is None:
        return torch.ones_like(out).expand(V, 2)
    img = torch.as_tensor(image_size, device=ref.device).to(ref.dtype)
    if img.shape == (2,):
        img = img.expand(V, 2)
    if img.shape != (V, 2):
        raise ValueError(f"{where}: expected image_size (width, height) or [V, 2] with V = {V}, "
                         f"got {_shape(img)}")
    if bool((img <= 0).any()):
        raise ValueError(f"{where}: image sizes must be positive, got {img.tolist()}")
    return out / img


# ----------------------------------------------------------------------------- core
def _caps_sdf(centres: Tensor, radii: Tensor, X: Tensor, Y: Tensor) -> Tensor:
    """Distance to the nearer of two discs: centres [M, 2, 2], radii [M, 2] -> [M, h, w]."""
    dx = X[:, None, :, None] - centres[:, None, None, :, 0]          # [M, 1, w, 2]
    dy = Y[:, :, None, None] - centres[:, None, None, :, 1]          # [M, h, 1, 2]
    return (_safe_sqrt(dx * dx + dy * dy) - radii[:, None, None, :]).amin(-1)


def _pass(quads: Tensor, valid: Tensor, size: tuple[int, int], tau: float, caps: bool,
          margin: float, dilate: float) -> Tensor:
    """Render one chunk: quads [n, V, L, 4, 2] in output pixels, valid [n, V, L] -> [n, V, H, W]."""
    n, V, L = quads.shape[:3]
    H, W = size
    dtype, device = quads.dtype, quads.device
    quads = torch.where(valid[..., None, None], quads, torch.zeros_like(quads))
    if caps:
        centres = torch.stack(((quads[..., 0, :] + quads[..., 3, :]) / 2,
                               (quads[..., 1, :] + quads[..., 2, :]) / 2), -2)   # [n, V, L, 2, 2]
        radii = torch.stack(((quads[..., 0, :] - quads[..., 3, :]).norm(dim=-1),
                             (quads[..., 1, :] - quads[..., 2, :]).norm(dim=-1)), -1) / 2
    # Per-cone windows (integer pixel boxes) from the detached outline.
    with torch.no_grad():
        lo, hi = quads.amin(-2), quads.amax(-2)                       # [n, V, L, 2] (u, v)
        if caps:
            lo = torch.minimum(lo, (centres - radii[..., None]).amin(-2))
            hi = torch.maximum(hi, (centres + radii[..., None]).amax(-2))
        limit = torch.tensor([W - 1, H - 1], dtype=dtype, device=device)
        lo, hi = torch.floor(lo - margin - dilate), torch.ceil(hi + margin + dilate)
        valid = valid & (hi >= 0).all(-1) & (lo <= limit).all(-1)     # drop cones off the grid
        lo = torch.minimum(torch.maximum(lo, torch.zeros_like(lo)), limit)
        hi = torch.minimum(torch.maximum(hi, torch.zeros_like(hi)), limit)
        extent = torch.where(valid[..., None], hi - lo + 1, torch.ones_like(hi))
        Wb, Hb = (int(x) for x in extent.reshape(-1, 2).amax(0).tolist()) if extent.numel() \
            else (1, 1)
        limit0 = torch.tensor([W - Wb, H - Hb], dtype=dtype, device=device)
        origin = torch.minimum(lo, limit0).long()                     # windows stay on the grid
    xs = origin[..., 0, None] + torch.arange(Wb, device=device)       # [n, V, L, Wb]
    ys = origin[..., 1, None] + torch.arange(Hb, device=device)       # [n, V, L, Hb]
    M = n * V * L
    X, Y = xs.reshape(M, Wb).to(dtype), ys.reshape(M, Hb).to(dtype)
    if tau > 0 or dilate != 0:
        s = convex_polygon_sdf_grid(quads.reshape(M, 4, 2), X, Y)    # [M, Hb, Wb]
        if caps:
            s = torch.minimum(s, _caps_sdf(centres.reshape(M, 2, 2), radii.reshape(M, 2), X, Y))
        s = s - dilate
        if tau > 0:
            values = F.logsigmoid(s / tau) * valid.reshape(M, 1, 1).to(dtype)   # log(1 - p)
        else:
            values = ((s <= 0) & valid.reshape(M, 1, 1)).to(dtype)
    else:
        inside = convex_polygon_inside_grid(quads.reshape(M, 4, 2), X, Y)
        if caps:
            inside = inside | (_caps_sdf(centres.reshape(M, 2, 2), radii.reshape(M, 2), X, Y) <= 0)
        values = (inside & valid.reshape(M, 1, 1)).to(dtype)
    index = ys[..., :, None] * W + xs[..., None, :]                   # [n, V, L, Hb, Wb]
    acc = torch.zeros(n * V, H * W, dtype=dtype, device=device)
    acc = acc.scatter_add(1, index.reshape(n * V, -1), values.reshape(n * V, -1))
    out = (0.0 - torch.expm1(acc)) if tau > 0 else (acc > 0).to(dtype)   # 0 - x: no -0.0
    return out.reshape(n, V, H, W)


def render_silhouettes_from_trapezoids(trapezoids: Tensor, size: tuple[int, int],
                                       tau: float = 1.0, image_size=None,
                                       valid: Tensor | None = None, caps: bool = False,
                                       support: float = 8.0, chunk: int | None = None,
                                       dilate: float = 0.0) -> Tensor:
    """Soft silhouettes from projected cone outlines (the pure function).

    Args:
        trapezoids: [N, V, L, 4, 2] convex quads (u, v) in image pixels of each view, corners
            in order (as :func:`~torchtrack.likelihood.trapezoids.cone_trapezoids` gives them).
        size: (H, W) of the output grid.
        tau: sigmoid temperature in output pixels; 0 gives the exact hard mask (s <= 0).
        image_size: (width, height) or [V, 2] image sizes the corners refer to; the output grid
            covers each image (see the module docstring). None: the corners are already in
            output pixels.
        valid: [N, V, L] bool, cones to draw (default all); non-finite quads are dropped too.
        caps: add a disc on each end edge of every quad (see the module docstring).
        support: evaluate each cone within support * tau output pixels of its box
            (math.inf: everywhere).
        chunk: poses per pass (None: automatic, about 2**23 values a pass).
        dilate: grow every outline by this many output pixels (s - dilate; exact, rounded at
            the corners; negative erodes), e.g. 0.5 to mimic fills that include the boundary
            pixels (PIL) or 0.75 for the framework's test masks.
    Returns:
        [N, V, H, W] silhouettes in [0, 1], differentiable w.r.t. the corners for tau > 0
        (dtype and device of the corners).
    """
    where = "render_silhouettes_from_trapezoids"
    if not isinstance(trapezoids, Tensor) or trapezoids.ndim != 5 \
            or trapezoids.shape[-2:] != (4, 2):
        raise ValueError(f"{where}: expected trapezoids [N, V, L, 4, 2], got {_shape(trapezoids)}")
    if not trapezoids.is_floating_point():
        raise TypeError(f"{where}: expected floating trapezoids, got {trapezoids.dtype}")
    N, V, L = trapezoids.shape[:3]
    size = _check_size(size, where)
    tau = _check_tau(tau, where)
    if not (isinstance(support, (int, float)) and support > 0):
        raise ValueError(f"{where}: expected support > 0, got {support!r}")
    if not (isinstance(dilate, (int, float)) and math.isfinite(dilate)):
        raise ValueError(f"{where}: expected a finite dilate (pixels), got {dilate!r}")
    dilate = float(dilate)
    if chunk is not None and (not isinstance(chunk, int) or chunk <= 0):
        raise ValueError(f"{where}: expected chunk None or a positive int, got {chunk!r}")
    if valid is None:
        valid = torch.ones(N, V, L, dtype=torch.bool, device=trapezoids.device)
    elif not isinstance(valid, Tensor) or valid.shape != (N, V, L) or valid.dtype != torch.bool:
        raise ValueError(f"{where}: expected valid [N, V, L] = {[N, V, L]} bool, got "
                         f"{_shape(valid)} {getattr(valid, 'dtype', '')}")
    scale = _image_scale(image_size, V, size, trapezoids, where)     # [V, 2]
    quads = (trapezoids + 0.5) * scale[:, None, None, :] - 0.5       # output pixels
    valid = valid.to(trapezoids.device) & torch.isfinite(quads).all(-1).all(-1)
    H, W = size
    if N == 0:
        return trapezoids.new_zeros(0, V, H, W)
    margin = (support * tau if tau > 0 else 1.0)
    margin = min(margin, float(H + W))                               # the whole grid at most
    if chunk is None:
        with torch.no_grad():
            box = quads.amax(-2) - quads.amin(-2)                    # [N, V, L, 2]
            box = torch.where(valid[..., None], box, torch.zeros_like(box))
            ext = (box.reshape(-1, 2).amax(0) + 2 * (margin + abs(dilate)) + 2).tolist() \
                if box.numel() else [1, 1]
        window = min(ext[0], W) * min(ext[1], H)
        per_pose = V * L * window * (6 if caps else 4)
        chunk = max(1, int(CHUNK_ELEMENTS // max(per_pose, 1)))
    outs = [_pass(quads[i:i + chunk], valid[i:i + chunk], size, tau, caps, margin, dilate)
            for i in range(0, N, chunk)]
    return outs[0] if len(outs) == 1 else torch.cat(outs, 0)


# ----------------------------------------------------------------------------- model level
def visible_trapezoids(state: BodyState, cameras: Cameras) -> tuple[Tensor, Tensor]:
    """The cones' image trapezoids and which of them lie in front of each camera.

    Same corners as :func:`~torchtrack.likelihood.trapezoids.cone_trapezoids`, with the
    corners' depths.

    Args:
        state: posed body, N poses.
        cameras: V cameras (dtype and device of the state).
    Returns:
        trapezoids [N, V, L, 4, 2] in distorted image pixels, and visible [N, V, L] bool:
        all four corners at depth > 0.
    """
    corners = trapezoid_corners_world(state, cameras.centres)       # [V, N, L, 4, 3]
    V, N, L = corners.shape[:3]
    proj = cameras.project(corners.reshape(V, N, L * 4, 3))
    uv = proj.uv.reshape(V, N, L, 4, 2).transpose(0, 1)
    visible = (proj.depth.reshape(V, N, L, 4) > 0).all(-1).transpose(0, 1)
    return uv, visible


def _check_state_cameras(state, cameras, where: str) -> None:
    if not isinstance(state, BodyState):
        raise TypeError(f"{where}: expected a BodyState (BodyModel(shape)(pose)), "
                        f"got {type(state).__name__}")
    if not isinstance(cameras, Cameras):
        raise TypeError(f"{where}: expected Cameras, got {type(cameras).__name__}")
    frames = state.cone_frames
    if frames.ndim != 4 or frames.shape[1:] != (10, 4, 4):
        raise ValueError(f"{where}: expected state.cone_frames [N, 10, 4, 4], got {_shape(frames)}")
    if frames.dtype != cameras.dtype or frames.device != cameras.device:
        raise ValueError(f"{where}: the state is {frames.dtype} on {frames.device} but the cameras "
                         f"are {cameras.dtype} on {cameras.device}; use cameras.to()")


def render_silhouettes(state: BodyState, cameras: Cameras, size: tuple[int, int] | None = None,
                       tau: float = 1.0, caps: bool = False, support: float = 8.0,
                       chunk: int | None = None, dilate: float = 0.0) -> Tensor:
    """Soft silhouettes of N posed bodies in V views.

    Args:
        state: posed body (``BodyModel(shape)(pose [N, 31])``).
        cameras: V cameras, dtype and device of the state.
        size: (H, W) output grid covering each image; None: the cameras' image size (all views
            must then share one size).
        tau: sigmoid temperature in output pixels (0: hard mask).
        caps, support, chunk, dilate: see :func:`render_silhouettes_from_trapezoids`.
    Returns:
        [N, V, H, W] silhouettes in [0, 1]; differentiable w.r.t. the pose for tau > 0.
    """
    where = "render_silhouettes"
    _check_state_cameras(state, cameras, where)
    if size is None:
        sizes = cameras.image_size
        if cameras.num_views and not bool((sizes == sizes[:1]).all()):
            raise ValueError(f"{where}: the views have different image sizes "
                             f"{sizes.tolist()}; pass size=(H, W)")
        size = (int(sizes[0, 1]), int(sizes[0, 0]))
    trapezoids, visible = visible_trapezoids(state, cameras)
    return render_silhouettes_from_trapezoids(trapezoids, size, tau, image_size=cameras.image_size,
                                              valid=visible, caps=caps, support=support,
                                              chunk=chunk, dilate=dilate)


@dataclass(frozen=True, eq=False)
class SilhouetteRenderer:
    """Pose -> silhouettes for a fixed body, camera set and resolution (thin wrapper).

    ``SilhouetteRenderer(model, cameras, size=(120, 160), tau=1.5)(pose [N, 31]) -> [N, V, H, W]``.

    Attributes:
        model: the body model (dtype and device of the cameras).
        cameras: V cameras.
        size: (H, W) output grid, or None for the image size.
        tau, caps, support, chunk, dilate: see :func:`render_silhouettes_from_trapezoids`.
    """

    model: BodyModel
    cameras: Cameras
    size: tuple[int, int] | None = None
    tau: float = 1.0
    caps: bool = False
    support: float = 8.0
    chunk: int | None = None
    dilate: float = 0.0

    def __call__(self, pose: Tensor) -> Tensor:
        """[N, 31] (or [31]) poses -> [N, V, H, W] silhouettes."""
        return render_silhouettes(self.model(pose), self.cameras, self.size, self.tau,
                                  caps=self.caps, support=self.support, chunk=self.chunk,
                                  dilate=self.dilate)
