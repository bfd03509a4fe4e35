"""The first frame: where a track starts (``init`` of :class:`~torchtrack.track.TrackerConfig`).

:class:`Initialiser` holds the first-frame searches of :class:`~torchtrack.track.Tracker`:
``canonical`` (the paper's plain start: one HPSO search from the canonical pose at the located
person, over every heading) and ``auto`` (headings, leg and arm hypotheses, front/back flips,
refined by gradient descent; :meth:`Initialiser._auto` describes the stages). ``given`` and
``keypoints:FILE`` take a pose as it is. The searches come from the tracker's
:class:`InitSearches` (by default :func:`~torchtrack.track.body_hpso`, the body's hierarchy,
and :class:`~torchtrack.optim.Descent`): ``Tracker(..., init_searches=InitSearches(hpso=...))``
runs the same stages with another search.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from torchtrack.body import JOINT_NAMES, canonical_pose
from torchtrack.body.dofs import TRANSLATION_DOFS
from torchtrack.body.pose import ANKLE_HEIGHT_MM
from torchtrack.optim import Bounds, Descent

from .costs import CountingCost
from .costs import pose_spread_of as _spread
from .locate import PersonLocation
from .optimisers import body_hpso

__all__ = ["BONE_RATIO", "InitSearches", "Initialiser", "WIDTH_RATIO", "hanging_limbs", "plausible_limbs"]

#: A detected limb bone (upper arm, forearm, thigh, shin) shorter or longer than these
#: multiples of the body's is a wrong detection: wide enough for a subject 1.2-2.3 m tall
#: measured against the default adult's bones, with the detections' noise.
BONE_RATIO = (0.5, 1.6)

#: The same for the shoulders' and the hips' widths, wider: a detector's hip and shoulder
#: keypoints sit apart from the body model's joints (the pelvis and thorax are their midpoints).
WIDTH_RATIO = (0.5, 2.0)

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
#: The limbs' bones, each chain from the shoulder or hip outwards: (parent, child) joint indices.
_LIMB_BONES: tuple[tuple[int, int], ...] = tuple(
    (_J[a], _J[b]) for side in ("l", "r") for a, b in (
        (f"{side}_shoulder", f"{side}_elbow"), (f"{side}_elbow", f"{side}_wrist"),
        (f"{side}_hip", f"{side}_knee"), (f"{side}_knee", f"{side}_ankle")))
#: The joints below each shoulder and hip.
_BELOW = {_J[f"{s}_{root}"]: (_J[f"{s}_{a}"], _J[f"{s}_{b}"]) for s in ("l", "r")
          for root, a, b in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle"))}


def plausible_limbs(joints: torch.Tensor, body: torch.Tensor) -> torch.Tensor:
    """``joints`` [15, 3] (mm, NaN where unseen) with NaN, too, where they are not of a body's
    proportions: both shoulders (hips) and their limbs where the shoulders' (hips') width is not
    within :data:`WIDTH_RATIO` of ``body``'s [15, 3] (any pose of the body: its joints'
    distances), and each elbow, wrist, knee or ankle whose bone from the joint above it is not
    within :data:`BONE_RATIO` of the body's, with the joint below it. Two views can agree on a
    wrong place (another person's arm, a left/right swap)."""
    out = joints.clone()
    nan = float("nan")
    for left, right in (("l_shoulder", "r_shoulder"), ("l_hip", "r_hip")):
        width = (out[_J[left]] - out[_J[right]]).norm()
        expected = (body[_J[left]] - body[_J[right]]).norm()
        if bool(torch.isfinite(width)) and not bool(WIDTH_RATIO[0] * expected <= width <= WIDTH_RATIO[1] * expected):
            for root in (_J[left], _J[right]):
                out[[root, *_BELOW[root]]] = nan
    for parent, child in _LIMB_BONES:           # parents come first, so a dropped joint drops its chain
        length = (out[child] - out[parent]).norm()
        expected = (body[child] - body[parent]).norm()
        if not bool(BONE_RATIO[0] * expected <= length <= BONE_RATIO[1] * expected):   # NaN fails too
            out[child] = nan
    return out


def hanging_limbs(joints: torch.Tensor, body: torch.Tensor) -> torch.Tensor | None:
    """``joints`` [15, 3] (mm) with each missing (NaN) limb joint filled in, for a search to
    start from: a shoulder or hip mirrored from the other one across the body's midplane (through
    the pelvis and thorax, square to the other pair's line), an elbow, wrist, knee or ankle hung
    straight down (along the thorax-to-pelvis line) from the joint above it at ``body``'s [15, 3]
    bone length. None where the pelvis, the thorax, both shoulders or both hips are missing."""
    out = joints.clone()
    seen = torch.isfinite(out).all(-1)
    if not (seen[_J["pelvis"]] and seen[_J["thorax"]]):
        return None
    down = out[_J["pelvis"]] - out[_J["thorax"]]
    down = down / down.norm().clamp(min=1e-9)
    for pair, other in ((("l_shoulder", "r_shoulder"), ("l_hip", "r_hip")), (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder"))):
        a, b = _J[pair[0]], _J[pair[1]]
        if not (seen[a] or seen[b]):
            return None
        if seen[a] and seen[b]:
            continue
        ref = out[_J[other[0]]] - out[_J[other[1]]]          # the other pair's left-to-right line
        if not bool(torch.isfinite(ref).all()):
            return None
        normal = ref - (ref @ down) * down
        normal = normal / normal.norm().clamp(min=1e-9)
        have, lack = (a, b) if seen[a] else (b, a)
        out[lack] = out[have] - 2.0 * ((out[have] - out[_J["pelvis"]]) @ normal) * normal
    for parent, child in _LIMB_BONES:
        if not bool(torch.isfinite(out[child]).all()):
            out[child] = out[parent] + down * (body[child] - body[parent]).norm()
    return out


@dataclass(frozen=True)
class InitSearches:
    """The searches of the first frame.

    Attributes:
        hpso: ``hpso(**overrides)`` -> the HPSO of every stage (overrides such as
            ``inertia_c``, the sweep's iterations); default :func:`~torchtrack.track.body_hpso`.
        descent: ``descent(steps=)`` -> the gradient refinement; default
            :class:`~torchtrack.optim.Descent`.
    """

    hpso: Callable = body_hpso
    descent: Callable = Descent


class Initialiser:
    """The first-frame searches, mixed into :class:`~torchtrack.track.Tracker` (they use its
    model, cameras, bounds, config and cost)."""

    def _trace(self, stage: str, costs: torch.Tensor, counter) -> None:
        """Record a stage of the first-frame search in :attr:`init_trace`."""
        self.init_trace.append({"stage": stage, "best_cost": float(costs.min()), "hypotheses": int(costs.numel()),
                                "evaluations": int(counter.evaluations)})

    def standing(self, location: PersonLocation) -> bool:
        """Whether the located hull is as tall as the standing body (over 3/4 of its stature):
        else the person crouches, sits, bows or leans."""
        shape = self.model.shape
        stature = shape.leg_mm + float(shape.lengths[0] + shape.lengths[17]) + ANKLE_HEIGHT_MM   # legs, torso, head
        return location.top - location.bottom > 0.75 * stature

    def start_pose(self, location: PersonLocation, heading: float | torch.Tensor = 0.0) -> torch.Tensor:
        """[31] canonical pose at the located person (pelvis height from the hull's bottom);
        [K, 31] for K headings."""
        shape = self.model.shape
        c = location.centre.to(self.dtype)
        if self.standing(location):                             # standing: feet near the hull's bottom
            z = location.bottom + shape.leg_mm + ANKLE_HEIGHT_MM - 40.0
        else:                                                   # sitting / crouching
            z = float(c[2])
        t = torch.stack([c[0], c[1], c.new_tensor(z)])
        return canonical_pose(shape, heading=heading, translation=t, dtype=self.dtype, device=self.device)

    def _window_bounds(self, centre: torch.Tensor) -> Bounds:
        """The first frame's limits: translation narrowed to ``centre`` +- the translation window."""
        lo, hi = self.bounds.lower.clone(), self.bounds.upper.clone()
        w = self.config.translation_window_mm
        idx = list(TRANSLATION_DOFS)
        lo[idx] = torch.maximum(self.bounds.lower[idx], centre - w)
        hi[idx] = torch.minimum(self.bounds.upper[idx], centre + w)
        return Bounds(lo, hi)

    def motion_direction(self, sequence, t: int, location: PersonLocation) -> torch.Tensor | None:
        """[2] unit horizontal direction the person moves in after frame ``t`` (located at
        ``location``), or None: no later frame in the recording (:meth:`Sequence.frame_after`:
        it looks past a ``--frames`` slice), less than 0.1 s ahead, the person not found there,
        or too slow (see ``TrackerConfig.auto_motion_seconds`` / ``auto_motion_speed``). The
        later frame's person is the one nearest ``location`` (within 0.9 m), as in tracking."""
        cfg = self.config
        if sequence is None or cfg.auto_motion_seconds <= 0 or not location.found:
            return None
        ahead = sequence.frame_after(t, cfg.auto_motion_seconds)
        if ahead is None or ahead[1] < 0.1:
            return None
        frame, seconds = ahead
        later = self.locate(self.observe(frame), near_person=location.centre)   # the same person, not another
        if not later.found:
            return None
        move = (later.centre - location.centre)[:2].to(self.dtype)
        if float(move.norm()) < cfg.auto_motion_speed * seconds:
            return None
        return move / move.norm()

    def facing(self, poses: torch.Tensor) -> torch.Tensor:
        """[K, 2] unit horizontal forward directions of poses [K, 31] ((left hip - right hip) x up)."""
        joints = self.model(poses.to(device=self.device, dtype=self.dtype)).joints
        lateral = joints[:, JOINT_NAMES.index("l_hip")] - joints[:, JOINT_NAMES.index("r_hip")]
        forward = torch.stack([lateral[:, 1], -lateral[:, 0]], dim=1)
        return forward / forward.norm(dim=1, keepdim=True).clamp(min=1e-9)

    def initialise(self, observation, location: PersonLocation, generator, sequence=None, t: int = 0):
        """First-frame pose and the evaluations it spent: ``(pose [31], evaluations)``.

        ``sequence`` and ``t`` (the frame's index in it) are needed by ``init='given'`` and by
        the motion cue of ``init='auto'`` (:meth:`motion_direction`).
        """
        mode = self.config.init
        if mode.startswith("keypoints:") or (mode == "given" and self.initial_pose is not None):
            if self.initial_pose is None:
                raise ValueError(f"init={mode!r}: Tracker(initial_pose=) must hold the pose fitted to the keypoints")
            return torch.as_tensor(self.initial_pose).to(device=self.device, dtype=self.dtype), 0
        if mode == "given":
            if sequence is None or sequence.initial_pose is None:
                raise ValueError("init='given' needs a sequence with an initial pose (initial_pose.txt)")
            return sequence.initial_pose.to(device=self.device, dtype=self.dtype), 0
        if mode == "auto" and getattr(observation, "keypoints", None) is not None:
            found = self.from_detections(observation, generator, near=location.points)
            if found is not None:
                return found
            self._say("init: the detections do not give the pelvis, the thorax, a shoulder and a hip; "
                      "searching from the silhouettes")
        start = self.start_pose(location)
        bounds = self._window_bounds(start[3:6])
        if mode == "canonical":
            cost = CountingCost(self.cost(observation))
            spread = _spread(self.config.init_spread_angle_rad, self.config.spread_mm, start)
            spread[2] = self.config.init_heading_std_rad
            pose, _ = self.init_searches.hpso().run(cost, start, bounds, generator, spread=spread)
            return pose, cost.evaluations
        motion = self.motion_direction(sequence, t, location)
        if motion is not None:
            self._say(f"init: the person moves towards ({float(motion[0]):+.2f}, {float(motion[1]):+.2f}) "
                      f"(world x, y); only poses facing within 120 degrees of it are kept")
        return self._auto(observation, location, bounds, generator, motion=motion)

    def _rest_joints(self) -> torch.Tensor:
        """[15, 3] the model's joints in the zero pose (its bone lengths)."""
        return self.model(torch.zeros(1, 31, dtype=self.dtype, device=self.device)).joints[0]

    def detected_joints(self, observation, near: torch.Tensor | None = None,
                        complete: bool = True, proportions: bool = True) -> torch.Tensor | None:
        """[15, 3] world mm: the observation's 2D keypoints triangulated
        (:func:`~torchtrack.cameras.triangulate.triangulate`), the head top (which the detector
        lacks) placed above the thorax along the pelvis-thorax line at the model's neck-to-head
        length. A joint counts where two views agree on it and, with ``proportions``, its limb's
        bones are of a length a body could have
        (:func:`plausible_limbs`); with ``complete``, None unless every joint counts, else NaN
        where one does not. ``near`` [M, 3]: where the person is (their hull's
        voxels): a joint is placed within 500 mm of it."""
        from torchtrack.cameras.triangulate import triangulate

        if getattr(observation, "keypoints", None) is None:
            return None
        points, _ = triangulate(self.cameras, observation.keypoints, near=near)
        zero = self._rest_joints()
        if proportions:
            points = plausible_limbs(points, zero.to(points))
        head = JOINT_NAMES.index("head_top")
        rest = [j for j in range(len(JOINT_NAMES)) if j != head]
        if complete and not bool(torch.isfinite(points[rest]).all()):
            return None
        pelvis, thorax = JOINT_NAMES.index("pelvis"), JOINT_NAMES.index("thorax")
        up = points[thorax] - points[pelvis]
        points[head] = points[thorax] + up / up.norm().clamp(min=1e-9) * (zero[head] - zero[thorax]).norm()
        return points

    def from_detections(self, observation, generator, near: torch.Tensor | None = None):
        """The first frame's pose from the detector's keypoints: the pose fitted to their
        triangulation (:meth:`detected_joints`, :func:`~torchtrack.track.start.pose_from_keypoints`;
        a limb joint it lacks hangs from the one above it, :func:`hanging_limbs`), then one search
        of a later frame around it, a polish and, where a joint was missing, the one-arm restarts
        (:func:`~torchtrack.track.refine.restart_arms`), on the whole likelihood (keypoint term
        included). ``(pose [31], evaluations)``, or None where the detections lack the pelvis,
        the thorax, both shoulders or both hips."""
        from .refine import polish, restart_arms
        from .start import pose_from_keypoints

        joints = self.detected_joints(observation, near, complete=False)
        filled = None if joints is None else hanging_limbs(joints, self._rest_joints().to(joints))
        if filled is None:
            return None
        missing = [JOINT_NAMES[j] for j in range(len(JOINT_NAMES)) if not bool(torch.isfinite(joints[j]).all())]
        joints = filled
        start = pose_from_keypoints(self.model.shape, joints.to(torch.float64).cpu()).to(device=self.device, dtype=self.dtype)
        start = self.bounds.clamp(start)
        lacking = f" (no agreeing detections of {', '.join(missing)}: hanging)" if missing else ""
        self._say(f"init: the pose fitted to the detector's keypoints, triangulated{lacking}; refining it")
        cost = CountingCost(self.cost(observation))
        bounds = self.tracking_bounds(start)
        spread = _spread(self.config.spread_angle_rad, self.config.spread_mm, start)
        pose, _ = self.optimiser.run(cost, start, bounds, generator, spread=spread)
        smooth = None
        if int(self.config.descent_steps) > 0:
            smooth = CountingCost(self.cost(observation, lookup="bilinear"))
            pose = polish(self.config, cost, smooth, pose, bounds)
            if missing and self.config.arm_restarts:     # an arm hung in for a missing joint: the presets too
                pose = restart_arms(self.config, cost, smooth, pose, self.bounds)
        return pose, cost.evaluations + (smooth.evaluations if smooth is not None else 0)

    def search_afresh(self, observation, generator):
        """A later frame's pose found by the automatic start's search (``init="auto"``, whatever
        ``config.init``; for a lost track): ``(pose [31], evaluations)``, ``(None, 0)`` where
        nobody is found. With the detector's keypoints in ``observation``, the pose fitted to
        their triangulation (:meth:`from_detections`) where they give every joint."""
        if getattr(observation, "keypoints", None) is not None:
            found = self.from_detections(observation, generator)
            if found is not None:
                return found
        location = self.locate(observation)
        if not location.found:
            return None, 0
        start = self.start_pose(location)
        return self._auto(observation, location, self._window_bounds(start[3:6]), generator)

    def _auto(self, observation, location, bounds, generator, motion=None):
        """Self-initialisation: headings, front/back flips, arm hypotheses, refinement.

        1. ``auto_headings`` canonical starts evenly spaced in heading at the located centre,
           each also with its legs set to every :data:`LEG_PRESETS` of ``auto_legs`` (mid-stride
           either way, the pelvis lowered to match: HPSO's first, position step cannot lower a
           pelvis held up by straight legs), searched by HPSO with ``auto_sweep_iterations``
           iterations a step, all at once (:meth:`HPSO.run_many`), with the two-way silhouette
           term (weight ``auto_bidirectional_weight``) and a wide shoulder spread. Where the
           hull is lower than 3/4 of the standing body (:meth:`standing`), every start is also
           bent forward at the hips by each of ``auto_bends`` (:func:`~torchtrack.body.pose.with_bend`).
        2. The ``auto_keep`` best and, with ``auto_flip``, their front/back kinematic flips
           (:func:`~torchtrack.body.fit.flip_facing`): the cone model's silhouettes barely tell
           front from back, so each surviving hypothesis is also tried facing the other way;
           each descended ``auto_descent_steps`` gradient steps on the smooth likelihood
           (:class:`~torchtrack.optim.Descent`; with 0 steps, ``auto_refinements`` HPSO passes).
        3. The two best, with their arms reset to every :data:`ARM_PRESETS` of ``auto_arms``
           (bent, guard, sideways, up): an HPSO pass from each, so that an arm far from the body
           (raised, bent in front) is reached from a start near it; then every left arm found
           for a candidate with every right arm found for it (one cost call); the two best of
           those go on.
        4. The two finalists and their flips, each also with its clavicles at rest (searches
           leave these weakly seen DOFs in shallow wrong minima: on the golden frame a left
           arm 37 mm off that descent did not leave), descended again (with 0 steps: one HPSO
           pass around the finalists, no flips). The lowest exact cost wins: the cone model's
           front and back differ in cost by 0.01-0.02 only at the bottom of their basins.
        Every pass runs its hypotheses' swarms in the same cost calls. With ``motion`` ([2], see
        :meth:`motion_direction`), every choice above (kept, two best, winner) is made among the
        hypotheses facing within 120 degrees of it, when there are any, and the flips facing
        against it are not refined.
        """
        cfg = self.config
        cost = CountingCost(self.cost(observation, bidirectional_weight=cfg.auto_bidirectional_weight))
        smooth = None
        if int(cfg.auto_descent_steps):
            smooth = CountingCost(self.cost(observation, bidirectional_weight=cfg.auto_bidirectional_weight,
                                            lookup="bilinear"))
        restarts = max(int(cfg.auto_restarts), 1)
        best_pose, best_cost = None, math.inf
        for r in range(restarts):
            if restarts > 1:
                self._say(f"init: search {r + 1} of {restarts}")
            pose, pose_cost = self._auto_search(cost, smooth, location, bounds, generator, motion,
                                                heading_offset=r / restarts)
            if restarts > 1:   # each run's result, so that what a restart gained can be read off
                self.init_trace.append({"stage": f"search {r + 1} of {restarts}", "best_cost": pose_cost,
                                        "hypotheses": 1, "evaluations": int(cost.evaluations),
                                        "pose": [float(v) for v in pose]})
            if pose_cost < best_cost:
                best_pose, best_cost = pose, pose_cost
        return best_pose, cost.evaluations + (smooth.evaluations if smooth is not None else 0)

    def _auto_search(self, cost, smooth, location, bounds, generator, motion, heading_offset: float = 0.0):
        """One run of :meth:`_auto`'s stages: ``(pose [31], its cost)``. ``cost`` is the exact
        likelihood, ``smooth`` its bilinear form for descent (None: no descent);
        ``heading_offset``: the headings are turned by this share of their spacing."""
        from torchtrack.body.fit import flip_facing
        from torchtrack.body.pose import ARM_DOFS, CLAVICLE_DOFS, with_arms, with_bend, with_legs

        cfg = self.config
        k = max(int(cfg.auto_headings), 1)
        spread = _spread(cfg.init_spread_angle_rad, cfg.spread_mm, location.centre)
        spread[2] = math.pi / k
        spread[[16, 17, 18, 22, 23, 24]] = cfg.auto_arm_spread_rad
        hpso = self.init_searches.hpso()

        def ranked(poses, costs):   # costs, with the hypotheses facing against the motion last
            if motion is None:
                return costs
            against = (self.facing(poses) @ motion.to(poses)) < -0.5
            return costs if bool(against.all()) else torch.where(against, math.inf, costs)

        def keep_better(poses, costs, found, found_costs):
            better = found_costs < costs
            return torch.where(better[:, None], found, poses), torch.where(better, found_costs, costs)

        def improve(poses, costs, spread):   # one HPSO pass from each; keep what got better
            return keep_better(poses, costs, *hpso.run_many(cost, poses, bounds, generator, spread=spread))

        def with_flips(poses, costs):   # and their front/back flips, except those facing against the motion
            flipped = bounds.clamp(flip_facing(self.model, poses))
            poses, costs = torch.cat([poses, flipped]), torch.cat([costs, cost(flipped)])
            keep = torch.isfinite(ranked(poses, costs))
            return poses[keep], costs[keep]

        steps = int(cfg.auto_descent_steps)
        descent = self.init_searches.descent(steps=steps) if steps else None

        def descend(poses, costs):   # gradient steps on the smooth cost; keep what got better (exact cost)
            found, _ = descent.run(smooth, poses, bounds)
            return keep_better(poses, costs, found, cost(found))

        headings = torch.tensor([2 * math.pi * (h + heading_offset) / k - math.pi for h in range(k)],
                                dtype=self.dtype, device=self.device)
        starts = self.start_pose(location, heading=headings)                  # [K, 31]
        starts = torch.cat([starts] + [with_legs(starts, leg, self.model.shape) for leg in cfg.auto_legs])
        bends = () if self.standing(location) else tuple(cfg.auto_bends)
        starts = torch.cat([starts] + [with_bend(starts, angle) for angle in bends])
        sweep = self.init_searches.hpso(inertia_c=float(cfg.auto_sweep_iterations))
        self._say(f"init: searching {starts.shape[0]} starting poses ({k} headings x {1 + len(cfg.auto_legs)} leg starts"
                  + (f" x {1 + len(bends)} bends ({', '.join(f'{a:g}' for a in (0.0,) + bends)} rad): "
                     f"the hull is lower than a standing body)" if bends else ")"))
        poses, costs = sweep.run_many(cost, bounds.clamp(starts), bounds, generator, spread=spread)
        self._trace("heading and leg sweep", costs, cost)
        keep = ranked(poses, costs).argsort()[:max(int(cfg.auto_keep), 1)]
        poses, costs = poses[keep], costs[keep]
        if cfg.auto_flip:
            poses, costs = with_flips(poses, costs)
        refine = _spread(cfg.spread_angle_rad, cfg.spread_mm, poses)
        if steps:
            poses, costs = descend(poses, costs)
        else:
            for _ in range(cfg.auto_refinements):
                poses, costs = improve(poses, costs, refine)
        if cfg.auto_arms:
            self._trace("kept hypotheses and their flips, refined", costs, cost)
            self._say(f"init: trying {len(cfg.auto_arms)} arm starts on the 2 best of {poses.shape[0]} hypotheses")
            top = ranked(poses, costs).argsort()[:2]
            poses, costs = poses[top], costs[top]
            armed = torch.cat([with_arms(poses, a) for a in cfg.auto_arms])
            arm_spread = refine.clone()
            arm_spread[[16, 17, 18, 19, 22, 23, 24, 25]] = cfg.init_spread_angle_rad
            found, _ = hpso.run_many(cost, bounds.clamp(armed), bounds, generator, spread=arm_spread)
            # every left arm with every right arm of the same candidate: [A, 2, 31] -> [A * A * 2, 31]
            variants = torch.cat([poses, found]).reshape(len(cfg.auto_arms) + 1, poses.shape[0], -1)
            right = list(ARM_DOFS[len(ARM_DOFS) // 2:])                       # the right arm's DOFs
            mixed = variants[:, None].repeat(1, variants.shape[0], 1, 1)
            mixed[..., right] = variants[None, :, :, right]
            poses = mixed.reshape(-1, poses.shape[-1])
            costs = cost(poses)
            top = ranked(poses, costs).argsort()[:2]
            poses, costs = poses[top], costs[top]
            if not steps:
                poses, costs = improve(poses, costs, refine)
        if steps:   # the finalists and their flips, each descended to the bottom of its basin
            self._trace("arm starts", costs, cost)
            self._say("init: refining the finalists and their front/back flips")
            if cfg.auto_flip:
                poses, costs = with_flips(poses, costs)
            clavicles = list(CLAVICLE_DOFS)      # and each with its clavicles at rest
            rest = poses.clone()
            rest[:, clavicles] = canonical_pose(dtype=poses.dtype, device=poses.device)[clavicles]
            rest = bounds.clamp(rest)
            poses, costs = descend(torch.cat([poses, rest]), torch.cat([costs, cost(rest)]))
        order = ranked(poses, costs)
        best = int(order.argmin())
        self._trace("finalists refined", costs, cost)
        return poses[best], float(order[best])
