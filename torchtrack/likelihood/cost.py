"""`PoseCost`: the framework's edge + silhouette cost of particles, batched.

cost(particles [N, 31]) -> [N], lower is better:

    edge mean of (1 - E)^2  +  silhouette mean of (1 - F)

each mean pooled over every in-image sample of every view and cone (bodytrack
``TrackingModel``/``ImageMeasurements``). Pixel lookups read
``map[int(v + 0.5), int(u + 0.5)]`` with C truncation, as the framework does, and samples
outside the image are left out of both sums (not counted). With ``lookup="nearest"`` (default,
exact) the rounding cuts the gradient with respect to the pose; ``lookup="bilinear"`` is the
smooth mode (bilinear interpolation of the maps at the sample points), differentiable
everywhere except where a sample crosses the image border.

Two implementations of the exact cost (``lookup="nearest"``): the torch path (forward
kinematics, trapezoids, projection, geometry test and the fused sums of :mod:`.fused`; any
device, differentiable where the lookup allows, optionally compiled into one graph) is the
reference; on CPU the whole cost of a batch, geometry and two-way term included, is one call
of the C++ operator ``torch.ops.torchtrack.pose_cost`` (:mod:`.op`: no per-operation
overhead, which dominates at the tracker's small batches), tested against it; see
:class:`PoseCost` for ``backend`` and ``compile``.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from types import SimpleNamespace

import torch
from torch import nn

from torchtrack.body.geometry import pair_constants, penetration_depth, self_intersecting
from torchtrack.body.model import BodyModel, BodyState, check_pose
from torchtrack.cameras import Cameras

from torchtrack import native

from . import fused, op
from .keypoints import KeypointTerm, observed_keypoints
from .samples import foreground_points  # noqa: F401  (re-exported)
from .samples import SampleSet, sample_points
from .samples import lookup_bilinear, lookup_nearest, pooled_mean as _pooled_mean  # noqa: F401  (re-exported)
from .settings import FRAMEWORK_LIKELIHOOD, LikelihoodSettings, check_likelihood_options
from .trapezoids import cone_trapezoids, guard_trapezoids, outline_constants, project_trapezoids


@dataclass(frozen=True)
class CostTerms:
    """The parts of the cost of N particles (each [N]).

    Attributes:
        edge: edge mean, in [0, 1].
        silhouette: silhouette mean, in [0, 1].
        valid: bool, the framework's geometry test passed (True everywhere when disabled).
        edge_count, silhouette_count: in-image samples (long).
        bidirectional: the two-way silhouette term, or None when disabled.
        limit: the joint-limit penalty, or None when disabled.
        total: the cost the optimisers see.
        penetration: [N, 3] interpenetration depths of the tested cone pairs in mm
            (:func:`~torchtrack.body.geometry.penetration_depth`) with ``invalid_mode="soft"``,
            else None.
        keypoint: the 2D keypoint term (:mod:`.keypoints`), or None where the observation has
            no keypoints or ``keypoint_weight`` is 0.
    """

    edge: torch.Tensor
    silhouette: torch.Tensor
    valid: torch.Tensor
    edge_count: torch.Tensor
    silhouette_count: torch.Tensor
    bidirectional: torch.Tensor | None
    limit: torch.Tensor | None
    total: torch.Tensor
    penetration: torch.Tensor | None = None
    keypoint: torch.Tensor | None = None

    @property
    def overlap(self) -> torch.Tensor:
        """[N] the paper's overlap measure O_n = 2 - (edge + silhouette); 2 is perfect."""
        return 2.0 - (self.edge + self.silhouette)


def _check_maps(observation, cameras: Cameras) -> tuple[torch.Tensor, torch.Tensor]:
    edges, fg = observation.edges, observation.foreground
    V = cameras.num_views
    for name, m in (("edges", edges), ("foreground", fg)):
        if m.dim() != 4 or m.shape[0] != V or m.shape[1] != 1:
            raise ValueError(f"PoseCost: expected observation.{name} [V, 1, H, W] with V = {V}, "
                             f"got {list(m.shape)}")
    if edges.shape != fg.shape:
        raise ValueError(f"PoseCost: edges {list(edges.shape)} and foreground {list(fg.shape)} differ")
    H, W = edges.shape[-2:]
    sizes = cameras.image_size.tolist()
    if any(tuple(s) != (W, H) for s in sizes):
        raise ValueError(f"PoseCost: maps are {W}x{H} but the cameras expect {sizes} (width, height)")
    return edges, fg


#: Backends of the exact cost (``lookup="nearest"``), see :class:`PoseCost`.
BACKENDS = ("auto", "native", "torch")
#: How the geometry test enters the cost, see :class:`PoseCost` (``invalid_mode``).
INVALID_MODES = ("hard", "soft")


def soft_invalid_penalty(depth: torch.Tensor, penalty: float, tolerance_mm: float,
                         scale_mm: float) -> torch.Tensor:
    """[N] the soft geometry penalty of depths [N, P] (mm): ``penalty`` x the sum over pairs of
    ``(max(depth - tolerance_mm, 0) / scale_mm)^2``."""
    excess = torch.relu(depth - float(tolerance_mm)) / float(scale_mm)
    return float(penalty) * (excess * excess).sum(-1)


def _float64_body(model: BodyModel) -> dict[str, torch.Tensor]:
    """The model's buffers in float64 (CPU), for the operator.

    From a float64 twin built from ``model.shape`` where the model's own buffers are that
    twin's rounded to the model's dtype (the usual case: then a float32 model's native cost
    uses the float64 model's exact constants), else from the model's own buffers (edited
    after construction), converted.
    """
    mine = {k: v.detach().cpu() for k, v in model.named_buffers()}
    try:
        twin = {k: v for k, v in BodyModel(model.shape).named_buffers()}
        same = twin.keys() == mine.keys() and all(
            twin[k].dtype == mine[k].dtype if not mine[k].is_floating_point()
            else twin[k].shape == mine[k].shape for k in mine) and all(
            torch.equal(twin[k].to(mine[k].dtype), mine[k]) for k in mine)
    except Exception:  # noqa: BLE001 - any doubt: the model's own buffers
        same = False
    src = twin if same else mine
    return {k: v.double() if v.is_floating_point() else v for k, v in src.items()}


class PoseCost(nn.Module):
    """The framework's likelihood as a cost on particles: ``cost(particles [N, 31]) -> [N]``.

    ``PoseCost(model, cameras, obs)`` is the likelihood the tracker uses (the defaults of
    :class:`~torchtrack.likelihood.LikelihoodSettings`: the two-way silhouette term at weight 3);
    :meth:`PoseCost.framework` is the framework's likelihood exactly (no two-way term).

    Args:
        model: the body model (its device and dtype are used; cameras and maps are converted).
        cameras: the V cameras of the observation.
        observation: any object with ``edges`` and ``foreground`` [V, 1, H, W] in [0, 1]
            (an :class:`~torchtrack.observe.Observation`).
        settings: the options below as one :class:`~torchtrack.likelihood.LikelihoodSettings`
            (None: its defaults); each keyword option given (not None) overrides its field.
        edge_step, silhouette_step: sample spacing in pixels (framework: 5 and 10).
        min_segments: minimum segments per side / grid direction (framework: 4).
        lookup: ``"nearest"`` (the framework's rounding, default) or ``"bilinear"`` (smooth).
        reject_invalid: apply the framework's geometry test (forearms against the torso, shins
            against each other); failing poses get ``invalid_penalty`` added (the framework
            rejects them outright with log-likelihood -1e10; a finite penalty keeps an order
            among rejected particles, which helps a search that starts inside them).
        invalid_penalty: added to the cost of rejected poses (10, the cost is <= 2);
            with ``invalid_mode="soft"`` the weight of the soft penalty.
        invalid_mode: ``"hard"`` (the framework's test: every failing pose gets
            ``invalid_penalty``) or ``"soft"`` (the default): a penalty on how deep the tested pairs
            interpenetrate (:func:`~torchtrack.body.geometry.penetration_depth`, d mm a pair),
            ``invalid_penalty * sum((max(d - invalid_tolerance_mm, 0) / invalid_scale_mm)^2)``.
            The framework's sphere test uses each cone's largest radius, so real poses fail it:
            the true poses of the rendered benchmark's tuning motions penetrate by up to 45 mm
            (the punch's calves and left forearm), the hard test rejects them. The soft penalty
            is exact on every backend (the native kernel flags the failing particles, their
            depths are computed in torch).
        invalid_tolerance_mm, invalid_scale_mm: of the soft mode (defaults 50 and 20 mm: a pair
            70 mm deep adds ``invalid_penalty``).
        bidirectional_weight: weight of the two-way silhouette term (3; off at 0): the
            share of the image foreground that the model leaves uncovered (the one-way term
            only asks the model to lie inside the foreground), through the soft rasteriser's
            rule at ``coverage_points`` (192) foreground pixels per view, softness ``render_tau`` px.
        limit_weight: weight of the optional joint-limit penalty (off at 0): the squared
            excess beyond ``limits`` (lower [31], upper [31]; default the model's anatomical
            limits), in radians (mm / 1000 for the translation).
        compile: ``torch.compile`` the torch path's pose-dependent geometry (forward
            kinematics, trapezoids and projection, guard, segment counts, geometry test) as one
            graph (``dynamic=False``: one compile per batch size N, about 20-40 s each on 2 CPU
            cores), and on an accelerator also the dense sums (``dynamic=True``; on CPU those
            compiled sums measured 2-3x slower than eager). Only the torch path uses it (the
            operator has nothing to compile). Off by default (compile time; tests).
        backend: how the exact cost (``lookup="nearest"``) is computed:

            - ``"native"``: the whole cost in one call of the C++ operator
              ``torch.ops.torchtrack.pose_cost`` (:func:`.op.pose_cost`): forward kinematics,
              geometry test, trapezoids and projection, guard, edge and silhouette sums, the
              two-way term and the total, OpenMP over particles with ``torch.get_num_threads()``
              threads when N >= 32 (the joint-limit term stays in torch). All geometry in
              float64 whatever the model's dtype, from float64 constants packed once here (the
              model's tree and shape, the cameras as given, the pair and outline constants,
              the foreground points): with a float32 model the counts, validity and two-way
              term are the float64 torch path's (on the same float32 particles), the means
              differ from it only by the float32 maps (~1e-7); with float64 everything agrees
              with the torch path to rounding. Changes to the model, cameras or maps after
              construction are not seen (build a new cost). Needs a CPU float32/float64
              model and ``lookup="nearest"``; raises otherwise or if the operator cannot be
              built. ``cost(x)`` with particles of the model's dtype and no joint-limit term
              is one call of ``pose_cost_total`` (the optimisers' small batches: a few
              microseconds of fixed cost per call). Particles that require grad (with grad
              mode on) take the torch path instead, so that the differentiable optional terms
              (two-way, joint limits) keep their gradients;
            - ``"torch"``: the torch path, the fused dense slot grids of :mod:`.fused` for the
              sums (any device; the reference);
            - ``"auto"`` (default): ``"native"`` on CPU where the operator builds (with
              ``lookup="nearest"`` and a float32/float64 model), ``"torch"`` otherwise (CUDA,
              the bilinear lookup, or no compiler: then with one warning, as the torch path
              is far slower on CPU).

            Gradients of the edge and silhouette terms flow through neither (the rounding cuts
            them); the bilinear mode always uses torch.
    """

    @classmethod
    def framework(cls, model: BodyModel, cameras: Cameras, observation, **overrides) -> PoseCost:
        """The framework's likelihood exactly (:data:`FRAMEWORK_LIKELIHOOD`: its sample steps,
        lookup and geometry test, no two-way term); ``overrides`` are :class:`PoseCost`'s
        keyword options (e.g. ``backend``)."""
        return cls(model, cameras, observation, settings=FRAMEWORK_LIKELIHOOD, **overrides)

    def __init__(self, model: BodyModel, cameras: Cameras, observation, *,
                 settings: LikelihoodSettings | None = None, edge_step: float | None = None,
                 silhouette_step: float | None = None, min_segments: int | None = None,
                 lookup: str | None = None, reject_invalid: bool | None = None,
                 invalid_penalty: float | None = None, invalid_mode: str | None = None,
                 invalid_tolerance_mm: float | None = None, invalid_scale_mm: float | None = None,
                 bidirectional_weight: float | None = None, coverage_points: int | None = None,
                 render_tau: float | None = None, limit_weight: float | None = None, limits=None,
                 keypoint_weight: float | None = None, keypoint_scale_mm: float | None = None,
                 compile: bool | None = None, backend: str = "auto"):
        super().__init__()
        given = {k: v for k, v in (
            ("edge_step", edge_step), ("silhouette_step", silhouette_step), ("min_segments", min_segments),
            ("lookup", lookup), ("reject_invalid", reject_invalid), ("invalid_penalty", invalid_penalty),
            ("invalid_mode", invalid_mode), ("invalid_tolerance_mm", invalid_tolerance_mm),
            ("invalid_scale_mm", invalid_scale_mm), ("bidirectional_weight", bidirectional_weight),
            ("coverage_points", coverage_points), ("render_tau", render_tau), ("limit_weight", limit_weight),
            ("keypoint_weight", keypoint_weight), ("keypoint_scale_mm", keypoint_scale_mm),
            ("compile", compile)) if v is not None}
        if settings is None:
            settings = LikelihoodSettings()
        elif not isinstance(settings, LikelihoodSettings):
            raise TypeError(f"PoseCost: expected settings: LikelihoodSettings or None, got {type(settings).__name__}")
        opts = {f: getattr(settings, f) for f in settings.__dataclass_fields__}
        opts.update(given)
        (edge_step, silhouette_step, min_segments, lookup, reject_invalid, invalid_penalty, invalid_mode,
         invalid_tolerance_mm, invalid_scale_mm, bidirectional_weight, coverage_points, render_tau,
         limit_weight, compile) = (opts[k] for k in (
            "edge_step", "silhouette_step", "min_segments", "lookup", "reject_invalid", "invalid_penalty",
            "invalid_mode", "invalid_tolerance_mm", "invalid_scale_mm", "bidirectional_weight",
            "coverage_points", "render_tau", "limit_weight", "compile"))
        if lookup not in ("nearest", "bilinear"):
            raise ValueError(f"PoseCost: lookup must be 'nearest' or 'bilinear', got {lookup!r}")
        if invalid_mode not in INVALID_MODES:
            raise ValueError(f"PoseCost: invalid_mode must be one of {INVALID_MODES}, got {invalid_mode!r}")
        if not (invalid_scale_mm > 0 and invalid_tolerance_mm >= 0):
            raise ValueError(f"PoseCost: expected invalid_scale_mm > 0 and invalid_tolerance_mm >= 0, got "
                             f"{invalid_scale_mm}, {invalid_tolerance_mm}")
        if backend not in BACKENDS:
            raise ValueError(f"PoseCost: backend must be one of {BACKENDS}, got {backend!r}")
        if not isinstance(cameras, Cameras):
            raise TypeError(f"PoseCost: expected Cameras, got {type(cameras).__name__}")
        if cameras.any_fisheye:
            fish = [n for n, f in zip(cameras.names, cameras.fisheye.tolist()) if f]
            raise ValueError(f"PoseCost: cameras {fish} are fisheye; the likelihood projects pinhole cameras "
                             f"only (undistort those views to a pinhole first)")
        check_likelihood_options(edge_step=edge_step, silhouette_step=silhouette_step, min_segments=min_segments,
                                 invalid_penalty=invalid_penalty, bidirectional_weight=bidirectional_weight,
                                 coverage_points=coverage_points, render_tau=render_tau, limit_weight=limit_weight)
        #: the :class:`LikelihoodSettings` this cost was built with.
        self.settings = LikelihoodSettings(**opts) if given else settings
        edges, fg = _check_maps(observation, cameras)
        self.model = model
        dtype, device = model.dtype, model.device
        self.cameras = cameras.to(device=device, dtype=dtype)
        self.register_buffer("edges", edges[:, 0].to(device=device, dtype=dtype), persistent=False)
        self.register_buffer("foreground", fg[:, 0].to(device=device, dtype=dtype), persistent=False)
        self.edge_step, self.silhouette_step, self.min_segments = edge_step, silhouette_step, min_segments
        self.lookup = lookup
        self.reject_invalid, self.invalid_penalty = reject_invalid, invalid_penalty
        self.invalid_mode = invalid_mode
        self.invalid_tolerance_mm, self.invalid_scale_mm = float(invalid_tolerance_mm), float(invalid_scale_mm)
        self.bidirectional_weight, self.coverage_points, self.render_tau = bidirectional_weight, coverage_points, render_tau
        self.limit_weight = limit_weight
        self.keypoint_weight, self.keypoint_scale_mm = float(opts["keypoint_weight"]), float(opts["keypoint_scale_mm"])
        detections = observed_keypoints(observation, cameras, self.keypoint_weight, dtype, device)
        #: the keypoint term of the observation's detections (:class:`.keypoints.KeypointTerm`), or None
        self._keypoints = (None if detections is None else
                           KeypointTerm(cameras.to(device=device, dtype=dtype), detections, self.keypoint_scale_mm))
        if limits is None:
            from torchtrack.body.dofs import default_limits
            limits = default_limits(dtype=dtype, device=device)
        lo, hi = (torch.as_tensor(x, dtype=dtype, device=device) for x in limits)
        self.register_buffer("limit_lower", lo, persistent=False)
        self.register_buffer("limit_upper", hi, persistent=False)
        self._fg_points = self._fg_point_valid = None
        rest = model(torch.zeros(1, 31, dtype=dtype, device=device))
        self._pairs = pair_constants(rest)
        self._outline = outline_constants(rest)
        self._eyes = self.cameras.centres
        self._edge_err = ((1.0 - self.edges) ** 2).contiguous()          # [V, H, W]
        self._sil_err = (1.0 - self.foreground).contiguous()
        native_ok = device.type == "cpu" and dtype in (torch.float32, torch.float64) and lookup == "nearest"
        if backend == "native":
            if not native_ok:
                raise ValueError("PoseCost: backend='native' computes the whole exact cost in the C++ "
                                 "operator: it needs a CPU float32/float64 model and lookup='nearest' "
                                 f"(got {device.type}, {dtype}, lookup={lookup!r}); use backend='torch'")
            if not op.available():
                raise RuntimeError("PoseCost: backend='native' needs the C++ operator, which could not be "
                                   f"built ({native.failure()}); use backend='auto' to fall back to the torch path")
        if backend == "auto":
            backend = "native" if native_ok and op.available() else "torch"
        self.backend = backend
        self.compiled = compile
        self._dtype = dtype                       # plain attributes for forward's fast path
        self._op_total = torch.ops.torchtrack.pose_cost_total.default if backend == "native" else None
        # the torch sums' padded error maps (~12 ms each at 640x480): built on first use
        self._edge_maps = self._sil_maps = None
        #: the operator's constants (:func:`.op.pack_cost`), packed once (the foreground points
        #: only with a two-way term: packed on first use if its weight is set later, from the
        #: cameras and foreground given here)
        self._cameras_given, self._foreground_given = cameras, fg
        self._native_pack = self._pack_native(cameras, fg) if backend == "native" else None
        self._geometry = self._geometry_tensors
        self._edge_core, self._sil_core = fused.edge_core, fused.silhouette_core
        if compile:
            self._geometry = torch.compile(self._geometry_tensors, dynamic=False)
            # the dense sums only off the CPU: there their compiled dynamic-shape kernels
            # measured 2-3x slower than eager
            if device.type != "cpu":
                self._edge_core = torch.compile(fused.edge_core, dynamic=True)
                self._sil_core = torch.compile(fused.silhouette_core, dynamic=True)

    def _pack_native(self, cameras: Cameras, foreground: torch.Tensor) -> op.CostPack:
        """Pack the operator's constants, all float64 (see ``backend`` in the class doc).

        Args:
            cameras: the cameras as given (converted to float64 here, not from the model's
                dtype); foreground: the observation's [V, 1, H, W] foreground.
        """
        body = _float64_body(self.model)
        shape = SimpleNamespace(radii=body["radii"], lengths=body["cone_lengths"])
        cams = cameras.to(device="cpu", dtype=torch.float64)
        points = valid = None
        if self.bidirectional_weight > 0:
            points, valid = foreground_points(foreground[:, 0].to("cpu", torch.float64), self.coverage_points)
            # the same points for the torch path's two-way term (taken where particles need grad)
            pts = points.to(self.foreground.dtype)
            self._fg_points = torch.cat([pts, torch.ones_like(pts[..., :1])], -1)   # [V, M, 3]
            self._fg_point_valid = valid
        return op.pack_cost(body, pair_constants(shape), outline_constants(shape),
                            (cams.centres, cams.R, cams.t, cams.K, cams.dist),
                            self._edge_err, self._sil_err, points, valid, edge_step=self.edge_step,
                            silhouette_step=self.silhouette_step, min_segments=self.min_segments,
                            render_tau=self.render_tau)

    # --------------------------------------------------------------- stages
    def samples(self, state: BodyState) -> SampleSet:
        """Sample points of the posed body in every view (see :mod:`.samples`)."""
        H, W = self.edges.shape[-2:]
        traps = guard_trapezoids(cone_trapezoids(state, self.cameras), H, W)
        return sample_points(traps, self.edge_step, self.silhouette_step, self.min_segments)

    def _geometry_tensors(self, particles: torch.Tensor):
        """The pose-dependent geometry in one graph (what ``compile=True`` compiles).

        Args:
            particles: [N, 31] checked, in the model's dtype.
        Returns:
            (traps [N, V, L, 4, 2] guarded, edge_n [N, V, L, 2], rows [N, V, L],
            cols [N, V, L] segment counts, invalid [N] bool or None; with
            ``invalid_mode="soft"`` the penetration depths [N, 3] mm instead; joints
            [N, 15, 3] mm, for the keypoint term).
        """
        state = self.model(particles)
        invalid = None
        if self.reject_invalid:
            invalid = (penetration_depth(state, self._pairs) if self.invalid_mode == "soft"
                       else self_intersecting(state, self._pairs))
        cams = self.cameras
        traps = project_trapezoids(state, self._eyes, cams.R, cams.t, cams.K, cams.dist, self._outline)
        H, W = self.edges.shape[-2:]
        traps = guard_trapezoids(traps, H, W)
        edge_n = fused.edge_counts(traps, self.edge_step, self.min_segments)
        rows, cols = fused.silhouette_counts(traps, self.silhouette_step, self.min_segments)
        return traps, edge_n, rows, cols, invalid, state.joints

    def _run_geometry(self, x: torch.Tensor):
        """:meth:`_geometry_tensors`, compiled where asked; a compile that fails (no working
        toolchain) falls back to eager with a warning (an error of the inputs re-raises there)."""
        if self._geometry is self._geometry_tensors:
            return self._geometry_tensors(x)
        try:
            return self._geometry(x)
        except Exception as exc:  # noqa: BLE001 - torch.compile raises many kinds
            warnings.warn(f"PoseCost: torch.compile failed ({type(exc).__name__}: {str(exc)[:200]}); "
                          "running eager", RuntimeWarning, stacklevel=3)
            self._geometry = self._geometry_tensors
            return self._geometry_tensors(x)

    def _uses_native(self, x: torch.Tensor) -> bool:
        return self.backend == "native" and not (x.requires_grad and torch.is_grad_enabled())
    #: a particle with a non-finite DOF costs +inf (:meth:`terms`): the optimisers need not check
    guards_non_finite = True

    def terms(self, particles: torch.Tensor) -> CostTerms:
        """All cost terms of ``particles`` [N, 31] (framework order).

        A particle with a non-finite DOF (NaN, inf) costs +inf (``total``) and is not ``valid``;
        its other terms are those of the zero pose (it is never evaluated)."""
        particles = check_pose(particles)
        row = particles.sum(dim=-1)                         # [N] NaN or inf where a DOF is not finite
        if particles.device.type == "cpu":
            # one host check: a finite batch (the common case) goes through untouched; the C++
            # kernel must not see a NaN (C truncation of NaN pixel coordinates is undefined)
            if math.isfinite(float(row.detach().sum())):
                return self._terms(particles)
            particles = torch.where(torch.isfinite(row)[:, None], particles, torch.zeros_like(particles))
        terms = self._terms(particles)                      # elsewhere: no host synchronisation
        inf = float("inf")
        total = torch.add(terms.total, row, alpha=0).nan_to_num_(nan=inf, neginf=inf)
        return CostTerms(terms.edge, terms.silhouette, terms.valid & (total < inf), terms.edge_count,
                         terms.silhouette_count, terms.bidirectional, terms.limit, total, terms.penetration,
                         terms.keypoint)

    def _terms(self, particles: torch.Tensor) -> CostTerms:
        """:meth:`terms` of finite particles [N, 31]."""
        x = particles.to(self.edges.dtype)
        if self._uses_native(x):
            return self._native_terms(x)
        traps, edge_n, rows, cols, invalid, joints = self._run_geometry(x)
        if self.lookup == "nearest":
            edge, n_edge, sil, n_sil = self._nearest_terms(traps, edge_n, rows, cols)
        else:
            s = sample_points(traps, self.edge_step, self.silhouette_step, self.min_segments)
            e, e_in = lookup_bilinear(self.edges, s.edge_uv, s.edge_valid)
            f, f_in = lookup_bilinear(self.foreground, s.sil_uv, s.sil_valid)
            edge, n_edge = _pooled_mean((1.0 - e) ** 2, e_in)
            sil, n_sil = _pooled_mean(1.0 - f, f_in)
        total = edge + sil
        depth = None
        if invalid is not None and self.invalid_mode == "soft":
            depth = invalid
            valid = ~(depth > 0).any(1)
            total = total + self._soft_penalty(depth).to(total.dtype)
        elif invalid is not None:
            valid = ~invalid
            total = total + self.invalid_penalty * invalid.to(total.dtype)
        else:
            valid = torch.ones_like(edge, dtype=torch.bool)
        bidir = None
        if self.bidirectional_weight > 0:
            bidir = self._bidirectional(traps)
            total = total + self.bidirectional_weight * bidir
        limit = None
        if self.limit_weight > 0:
            limit = self._limit_term(x)
            total = total + self.limit_weight * limit
        keypoint = None
        if self._keypoints is not None:
            keypoint = self._keypoints(joints)
            total = total + self.keypoint_weight * keypoint
        return CostTerms(edge, sil, valid, n_edge, n_sil, bidir, limit, total, depth, keypoint)

    def _soft_penalty(self, depth: torch.Tensor) -> torch.Tensor:
        """[N] the soft geometry penalty of penetration depths [N, 3] mm."""
        return soft_invalid_penalty(depth, self.invalid_penalty, self.invalid_tolerance_mm,
                                    self.invalid_scale_mm)

    def _limit_term(self, x: torch.Tensor) -> torch.Tensor:
        """[N] the joint-limit penalty of ``x`` [N, 31]: squared excess beyond the limits."""
        scale = torch.ones_like(self.limit_lower)
        scale[3:6] = 1e-3
        excess = (torch.relu(self.limit_lower - x) + torch.relu(x - self.limit_upper)) * scale
        return (excess ** 2).sum(1)

    def _native_out(self, x: torch.Tensor) -> torch.Tensor:
        """[N, 9] the operator's output (:func:`.op.pose_cost`) for checked particles ``x``
        [N, 31] in the model's dtype (no autograd)."""
        bidirectional = self.bidirectional_weight > 0
        pack = self._native_pack
        if pack is None or (bidirectional and not pack.has_points):   # backend or weight set later
            pack = self._native_pack = self._pack_native(self._cameras_given, self._foreground_given)
        # soft geometry mode: the operator flags the failing poses (no hard penalty in its total);
        # their penetration depths and the soft penalty are added in _native_terms
        penalty = 0.0 if self.invalid_mode == "soft" else self.invalid_penalty
        return op.pose_cost(pack, x, reject_invalid=self.reject_invalid, bidirectional=bidirectional,
                            invalid_penalty=penalty, bidirectional_weight=self.bidirectional_weight)

    def _native_terms(self, x: torch.Tensor) -> CostTerms:
        """:meth:`terms` with the whole exact cost in one operator call (``backend="native"``).

        Args:
            x: [N, 31] checked particles in the model's dtype (no autograd).
        """
        # one unbind rather than nine slices: at N = 10 every tensor operation costs microseconds
        edge, sil, _, n_edge, _, n_sil, invalid, bidir, total = self._native_out(x).unbind(1)
        valid = invalid == 0 if self.reject_invalid else torch.ones_like(edge, dtype=torch.bool)
        depth = None
        if self.reject_invalid and self.invalid_mode == "soft":
            depth = torch.zeros(x.shape[0], 3, dtype=total.dtype, device=total.device)
            failing = torch.nonzero(~valid).flatten()
            if failing.numel():   # only the particles the operator's test fails: their depths in torch
                depth[failing] = penetration_depth(self.model(x[failing]), self._pairs).to(total.dtype)
            total = total + self._soft_penalty(depth)
        if self.bidirectional_weight <= 0:
            bidir = None
        limit = None
        if self.limit_weight > 0:
            limit = self._limit_term(x)
            total = total + self.limit_weight * limit
        keypoint = None
        if self._keypoints is not None:     # the operator keeps its joints: forward kinematics here
            keypoint = self._keypoints(self.model(x).joints)
            total = total + self.keypoint_weight * keypoint
        return CostTerms(edge, sil, valid, n_edge.long(), n_sil.long(), bidir, limit, total, depth, keypoint)

    def _nearest_terms(self, traps, edge_n, rows, cols):
        """Exact-framework means and counts with the fused torch sums (:mod:`.fused`)."""
        if self._edge_maps is None:
            self._edge_maps = fused.error_maps(self._edge_err)
            self._sil_maps = fused.error_maps(self._sil_err)
        start, delta, n = fused.edge_inputs(traps, edge_n)
        # the slot grids' sizes: one host sync for the three largest counts
        K, I, Ks = (int(v) for v in torch.stack([n.max(), rows.max(), cols.max()]).tolist())
        k = torch.arange(K + 1, device=traps.device)
        e_sum, e_n = self._edge_core(start, delta, n, k, self._edge_maps).unbind(-1)
        i = torch.arange(I + 1, device=traps.device)
        k = torch.arange(Ks, device=traps.device)
        s_sum, s_n = self._sil_core(*fused.silhouette_inputs(traps), rows, cols, i, k,
                                    self._sil_maps).unbind(-1)
        one = torch.ones_like(e_sum)
        edge = torch.where(e_n > 0, e_sum / e_n.clamp(min=1), one)
        sil = torch.where(s_n > 0, s_sum / s_n.clamp(min=1), one)
        return edge, e_n.long(), sil, s_n.long()

    def _bidirectional(self, traps: torch.Tensor) -> torch.Tensor:
        """[N] share of the image foreground that the model does not cover.

        The soft rasteriser's rule (sigmoid(-d / tau) per projected cone, combined as
        1 - prod(1 - p)) evaluated at ``coverage_points`` foreground pixels per view (a regular
        subsample of the foreground, chosen once per observation) instead of a dense grid, with
        d the largest signed distance to the trapezoid's four edge lines (exact inside a convex
        quad, a lower bound of the Euclidean distance outside, which only matters within a few
        tau of the outline).
        """
        if self._fg_points is None:
            pts, ok = foreground_points(self.foreground, self.coverage_points)
            self._fg_points = torch.cat([pts, torch.ones_like(pts[..., :1])], -1)   # [V, M, 3] homogeneous
            self._fg_point_valid = ok
        a = traps                                                              # [N, V, L, 4, 2]
        e = traps.roll(-1, dims=-2) - traps                                    # edge vectors
        area = (a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]).sum(-1)         # 2 x signed area [N, V, L]
        sign = torch.where(area < 0, -1.0, 1.0).to(traps.dtype)[..., None]
        length = torch.linalg.vector_norm(e, dim=-1).clamp(min=1e-9)
        nx = sign * e[..., 1] / length                                         # outward normals
        ny = -sign * e[..., 0] / length
        c = -(nx * a[..., 0] + ny * a[..., 1])
        lines = torch.stack([nx, ny, c], -1)                                   # [N, V, L, 4, 3]
        d = torch.einsum("nvlkc,vmc->nvlkm", lines, self._fg_points).amax(-2)  # [N, V, L, M]
        tau = max(self.render_tau, 1e-6)
        uncovered = torch.nn.functional.logsigmoid(d / tau).sum(2).exp()       # prod(1 - p) [N, V, M]
        w = self._fg_point_valid.to(uncovered.dtype)[None]
        return (uncovered * w).flatten(1).sum(1) / w.sum().clamp(min=1)

    def forward(self, particles: torch.Tensor) -> torch.Tensor:
        """[N, 31] particles -> [N] cost (lower is better)."""
        if (self._op_total is not None and self.limit_weight <= 0 and self.invalid_mode == "hard"
                and self._keypoints is None
                and type(particles) is torch.Tensor
                and particles.dtype == self._dtype and particles.dim() == 2 and particles.shape[1] == 31
                and not (particles.requires_grad and torch.is_grad_enabled())):
            # the operator's total in one call: at the tracker's N = 10 per call, every tensor
            # operation and Python layer saved here is a few percent of the frame
            pack, weight = self._native_pack, self.bidirectional_weight
            if pack is None or (weight > 0 and not pack.has_points):
                pack = self._native_pack = self._pack_native(self._cameras_given, self._foreground_given)
            flags = (op.REJECT_INVALID if self.reject_invalid else 0) | (op.BIDIRECTIONAL if weight > 0 else 0)
            return self._op_total(particles, pack.ints, pack.reals, pack.edge_err, pack.sil_err, flags,
                                  float(self.invalid_penalty), float(weight))
        return self.terms(particles).total

    def extra_repr(self) -> str:
        return (f"views={self.cameras.num_views}, size={tuple(self.edges.shape[-2:])}, lookup={self.lookup!r}, "
                f"reject_invalid={self.reject_invalid}, invalid_mode={self.invalid_mode!r}, bidirectional_weight={self.bidirectional_weight}")
