"""Fitting the cone body model to motion capture: a subject's shape, then its poses.

As Balan's framework fits a subject model to a motion-capture subject, in two steps:

- :func:`fit_body_shape` (:mod:`torchtrack.body.shape_fit`): the 18 lengths from the mocap's
  joint distances (medians over frames), radii from a given table or the default adult scaled
  to the fitted stature;
- :func:`fit_pose`: the 31 DOFs of every frame such that the model's 15 evaluation joints
  match the mocap's, all T frames solved at once as one batch. The residual is the floor of
  any tracker's joint error on that motion with that body (the 'oracle').

Every model length is exactly one distance between two evaluation joints in every pose (the
table in :mod:`torchtrack.body.shape_fit`), and the pose is then determined by the joints except
for five null directions, which :func:`fit_pose` resolves with a weak prior towards the
canonical pose: pelvis pitch against thorax bend (``thorax_ry``), thorax twist against the two
clavicles, the head's twist, and the twist of a thigh or upper arm while its knee or elbow is
straight.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .dofs import DOF_NAMES, NUM_DOFS, default_limits
from .model import JOINT_NAMES, BodyModel
from .pose import canonical_pose
from .shape import BodyShape
from .shape_fit import _J, _joints_of, _unit, estimate_stature, fit_body_shape, joint_lengths
from .skeleton import euler_zxy, frame_specs

__all__ = ["MIRROR_JOINTS", "PRIOR_DOFS", "PoseFit", "estimate_stature", "fit_body_shape", "fit_pose",
           "flip_facing", "initial_poses", "joint_lengths"]

_D = {name: i for i, name in enumerate(DOF_NAMES)}


#: DOFs the joints leave (nearly) undetermined, pulled weakly towards the canonical pose.
PRIOR_DOFS: tuple[str, ...] = (
    "thorax_ry", "thorax_rz", "lclavicle_rx", "lclavicle_ry", "rclavicle_rx", "rclavicle_ry",
    "lhip_rz", "rhip_rz", "lshoulder_rz", "rshoulder_rz", "head_rz",
)
#: DOFs left out of the limit penalty: the heading is periodic (unwrapped over time).
_UNBOUNDED = (_D["pelvis_rz"],)
_TRANSLATION = slice(3, 6)
#: |sin| of a hinge angle below which the limb counts as straight (its twist is undetermined).
_STRAIGHT = 1e-3


# ============================================================================ pose
@dataclass(frozen=True)
class PoseFit:
    """Poses fitted to joints.

    Attributes:
        poses: [T, 31] framework-order poses (rad, mm).
        residual: [T] mean over the 15 joints of the model-to-target distance, mm.
        joint_errors: [T, 15] per-joint distance, mm.
    """

    poses: torch.Tensor
    residual: torch.Tensor
    joint_errors: torch.Tensor


def _wrap(angle: torch.Tensor, centre) -> torch.Tensor:
    """``angle`` + 2 pi k in [centre - pi, centre + pi)."""
    return torch.remainder(angle - centre + math.pi, 2 * math.pi) - math.pi + centre


def _violation(values: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """[T, k] values, [k] bounds -> [T] summed distance outside the box."""
    return ((lo - values).clamp_min(0) + (values - hi).clamp_min(0)).sum(-1)


def _limb_angles(R_pre, d, w, s: float, s_child: float, dofs: tuple[int, ...], ref, lo, hi, centre):
    """Closed-form angles of one 2- or 3-DOF joint and its hinge child.

    The joint's frame is ``R_pre E(x, y, z)^-1`` (``E = Rz Rx Ry``), its segment points along
    ``s`` times its z axis; the child's frame is the joint's times ``Ry(-k)``, its segment
    along ``s_child`` times its z axis.

    Args:
        R_pre: [T, 3, 3] parent frame times the joint's constant rotation (world).
        d: [T, 3] unit direction of the joint's segment (world).
        w: [T, 3] unit direction of the child segment, or None (no twist, no hinge).
        dofs: pose indices (x, y[, z[, k]]).
        ref, lo, hi, centre: [31] canonical pose, limits and wrap centres.
    Returns:
        [T, len(dofs)] angles. Of the candidates (the Euler branches (x, y) and
        (pi - x, y + pi), each with the hinge flexed either way, (z, k) or (z + pi, -k)) the one
        least outside the limits, then the one nearest the canonical pose; each angle is
        wrapped into the 2 pi window around its limits' centre. A straight hinge (sin k below
        :data:`_STRAIGHT`) keeps the canonical twist.
    """
    p = s * (R_pre.transpose(-1, -2) @ d.unsqueeze(-1)).squeeze(-1)         # [T, 3]
    x0 = torch.asin(p[:, 1].clamp(-1, 1))
    y0 = torch.atan2(-p[:, 0], p[:, 2])
    idx = list(dofs)
    cands = []
    for x, y in ((x0, y0), (math.pi - x0, y0 + math.pi)):
        x, y = _wrap(x, centre[idx[0]]), _wrap(y, centre[idx[1]])
        if w is None:
            cands.append(torch.stack([x, y], -1))
            continue
        Q = R_pre @ euler_zxy(x, y, torch.zeros_like(x)).transpose(-1, -2)
        v = s_child * (Q.transpose(-1, -2) @ w.unsqueeze(-1)).squeeze(-1)  # (-sk cz, sk sz, ck)
        bent = (v[:, 0] ** 2 + v[:, 1] ** 2).sqrt() > _STRAIGHT
        for sign in (1.0, -1.0):     # hinge flexion sin k < 0 (sign 1) or > 0 (sign -1)
            twist = torch.atan2(-sign * v[:, 1], sign * v[:, 0])
            twist = torch.where(bent, twist, ref[idx[2]].expand_as(twist))
            twist = _wrap(twist, centre[idx[2]])
            k = torch.atan2(v[:, 1] * twist.sin() - v[:, 0] * twist.cos(), v[:, 2])
            cands.append(torch.stack([x, y, twist, k], -1))
    best = cands[0]
    best_viol = _violation(best, lo[idx], hi[idx])
    best_dev = ((best - ref[idx]) ** 2).sum(-1)
    for a in cands[1:]:
        viol = _violation(a, lo[idx], hi[idx])
        dev = ((a - ref[idx]) ** 2).sum(-1)
        better = (viol < best_viol - 1e-9) | ((viol - best_viol).abs() <= 1e-9) & (dev < best_dev)
        best = torch.where(better[:, None], a, best)
        best_viol = torch.where(better, viol, best_viol)
        best_dev = torch.where(better, dev, best_dev)
    return best


def initial_poses(model: BodyModel, joints: torch.Tensor, limits=None) -> torch.Tensor:
    """Closed-form inverse kinematics: one pose per frame, exact on the model's own joints.

    The pelvis sits on the hip line at the model's hip offsets, its y axis along l_hip - r_hip,
    its z axis towards the thorax (thorax bend 0) unless that puts a hip flexion outside its
    limits (then the pelvis pitches and the thorax bends just enough); the thorax twist puts the shoulders on the
    thorax's lateral axis (clavicles then take the rest); every limb is solved in closed form
    from its joints (:func:`_limb_angles`), the root first, then down the tree through the
    model's own frames. The heading is unwrapped over time.

    Args:
        model: the body model, in the joints' dtype and device.
        joints: [T, 15, 3] mm.
        limits: ([31] lower, [31] upper) used to choose Euler branches and wrap angles, or None.
    Returns:
        [T, 31] poses.
    """
    j = joints
    T = j.shape[0]
    dt = dict(dtype=j.dtype, device=j.device)
    ref = canonical_pose(model.shape, **dt)
    if limits is None:
        lo = torch.full((NUM_DOFS,), -math.inf, **dt)
        hi = torch.full((NUM_DOFS,), math.inf, **dt)
        centre = ref
    else:
        lo, hi = limits
        centre = torch.where(torch.isfinite(lo + hi), (lo + hi) / 2, ref)
    L = model.shape.lengths.to(**dt)
    A = torch.tensor([spec.A[:3, :3].tolist() for spec in frame_specs(model.shape)], **dt)  # [12, 3, 3]
    pose = ref.expand(T, NUM_DOFS).clone()

    def seg(a, b):
        return _unit(j[:, _J[b]] - j[:, _J[a]])

    args = (ref, lo, hi, centre)

    def legs(R):
        left = _limb_angles(R @ A[0], seg("l_hip", "l_knee"), seg("l_knee", "l_ankle"), 1, 1,
                            (6, 7, 8, 9), *args)
        right = _limb_angles(R @ A[2], seg("r_hip", "r_knee"), seg("r_knee", "r_ankle"), 1, 1,
                             (10, 11, 12, 13), *args)
        return left, right

    # root: y along the hip line, z towards the thorax, then pitched forward by delta
    y_axis = _unit(j[:, _J["l_hip"]] - j[:, _J["r_hip"]])
    pelvis = 0.5 * (j[:, _J["l_hip"]] - L[1] * y_axis + j[:, _J["r_hip"]] + L[5] * y_axis)
    up = j[:, _J["thorax"]] - pelvis
    z_axis = _unit(up - (up * y_axis).sum(-1, keepdim=True) * y_axis)
    R = torch.stack([torch.linalg.cross(y_axis, z_axis, dim=-1), y_axis, z_axis], -1)
    # Pitching the pelvis forward by delta about its y axis (thorax and legs fixed in the
    # world) adds delta to both hip flexions and -delta to the thorax bend: pick the delta
    # nearest 0 (thorax_ry = 0, as the prior of fit_pose wants) that keeps all three inside
    # their limits (or the middle of the gap where no delta can).
    left, right = legs(R)
    iy, ly, ry_ = _D["thorax_ry"], _D["lhip_ry"], _D["rhip_ry"]
    low = torch.stack([-hi[iy].expand(T), lo[ly] - left[:, 1], lo[ry_] - right[:, 1]], -1).amax(-1)
    high = torch.stack([-lo[iy].expand(T), hi[ly] - left[:, 1], hi[ry_] - right[:, 1]], -1).amin(-1)
    delta = torch.where(low <= high, torch.zeros_like(low).clamp(low, high), (low + high) / 2)
    delta = torch.nan_to_num(delta, nan=0.0, posinf=0.0, neginf=0.0)
    zero = torch.zeros_like(delta)
    R = R @ euler_zxy(zero, delta, zero)
    pose[:, 0] = torch.asin(R[:, 2, 1].clamp(-1, 1))
    pose[:, 1] = torch.atan2(-R[:, 2, 0], R[:, 2, 2])
    pose[:, 2] = torch.atan2(-R[:, 0, 1], R[:, 1, 1])
    pose[:, 3:6] = pelvis
    pose[:, 6:10], pose[:, 10:14] = legs(R)
    # thorax: bend from the thorax point in the pelvis frame, L0 (sin ty, 0, cos ty); twist
    # from the shoulder line r - l, along the thorax's +y = R X180 Ry(-ty) (sin tz, cos tz, 0)
    p = (R.transpose(-1, -2) @ up[..., None])[..., 0]
    ty = torch.atan2(p[:, 0], p[:, 2])
    R_bent = R @ A[4] @ euler_zxy(zero, ty, zero).transpose(-1, -2)
    q = (R_bent.transpose(-1, -2) @ (j[:, _J["r_shoulder"]] - j[:, _J["l_shoulder"]])[..., None])[..., 0]
    pose[:, iy] = ty
    pose[:, _D["thorax_rz"]] = _wrap(torch.atan2(q[:, 0], q[:, 1]), centre[_D["thorax_rz"]])

    frames = _frame_rotations(model, pose)                                 # [T, 13, 3, 3]
    R_thorax = frames[:, 5]
    pose[:, [14, 15]] = _limb_angles(R_thorax @ A[5], seg("thorax", "l_shoulder"), None, -1, 0, (14, 15), *args)
    pose[:, [20, 21]] = _limb_angles(R_thorax @ A[8], seg("thorax", "r_shoulder"), None, -1, 0, (20, 21), *args)
    pose[:, [28, 29]] = _limb_angles(R_thorax @ A[11], seg("thorax", "head_top"), None, 1, 0, (28, 29), *args)
    frames = _frame_rotations(model, pose)
    pose[:, 16:20] = _limb_angles(frames[:, 6] @ A[6], seg("l_shoulder", "l_elbow"), seg("l_elbow", "l_wrist"),
                                  -1, -1, (16, 17, 18, 19), *args)
    pose[:, 22:26] = _limb_angles(frames[:, 9] @ A[9], seg("r_shoulder", "r_elbow"), seg("r_elbow", "r_wrist"),
                                  -1, -1, (22, 23, 24, 25), *args)
    return _unwrap_heading(pose)


def _frame_rotations(model: BodyModel, pose: torch.Tensor) -> torch.Tensor:
    """[T, 31] -> [T, 13, 3, 3] world rotations of the tree frames (``FRAME_NAMES`` order)."""
    frames = model.frames(pose)
    if isinstance(frames, tuple):       # (R [T, 13, 3, 3], t [T, 13, 3])
        return frames[0]
    return frames[..., :3, :3]          # [T, 13, 4, 4]


def _unwrap_heading(pose: torch.Tensor) -> torch.Tensor:
    """Heading (pose[:, 2]) made continuous over frames; the first frame in [-pi, pi)."""
    rz = pose[:, 2]
    step = _wrap(rz[1:] - rz[:-1], 0.0)
    first = _wrap(rz[:1], 0.0)
    out = pose.clone()
    out[:, 2] = torch.cat([first, first + torch.cumsum(step, 0)])
    return out


class _Residual:
    """r(pose [T, 31]) -> [T, R] stacked residuals (mm): joints, prior, limits."""

    def __init__(self, model, target, ref, prior_weight, limits, limit_weight):
        self.model, self.target = model, target
        self.prior_idx = [_D[n] for n in PRIOR_DOFS]
        self.prior_ref = ref[self.prior_idx]
        self.prior_weight = float(prior_weight)
        self.limits = limits
        self.limit_weight = float(limit_weight)
        self.bounded = [i for i in range(NUM_DOFS) if i not in _UNBOUNDED]

    def __call__(self, pose: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """pose [T', 31] for the target frames ``rows`` [T'] (all T when None) -> [T', R]."""
        T = pose.shape[0]
        target = self.target if rows is None else self.target[rows]
        parts = [(self.model(pose).joints - target).reshape(T, -1)]
        if self.prior_weight > 0:
            parts.append(self.prior_weight * (pose[:, self.prior_idx] - self.prior_ref))
        if self.limits is not None and self.limit_weight > 0:
            lo, hi = self.limits
            a = pose[:, self.bounded]
            parts.append(self.limit_weight * (a - torch.maximum(torch.minimum(a, hi[self.bounded]),
                                                                lo[self.bounded])))
        return torch.cat(parts, 1)


def _levenberg_marquardt(fun, pose, iterations: int, project=None) -> torch.Tensor:
    """Batched Levenberg-Marquardt (Marquardt's diagonal scaling), one damping per frame.

    Frames are independent, so the Jacobian of every frame comes from one forward-mode pass
    with 31 tangents (``torch.func.jacfwd`` of an offset shared by all frames): [T, R, 31].
    A step is kept per frame only where it lowers that frame's cost; converged frames drop
    out of the batch.
    """
    T = pose.shape[0]
    pose = pose.clone()
    r = fun(pose)
    cost = (r * r).sum(1)
    lam = pose.new_full((T,), 1e-3)
    active = torch.ones(T, dtype=torch.bool, device=pose.device)
    zero = pose.new_zeros(NUM_DOFS)
    eye = torch.eye(NUM_DOFS, dtype=pose.dtype, device=pose.device)
    for _ in range(iterations):
        rows = active.nonzero().flatten()
        if rows.numel() == 0:
            break
        p, r_a, c_a, l_a = pose[rows], r[rows], cost[rows], lam[rows]
        J = torch.func.jacfwd(lambda delta: fun(p + delta, rows))(zero)     # [T', R, 31]
        Jt = J.transpose(1, 2)
        H = Jt @ J
        g = (Jt @ r_a.unsqueeze(-1)).squeeze(-1)
        diag = H.diagonal(dim1=1, dim2=2).clamp_min(1e-6)
        A = H + l_a[:, None, None] * torch.diag_embed(diag) + 1e-12 * eye
        new = p + torch.linalg.solve(A, -g)
        if project is not None:
            new = project(new)
        r_new = fun(new, rows)
        c_new = (r_new * r_new).sum(1)
        accept = c_new < c_a
        gain = (c_a - c_new) / c_a.clamp_min(1e-30)
        pose[rows] = torch.where(accept[:, None], new, p)
        r[rows] = torch.where(accept[:, None], r_new, r_a)
        cost[rows] = torch.where(accept, c_new, c_a)
        l_new = torch.where(accept, l_a / 3, l_a * 4).clamp(1e-10, 1e10)
        lam[rows] = l_new
        done = (accept & (gain < 1e-9)) | (~accept & (l_new >= 1e10)) | (c_new < 1e-20)
        active[rows] = ~done
    return pose


def _adam(fun, pose, iterations: int, lr: float, project=None) -> torch.Tensor:
    """Adam on the summed squared residuals, translations in units of 100 mm, cosine-decayed lr."""
    scale = torch.ones(NUM_DOFS, dtype=pose.dtype, device=pose.device)
    scale[_TRANSLATION] = 100.0
    u = (pose / scale).detach().requires_grad_(True)
    opt = torch.optim.Adam([u], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(iterations, 1), eta_min=lr * 1e-3)
    for _ in range(iterations):
        opt.zero_grad()
        r = fun(u * scale)
        (r * r).sum().backward()
        opt.step()
        sched.step()
        if project is not None:
            with torch.no_grad():
                u.copy_(project(u * scale) / scale)
    return (u * scale).detach()


def _check_limits(limits, dt) -> tuple[torch.Tensor, torch.Tensor] | None:
    if limits is None or limits is False:
        return None
    if limits is True:
        return default_limits(**dt)
    try:
        lo, hi = limits
    except (TypeError, ValueError):
        raise TypeError("limits: expected True, False/None or a (lower [31], upper [31]) pair") from None
    lo, hi = torch.as_tensor(lo).to(**dt), torch.as_tensor(hi).to(**dt)
    if lo.shape != (NUM_DOFS,) or hi.shape != (NUM_DOFS,):
        raise ValueError(f"limits: expected lower and upper [31], got {list(lo.shape)} and {list(hi.shape)}")
    if (lo > hi).any():
        bad = [DOF_NAMES[i] for i in (lo > hi).nonzero().flatten().tolist()]
        raise ValueError(f"limits: lower > upper for {bad}")
    return lo, hi


def fit_pose(shape: BodyShape | BodyModel, joints, *, init=None, method: str = "lm",
             iterations: int | None = None, lr: float = 0.01, limits=True,
             limit_mode: str = "penalty", limit_weight: float = 1000.0, prior_weight: float = 3.0,
             return_residual: bool = False) -> torch.Tensor | PoseFit:
    """Poses whose 15 evaluation joints best match the given joints, all frames at once.

    Minimises, per frame, the sum of squared joint distances (mm^2) plus two soft terms:

    - a prior ``prior_weight`` (mm per rad) times the deviation from the canonical pose, on
      the DOFs the joints leave (nearly) undetermined (:data:`PRIOR_DOFS`: thorax bend and
      twist, clavicles, head twist, thigh and upper-arm twists); weak enough to bias determined
      joints by well under a millimetre;
    - with ``limit_mode="penalty"``, ``limit_weight`` (mm per rad or per mm) times the distance
      outside the anatomical limits of every DOF except the (periodic) heading; with
      ``"clamp"`` every iterate is projected into the limits instead.

    The start is closed-form inverse kinematics (:func:`initial_poses`), exact on the model's
    own joints, with Euler branches and twists chosen inside the limits; ``method="lm"``
    (default) refines it by batched Levenberg-Marquardt, a Gauss-Newton method through the
    differentiable body model that converges in a few iterations to float64 precision;
    ``method="adam"`` runs gradient descent instead. Frames are solved independently (the
    batch is T), so there is no drift; temporal consistency comes from the deterministic
    branch choice and the heading unwrapped over time. The computation runs in float64 on
    the joints' device; the result has the joints' dtype.

    Args:
        shape: the subject (:class:`BodyShape`, or a :class:`BodyModel` whose shape is used).
        joints: [T, 15, 3] (or [15, 3]) target joints in mm, order :data:`JOINT_NAMES`, or a
            ``Motion`` (anything with ``.joints``).
        init: [T, 31] or [31] start poses instead of the closed-form one.
        method: ``"lm"`` or ``"adam"``.
        iterations: at most this many iterations; default 30 (lm, stops earlier once
            converged) or 500 (adam).
        lr: Adam's learning rate (radians and units of 100 mm); unused by lm.
        limits: True (:func:`default_limits`), False / None (none) or (lower [31], upper [31]).
        limit_mode: ``"penalty"`` or ``"clamp"``.
        limit_weight: weight of the limit penalty, mm per unit outside.
        prior_weight: weight of the canonical prior, mm per rad (0 disables it).
        return_residual: return a :class:`PoseFit` instead of the poses alone.
    Returns:
        poses [T, 31], or :class:`PoseFit` (poses [T, 31], residual [T] mm, joint_errors
        [T, 15] mm).
    """
    if isinstance(shape, BodyModel):
        shape = shape.shape
    if not isinstance(shape, BodyShape):
        raise TypeError(f"expected a BodyShape or BodyModel, got {type(shape).__name__}")
    target = _joints_of(joints)
    out_dtype = target.dtype
    dt = dict(dtype=torch.float64, device=target.device)
    target = target.to(**dt)
    T = target.shape[0]
    if method not in ("lm", "adam"):
        raise ValueError(f"method must be 'lm' or 'adam', got {method!r}")
    if limit_mode not in ("penalty", "clamp"):
        raise ValueError(f"limit_mode must be 'penalty' or 'clamp', got {limit_mode!r}")
    if iterations is None:
        iterations = 30 if method == "lm" else 500
    if int(iterations) < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    if not (lr > 0 and prior_weight >= 0 and limit_weight >= 0):
        raise ValueError(f"expected lr > 0, prior_weight >= 0, limit_weight >= 0, "
                         f"got {lr}, {prior_weight}, {limit_weight}")
    box = _check_limits(limits, dt)
    model = BodyModel(shape).to(**dt)

    if init is None:
        pose = initial_poses(model, target, box)
    else:
        if not isinstance(init, torch.Tensor):
            raise TypeError(f"init: expected a tensor [T, 31] or [31], got {type(init).__name__}")
        if init.shape not in ((NUM_DOFS,), (T, NUM_DOFS)):
            raise ValueError(f"init: expected [{T}, 31] or [31], got {list(init.shape)}")
        pose = init.to(**dt).expand(T, NUM_DOFS).clone()

    project = None
    if box is not None and limit_mode == "clamp":
        lo, hi = box
        keep = torch.zeros(NUM_DOFS, dtype=torch.bool, device=target.device)
        keep[list(_UNBOUNDED)] = True

        def project(p):
            return torch.where(keep, p, torch.maximum(torch.minimum(p, hi), lo))

        pose = project(pose)
    fun = _Residual(model, target, canonical_pose(shape, **dt), prior_weight,
                    box if limit_mode == "penalty" else None, limit_weight)
    with torch.no_grad() if method == "lm" else torch.enable_grad():
        if method == "lm":
            pose = _levenberg_marquardt(fun, pose, int(iterations), project)
        else:
            pose = _adam(fun, pose, int(iterations), float(lr), project)
    pose = _unwrap_heading(pose.detach())
    if not return_residual:
        return pose.to(out_dtype)
    with torch.no_grad():
        err = (model(pose).joints - target).norm(dim=-1)                      # [T, 15]
    return PoseFit(poses=pose.to(out_dtype), residual=err.mean(1).to(out_dtype),
                   joint_errors=err.to(out_dtype))


#: ``joints[..., MIRROR_JOINTS, :]`` swaps the left and right joints of :data:`JOINT_NAMES`.
MIRROR_JOINTS: tuple[int, ...] = tuple(
    JOINT_NAMES.index({"l_": "r_", "r_": "l_"}.get(n[:2], n[:2]) + n[2:]) for n in JOINT_NAMES)


def flip_facing(model: BodyModel, poses: torch.Tensor) -> torch.Tensor:
    """The front/back "kinematic flip" of poses: facing the other way, same silhouette.

    A cone model's silhouettes and edges barely tell a person's front from the back: the pose
    turned by pi with left and right limbs exchanged projects nearly the same. This returns, for
    each pose, the anatomically valid pose whose left joints lie where the pose's right joints
    are (and vice versa): :func:`fit_pose` on the left/right-swapped joints, which inverts the
    heading. Knees and elbows bend one way only, so the flip of a bent limb is the nearest pose
    that the limits allow; a search started from both tells the two apart by their cost.

    Args:
        model: the body model (shape, dtype and device).
        poses: [H, 31] (or [31]) poses.
    Returns:
        poses of the same shape, dtype and device.
    """
    single = poses.dim() == 1
    poses = poses[None] if single else poses
    if poses.dim() != 2 or poses.shape[-1] != NUM_DOFS:
        raise ValueError(f"expected poses [H, {NUM_DOFS}] or [{NUM_DOFS}], got {tuple(poses.shape)}")
    joints = model(poses).joints[:, list(MIRROR_JOINTS)]
    flipped = fit_pose(model, joints).to(dtype=poses.dtype, device=poses.device)
    return flipped[0] if single else flipped
