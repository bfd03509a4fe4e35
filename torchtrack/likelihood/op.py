"""The likelihood as one torch operator, ``torch.ops.torchtrack.pose_cost`` (CPU).

The operator (``torchtrack/csrc/pose_cost.cpp``; ``pose_cost_total`` returns the total alone,
what ``PoseCost.forward`` calls) computes the WHOLE cost of N particles in one call, straight from the
particles: forward kinematics, the geometry test, the outline
trapezoids and their projection, the guard, the edge and silhouette sums, the two-way
silhouette term and the total, from constants packed once by :func:`pack_cost`
(``PoseCost(backend="native")``, the CPU default). It follows the torch path operation by
operation in float64 whatever the particles' dtype (built with ``-ffp-contract=off``, so that
no multiply-add is fused; side lengths are ``sqrt(fma(dy, dy, dx * dx))``, the rounding of
``torch.linalg.vector_norm`` over two elements): its samples, counts and validity are the
float64 torch path's, its sums are accumulated in float64 (the order differs from torch's:
float64 means agree to about 1e-15); with float32 particles and maps the means differ from
the float64 torch path's only by the float32 maps (and their float64 sums of float32 values
are exact in any order here, so the float32 results do not depend on it). The two-way term is smooth and needs no
bit-exact rounding: it uses fused multiply-adds and agrees with the torch path to about 1e-15.
The projection, the segment counts and the sums run with AVX-512 where the CPU has it and give
the same bits as the baseline code (:func:`simd`).

The library is built at first use (:mod:`torchtrack.native`). The operator runs in parallel
over particles (OpenMP, ``torch.get_num_threads()`` threads) when N >= 32. Nothing requires
it: where it cannot be built, :func:`available` is False, with ONE warning per process, and
the cost uses the torch path.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from torchtrack import native
from torchtrack.native import available  # noqa: F401 - the likelihood's callers ask op.available()

from .samples import MAX_SEGMENTS

#: The packed header (the operator's ``Header`` enum in ``pose_cost.h``, same order): a layout
#: tag, the dimensions, then the start of each int64 table in ``ints`` and of each float64
#: table in ``reals``.
HEADER = ("magic", "NF", "NC", "V", "H", "W", "NP", "SA", "SB", "NPTS",
          "angle_index", "order", "cone_frame", "pair_a", "pair_b", "view_points",
          "params", "A_R", "a", "b", "col_scale", "coef", "height", "off_a", "off_b", "r2",
          "eye", "R", "t", "K", "dist", "points")
PACK_MAGIC = 0x7474504331           # pose_cost.h PACK_MAGIC
#: The float64 parameters (the operator's ``Param`` enum, same order).
PARAMS = ("edge_step", "silhouette_step", "min_segments", "margin", "max_segments", "tau",
          "inv_depth_eps", "off_image", "num_points")
_INT_TABLES = HEADER[10:16]
_REAL_TABLES = HEADER[16:]
_MAX_FRAMES = _MAX_CONES = 32       # pose_cost.h MAX_FRAMES, MAX_CONES
REJECT_INVALID, BIDIRECTIONAL = 1, 2   # the operator's flags

def simd(mode: str = "") -> str:
    """Which kernels of the projection, segment counts and sums run, ``"avx512"`` or
    ``"scalar"`` (the baseline code; both give the same bits); ``mode`` ``"scalar"``,
    ``"avx512"`` or ``"auto"`` selects one first (process-wide; the environment variable
    ``TORCHTRACK_SIMD=scalar`` does so at load). The two-way term's inner loop always takes the
    widest variant the CPU has (with fused multiply-adds where it has them)."""
    native.require()
    return torch.ops.torchtrack.simd(mode)


@dataclass(frozen=True, eq=False)
class CostPack:
    """The constants of :func:`pose_cost`, packed once (contiguous CPU tensors).

    Attributes:
        ints: [I] int64, the header (:data:`HEADER`) then the int tables: angle_index
            [F, 3] (31 = the zero angle), order [F - 1, 2] (frame, parent frame) in computation
            order, cone_frame [C], pair_a [P], pair_b [P], view_points [V + 1] (start of each
            view's foreground points).
        reals: [R] float64: params (:data:`PARAMS`), A_R [F - 1, 3, 3], a [F - 1, 3],
            b [F - 1, 3], col_scale [C, 3], coef [C, 4], height [C, 4] (outline constants),
            off_a [P, Sa], off_b [P, Sb], r2 [P, Sa, Sb] (-inf where a sphere pair is not
            tested), eye [V, 3], R [V, 3, 3], t [V, 3], K [V, 3, 3], dist [V, 5], points
            [2, Q] (u row, v row) of the Q valid foreground points, by view.
        edge_err, sil_err: [V, H, W] per-pixel errors ``(1 - E)^2`` and ``1 - F`` (the
            cost's dtype, float32 or float64: the particles and the result share it).
        has_points: whether foreground points are packed (the two-way term needs them).
    """

    ints: torch.Tensor
    reals: torch.Tensor
    edge_err: torch.Tensor
    sil_err: torch.Tensor
    has_points: bool

    @property
    def dtype(self) -> torch.dtype:
        return self.edge_err.dtype

    def header(self) -> dict[str, int]:
        """The header as a dict (name -> value), for inspection."""
        return dict(zip(HEADER, self.ints[:len(HEADER)].tolist()))


def _tree_order(tree) -> torch.Tensor:
    """[F - 1, 2] (frame, parent frame) of the lean tree's plan, in computation order."""
    order = [0]
    rows = []
    k = 0
    while f"level{k}_parents" in tree:
        for pos, loc in zip(tree[f"level{k}_parents"].tolist(), tree[f"level{k}_locals"].tolist()):
            frame = loc + 1                                   # local i is frame i + 1
            rows.append((frame, order[pos]))
            order.append(frame)
        k += 1
    inverse = tree["frame_inverse"].tolist()
    if sorted(order) != list(range(len(order))) or [order[i] for i in inverse] != list(range(len(order))):
        raise ValueError("pack_cost: the tree plan does not cover every frame once")
    return torch.tensor(rows, dtype=torch.int64).reshape(-1, 2)


def pack_cost(tree, pairs, outline, cameras, edge_err: torch.Tensor, sil_err: torch.Tensor,
              points: torch.Tensor | None = None, point_valid: torch.Tensor | None = None, *,
              edge_step: float = 5.0, silhouette_step: float = 10.0, min_segments: int = 4,
              margin: float | None = None, render_tau: float = 2.0) -> CostPack:
    """Pack the constants of :func:`pose_cost` (once per cost; everything as float64).

    Args:
        tree: a mapping with a :class:`~torchtrack.body.BodyModel`'s buffers ``tree_A_R``
            [F - 1, 3, 3], ``tree_a``, ``tree_b`` [F - 1, 3], ``angle_index`` [F, 3],
            ``level{k}_parents`` / ``level{k}_locals``, ``frame_inverse`` [F],
            ``cone_frame_index`` [C], ``col_scale`` [C, 1, 3].
        pairs: :func:`~torchtrack.body.geometry.pair_constants` (a [P], b [P], off_a [P, Sa],
            off_b [P, Sb], r2 [P, Sa, Sb], mask [P, Sa, Sb]).
        outline: :func:`~.trapezoids.outline_constants` (coef [C, 4], height [C, 4]).
        cameras: (eyes [V, 3], R [V, 3, 3], t [V, 3], K [V, 3, 3], dist [V, 5]).
        edge_err, sil_err: [V, H, W] per-pixel errors, float32 or float64 (the dtype of the
            particles :func:`pose_cost` takes).
        points, point_valid: [V, M, 2] foreground pixels (u, v) and [V, M] bool, for the
            two-way term (``render_tau`` px softness); None: no two-way term.
        edge_step, silhouette_step, min_segments: the sample layout; margin: the guard's
            (:func:`~.trapezoids.guard_trapezoids`, default one image size).
    Returns:
        :class:`CostPack`.
    """
    from torchtrack.cameras.projection import DEPTH_EPS

    from .trapezoids import OFF_IMAGE

    f64 = dict(dtype=torch.float64, device="cpu")
    dtype = edge_err.dtype
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"pack_cost: expected float32/float64 maps, got {dtype}")
    V, H, W = edge_err.shape
    if sil_err.shape != (V, H, W) or sil_err.dtype != dtype:
        raise ValueError(f"pack_cost: maps {list(edge_err.shape)} {edge_err.dtype} and "
                         f"{list(sil_err.shape)} {sil_err.dtype} differ")
    eyes, R, t, K, dist = (torch.as_tensor(x).to(**f64).contiguous() for x in cameras)
    if eyes.shape != (V, 3) or R.shape != (V, 3, 3) or t.shape != (V, 3) or K.shape != (V, 3, 3) \
            or dist.shape != (V, 5):
        raise ValueError(f"pack_cost: expected {V} cameras (eyes [V, 3], R [V, 3, 3], t [V, 3], "
                         f"K [V, 3, 3], dist [V, 5])")
    angle_index = tree["angle_index"].to("cpu", torch.int64)
    F = angle_index.shape[0]
    cone_frame = tree["cone_frame_index"].to("cpu", torch.int64)
    C = cone_frame.shape[0]
    if F > _MAX_FRAMES or C > _MAX_CONES or int(angle_index.max()) > 31:
        raise ValueError(f"pack_cost: {F} frames / {C} cones / angle index beyond the operator's limits")
    pa, pb, off_a, off_b, r2, mask = pairs
    off_a, off_b = off_a.to(**f64), off_b.to(**f64)
    r2 = torch.where(mask.cpu(), r2.to(**f64), torch.tensor(-float("inf"), **f64))
    coef, height = (x.to(**f64) for x in outline)
    if points is None:
        pts, counts = torch.zeros(2, 0, **f64), [0] * V
    else:
        ok = point_valid.cpu()
        pts = torch.cat([points.to(**f64)[v][ok[v]] for v in range(V)]).T.contiguous()   # [2, Q]
        counts = ok.sum(1).tolist()
    view_points = torch.tensor([0] + counts, dtype=torch.int64).cumsum(0)
    params = torch.tensor([edge_step, silhouette_step, float(min_segments),
                           float(max(H, W)) if margin is None else float(margin), float(MAX_SEGMENTS),
                           max(float(render_tau), 1e-6), 1.0 / DEPTH_EPS, OFF_IMAGE,
                           float(max(sum(counts), 1))], **f64)
    order = _tree_order(tree)
    if order.shape[0] != F - 1 or tree["tree_A_R"].shape != (F - 1, 3, 3) or int(cone_frame.max()) >= F:
        raise ValueError(f"pack_cost: the tree's plan, constants and cone frames disagree on {F} frames")
    int_tables = {"angle_index": angle_index, "order": order, "cone_frame": cone_frame,
                  "pair_a": torch.as_tensor(pa, dtype=torch.int64),
                  "pair_b": torch.as_tensor(pb, dtype=torch.int64), "view_points": view_points}
    real_tables = {"params": params, "A_R": tree["tree_A_R"], "a": tree["tree_a"], "b": tree["tree_b"],
                   "col_scale": tree["col_scale"], "coef": coef, "height": height, "off_a": off_a,
                   "off_b": off_b, "r2": r2, "eye": eyes, "R": R, "t": t, "K": K, "dist": dist,
                   "points": pts}
    dims = {"magic": PACK_MAGIC, "NF": F, "NC": C, "V": V, "H": H, "W": W, "NP": len(pa),
            "SA": off_a.shape[1], "SB": off_b.shape[1], "NPTS": pts.shape[1]}
    header = [dims[k] for k in HEADER[:10]]
    ints, at = [], len(HEADER)
    for name in _INT_TABLES:
        x = int_tables[name].reshape(-1).to("cpu", torch.int64)
        header.append(at)
        ints.append(x)
        at += x.numel()
    reals, at = [], 0
    for name in _REAL_TABLES:
        x = real_tables[name].reshape(-1).to(**f64)
        header.append(at)
        reals.append(x)
        at += x.numel()
    return CostPack(ints=torch.cat([torch.tensor(header, dtype=torch.int64), *ints]).contiguous(),
                    reals=torch.cat(reals).contiguous(),
                    edge_err=edge_err.detach().to("cpu").contiguous(),
                    sil_err=sil_err.detach().to("cpu").contiguous(), has_points=points is not None)


def pose_cost(pack: CostPack, particles: torch.Tensor, *, reject_invalid: bool = True,
              bidirectional: bool = False, invalid_penalty: float = 10.0,
              bidirectional_weight: float = 0.0, total_only: bool = False) -> torch.Tensor:
    """The whole likelihood of N particles in one operator call (CPU, float32 / float64).

    Straight from the particles: forward kinematics as :func:`~torchtrack.body.skeleton.lean_frames`
    and ``BodyModel.forward``, the geometry test :func:`~torchtrack.body.geometry.self_intersecting`
    (when ``reject_invalid``), the outline trapezoids (:func:`~.trapezoids.project_trapezoids`:
    ``trapezoid_corners_world``, ``world_to_camera``, ``project_points`` with the 1/Z clamp and
    ``nan_to_num``, the distortion), :func:`~.trapezoids.guard_trapezoids`, the edge and
    silhouette sums and (when ``bidirectional``) the two-way silhouette term of
    ``PoseCost._bidirectional`` on the guarded trapezoids. No autograd: the result is detached.

    Args:
        pack: :func:`pack_cost` of the cost's constants (with points if ``bidirectional``).
        particles: [N, 31] poses, in the pack's dtype (CPU).
        invalid_penalty, bidirectional_weight: the total's weights.
        total_only: return the total column alone, [N] (``torch.ops.torchtrack.pose_cost_total``).
    Returns:
        [N, 9] (edge mean, silhouette mean, edge error sum, edge count, silhouette error sum,
        silhouette count, invalid 0/1 (0 without ``reject_invalid``), two-way term (0 without
        ``bidirectional``), total = (edge + silhouette) + penalty * invalid + weight * two-way,
        rounded in the particles' dtype as the torch path adds them) in the particles' dtype;
        a mean is 1 where its count is 0.
    """
    native.require()
    if bidirectional and not pack.has_points:
        raise ValueError("pose_cost: bidirectional needs a pack with foreground points")
    flags = (REJECT_INVALID if reject_invalid else 0) | (BIDIRECTIONAL if bidirectional else 0)
    fn = torch.ops.torchtrack.pose_cost_total if total_only else torch.ops.torchtrack.pose_cost
    return fn(particles.detach(), pack.ints, pack.reals, pack.edge_err, pack.sil_err, flags,
              float(invalid_penalty), float(bidirectional_weight))


def trapezoid_sums(traps: torch.Tensor, edge_err: torch.Tensor, sil_err: torch.Tensor, *,
                   edge_step: float = 5.0, silhouette_step: float = 10.0, min_segments: int = 4,
                   margin: float | None = None) -> torch.Tensor:
    """The operator's sampling stage alone, from given trapezoids (float64, CPU).

    Does in one pass what the torch path does with :func:`~.trapezoids.guard_trapezoids`,
    :func:`~.fused.edge_counts`, :func:`~.fused.silhouette_counts` and the fused sums.

    Args:
        traps: [N, V, L, 4, 2] float64 trapezoid corners (unguarded: degenerate ones, as
            :func:`~.trapezoids.guard_trapezoids` defines them with ``margin``, add nothing).
        edge_err, sil_err: [V, H, W] per-pixel errors ``(1 - E)^2`` and ``1 - F`` (float32 or
            float64, both the same).
    Returns:
        [N, 6] float64 (edge mean, silhouette mean, edge error sum, edge count, silhouette
        error sum, silhouette count); a mean is 1 where its count is 0.
    """
    native.require()
    H, W = edge_err.shape[-2:]
    m = float(max(H, W)) if margin is None else float(margin)
    return torch.ops.torchtrack.trapezoid_sums(traps, edge_err, sil_err, float(edge_step),
                                               float(silhouette_step), float(min_segments), m)
