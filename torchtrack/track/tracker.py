"""`Tracker`: follows one person through a sequence, frame by frame.

Per frame: observation (edge map and foreground, once) -> cost on particles -> search around
the previous best pose -> estimate. The first frame initialises itself (``init="auto"``), from
the canonical pose at the person's 3D centre (``init="canonical"``, the paper's plain start), or
from the sequence's initial pose (``init="given"``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import torch

from torchtrack.body import BodyModel, default_limits, default_std
from torchtrack.body.dofs import NUM_DOFS, TRANSLATION_DOFS
from torchtrack.cameras import Cameras
from torchtrack.eval.metrics import joint_error
from torchtrack.likelihood import LikelihoodSettings, PoseCost
from torchtrack.optim import Bounds
from torchtrack.optim.base import check_finite_start

from torchtrack.observe.settings import ObserveSettings

from .backtrack import BacktrackSettings, backtrack, joint_gap_mm
from .costs import CountingCost, MotionPrior, pose_spread_of as _spread
from .detect import first_person, tracked_keypoints
from .init import Initialiser, InitSearches
from .observer import Observer
from .locate import PersonLocation, locate_person
from .recovery import Recovery, RecoverySettings, frame_seconds
from .refine import polish, restart_arms
from .results import FrameResult

INIT_MODES = ("auto", "canonical", "given")


#: The tracker's likelihood and observation options (YAML sections ``likelihood`` / ``observe``).
LikelihoodConfig = LikelihoodSettings
ObserveConfig = ObserveSettings


@dataclass(frozen=True)
class TrackerConfig:
    """How the tracker searches and initialises.

    Attributes:
        init: ``auto`` | ``canonical`` | ``given`` | ``keypoints:FILE`` (the pose fitted to another
            tool's 3D keypoints of the first frame; see :func:`torchtrack.track.start.pose_from_keypoints`).
        seed: base seed; frame t uses its own generator seeded from (seed, t), so that a resumed
            run gives identical results.
        spread_angle_rad, spread_mm: std of the Gaussian around the previous best pose from
            which each frame's particles are drawn (the paper's covariance 0.01 in rad and m).
        init_spread_angle_rad: limb-angle std of the first frame's search (``canonical``/``auto``).
        init_heading_std_rad: heading std of ``canonical`` (whole circle: heading unknown).
        auto_headings: heading hypotheses of ``auto`` (evenly spaced).
        auto_arm_spread_rad: shoulder-angle std of ``auto`` (reaches an arm above the head).
        auto_bidirectional_weight: weight of the two-way silhouette term during ``auto`` (3, as in
            tracking: with a weaker term a wrong arm that leaves the hand uncovered can cost less than
            the right one).
        auto_keep: heading hypotheses kept after the first search.
        auto_flip: also try each kept hypothesis's front/back kinematic flip.
        auto_arms: names of :data:`~torchtrack.body.pose.ARM_PRESETS` tried as arm starts for
            the two best candidates (besides their arms as found); empty: none.
        auto_legs: names of :data:`~torchtrack.body.pose.LEG_PRESETS` tried as leg starts of every
            heading (besides straight legs); empty: none. The crouch found a crouched fighting
            stance (rendered spin-kick, frame 0: 415 -> 60 mm) that the strides did not.
        auto_bends: forward bends (rad) of the pelvis, the legs kept in place, added to every start
            of ``auto``'s sweep where the hull is lower than 3/4 of the standing body (a crouch,
            a bow, a kick's lean; on the wider benchmark 4 of its 75 start frames). The tuning
            motions' low frames lean 48 degrees (a dance's bow) and 81 (the side kick), which
            upright starts do not reach; 0.7 and 1.3 rad lie near them. (): no bent starts.
        auto_sweep_iterations: PSO iterations a hierarchy step in the heading sweep (its inertia
            schedule's C; 30: half the paper's 60).
        auto_refinements: HPSO passes around every kept candidate and flip (only where
            ``auto_descent_steps`` is 0).
        auto_descent_steps: gradient steps (:class:`~torchtrack.optim.Descent`, projected Adam on
            the same likelihood with ``lookup="bilinear"``, its smooth mode) that replace those
            passes, and that polish the two finalists and their front/back flips before the
            winner is chosen; 0: HPSO passes only. HPSO passes stop short of the bottom of a basin,
            and front and back differ in cost only there.
        auto_restarts: independent runs of the whole ``auto`` search, each with its headings turned
            by a further share of their spacing (2: the second run's headings lie halfway between
            the first's; 3: thirds) and its own random draws; the cheapest result wins. On the
            wider benchmark's 75 start frames (15 motions, 5 frames each) 3 runs start 69 within
            60 mm and 2 runs 66, at 1.5 times the time of 2.
        auto_motion_seconds, auto_motion_speed: the direction-of-motion cue of ``auto``. The
            cone model's silhouettes barely tell front from back, but a person who covers ground
            walks forward: where the sequence has a frame ``auto_motion_seconds`` later (or at
            least 0.1 s later), and the located centre moved horizontally at
            ``auto_motion_speed`` mm/s or more by then, hypotheses facing more than 120 degrees
            away from that motion are dropped (when any other is left). 0.5 s and 500 mm/s: on
            the 15 motions of the wider benchmark the pelvis covers 500 mm/s or more over half a
            second in 71 % of the frames, never against the facing (over a quarter second at 500
            mm/s a dance steps backwards twice); a slow walk (0.7-0.8 m/s) is caught, and over
            half a second the located centre's jitter counts half as much. 0 seconds: no cue.
        translation_window_mm: half-width of the translation bounds around the located centre
            on the first frame.
        track_window_std: on every later frame each DOF is searched within the previous
            frame's value +- this many motion standard deviations (the per-DOF std the filters
            diffuse with: the sequence's ``pose_std``, else :func:`default_std`), within the
            anatomical limits; the same for every optimiser. PSO's inertia starts at w = 2, so a
            swarm first flies out to its bounds: with the whole room as bounds it lands where
            the body leaves the images, and with every angle free by the same amount the weakly
            seen DOFs (clavicles, pelvis tilt) wander off. 6 std is far above the motion between
            frames at 30-60 Hz (e.g. 0.6 rad for a limb, 180 mm for the root).
        track_window_mm, track_window_rad: caps of those half-widths for translations and angles.
        lost_min_pixels, lost_min_views: a frame with fewer usable views than ``lost_min_views``
            is marked lost (last pose kept); the person is re-found when back. A view is usable
            where its foreground has at least ``lost_min_pixels`` pixels, covers at most
            ``lost_max_foreground`` of the image (a black, blank or overexposed frame is all
            "foreground" against the background model) and its edge map is not empty.
        person_near: (x, y, z) world mm: whom to track where several people are in view: the
            person whose visual hull lies nearest this point (None: the hull of all foreground,
            one person). Recordings default to the rig's scene centre.
        person: with ``person_near``, which person to start on: 0 the nearest to that point, N the
            N-th nearest (people within 2.5 m of it); later frames follow that person.
        locate_misses: views a voxel of the person's hull may miss the foreground in (1 tolerates
            one view's gaps, as in a foreground estimated without plates).
        motion_prior: weight of a smooth-motion term added to every later frame's cost: the
            mean over DOFs of ``((pose - previous) / motion_std)^2`` times this weight
            (:class:`MotionPrior`). 0: the likelihood alone, as in the paper.
        predict: each later frame's search is centred on the previous pose plus this share of
            its last change (``previous + predict * (previous - the pose before)``: a damped
            constant-velocity prediction, within the anatomical limits); the motion term, the
            search window and the swarm are centred there too. 0: the previous pose, as in the
            paper.
        descent_steps: gradient steps that polish every later frame's estimate after its search
            (:class:`~torchtrack.optim.Descent`, projected Adam on the same likelihood with
            ``lookup="bilinear"``, plus the motion term, within the frame's search window); the
            polished pose is kept where its exact cost is lower. HPSO stops 0.05-0.2 above the
            bottom of its basin, and a search over one DOF group at a time misses a root
            translated by 50-100 mm with the limbs bent to match (the benchmark's hops and jumps).
            200 steps at ``descent_lr`` 0.02 were chosen on the wider benchmark's tuning motions
            (HPSO, the given start: 58.7 mm without, 38.1 / 32.5 / 28.6 mm with 50 / 100 / 200
            steps, 27.4 with 400 at 0.01), about 0.4 s a frame on one CPU thread at 640x480
            without ``descent_patience``. 0: the search's estimate as it is (the paper's tracker).
        descent_lr: the polish's first step size (rad, and 100 mm for the translation, a step;
            it decays to a tenth along a half cosine).
        descent_patience: the polish stops early once its cost fell by less than 1e-4 over
            this many steps (0: always ``descent_steps``). 25 takes a third of the polish's time
            on the demo (0.25 against 0.70 s a frame at 320x240); on the tune split, seeds 0 / 1
            / 2, it gives 28.6 / 29.1 / 40.6 mm against 28.6 / 27.9 / 29.2 with all 200 steps
            (seed 2: one sequence lost, the others within 1-6 mm).
        arm_restarts: names of :data:`~torchtrack.body.pose.ARM_PRESETS`: on every later frame,
            after the polish, each arm in turn is also set to each of them (the rest of the
            polished pose kept), all descended ``arm_restart_steps`` steps at once within the
            anatomical limits; the cheapest is polished fully and replaces the estimate where its
            exact cost is lower. An arm that has slid into another basin over a few frames (its
            cost rising with the error only slowly, so the failed-search check does not fire)
            is not brought back by a local search. Empty: none; with ``descent_steps`` 0 neither
            the polish nor these run.
        arm_restart_steps: the gradient steps of each arm hypothesis before the cheapest is chosen.
        recovery: failed-search detection and re-search (:mod:`torchtrack.track.recovery`).
        backtrack: where a restart or re-search moved a joint far, the frames before tracked
            again backwards from it (:mod:`torchtrack.track.backtrack`).
        pose_limits: ``anatomical`` (search within :func:`default_limits`) or ``sequence`` (within
            the sequence's ``pose_limits``; ``python -m torchtrack.run`` passes them as ``limits``).
    """

    init: str = "auto"
    seed: int = 0
    spread_angle_rad: float = 0.1
    spread_mm: float = 100.0
    init_spread_angle_rad: float = 0.5
    init_heading_std_rad: float = math.pi
    auto_headings: int = 8
    auto_arm_spread_rad: float = 1.5
    auto_bidirectional_weight: float = 3.0
    auto_keep: int = 3
    auto_flip: bool = True
    auto_arms: tuple[str, ...] = ("bent", "guard", "side", "up")
    auto_legs: tuple[str, ...] = ("stride_left", "stride_right", "crouch")
    auto_bends: tuple[float, ...] = (0.7, 1.3)
    auto_sweep_iterations: int = 30
    auto_refinements: int = 2
    auto_descent_steps: int = 200
    auto_restarts: int = 3
    auto_motion_seconds: float = 0.5
    auto_motion_speed: float = 500.0
    translation_window_mm: float = 500.0
    track_window_std: float = 6.0
    track_window_mm: float = 300.0
    track_window_rad: float = 0.6
    lost_min_pixels: int = 200
    lost_min_views: int = 2
    lost_max_foreground: float = 0.8
    person_near: tuple[float, float, float] | None = None
    person: int = 0
    locate_misses: int = 0
    motion_prior: float = 0.0
    predict: float = 0.0
    descent_steps: int = 200
    descent_lr: float = 0.02
    descent_patience: int = 25
    arm_restarts: tuple[str, ...] = ("down", "bent", "guard", "side", "up")
    arm_restart_steps: int = 30
    recovery: RecoverySettings = RecoverySettings()
    backtrack: BacktrackSettings = BacktrackSettings()
    pose_limits: str = "anatomical"

    def __post_init__(self):
        from torchtrack.body.pose import ARM_PRESETS, LEG_PRESETS
        if not 0.0 <= self.predict <= 2.0:
            raise ValueError(f"tracker.predict: expected a share of the last change in [0, 2], got {self.predict}")
        if not 0 < self.lost_max_foreground <= 1:
            raise ValueError(f"lost_max_foreground: expected a share of the image in (0, 1], got {self.lost_max_foreground}")
        if self.pose_limits not in ("anatomical", "sequence"):
            raise ValueError(f"pose_limits must be 'anatomical' or 'sequence', got {self.pose_limits!r}")
        if self.init not in INIT_MODES and not self.init.startswith("keypoints:"):
            raise ValueError(f"init must be one of {list(INIT_MODES)} or keypoints:FILE, got {self.init!r}")
        if not (self.auto_motion_seconds >= 0 and self.auto_motion_speed >= 0):
            raise ValueError(f"auto_motion_seconds, auto_motion_speed: expected >= 0, got "
                             f"{self.auto_motion_seconds}, {self.auto_motion_speed}")
        if not all(abs(float(a)) <= math.pi / 2 for a in self.auto_bends):   # NaN fails too
            raise ValueError(f"auto_bends: expected angles within +-pi/2 rad, got {tuple(self.auto_bends)}")
        if int(self.auto_descent_steps) < 0:
            raise ValueError(f"auto_descent_steps: expected >= 0, got {self.auto_descent_steps}")
        if int(self.descent_steps) < 0 or not self.descent_lr > 0 or int(self.descent_patience) < 0:
            raise ValueError(f"descent_steps, descent_lr, descent_patience: expected >= 0, > 0 and >= 0, got "
                             f"{self.descent_steps}, {self.descent_lr}, {self.descent_patience}")
        if int(self.auto_restarts) < 1:
            raise ValueError(f"auto_restarts: expected >= 1, got {self.auto_restarts}")
        if int(self.auto_sweep_iterations) < 1:
            raise ValueError(f"auto_sweep_iterations: expected >= 1, got {self.auto_sweep_iterations}")
        if int(self.arm_restart_steps) < 1:
            raise ValueError(f"arm_restart_steps: expected >= 1, got {self.arm_restart_steps}")
        for name, chosen, known in (("auto_arms", self.auto_arms, ARM_PRESETS), ("auto_legs", self.auto_legs, LEG_PRESETS),
                                    ("arm_restarts", self.arm_restarts, ARM_PRESETS)):
            unknown = [a for a in chosen if a not in known]
            if unknown:
                raise ValueError(f"{name}: unknown presets {unknown}; expected names of {sorted(known)}")


def usable_views(observation, config: TrackerConfig) -> torch.Tensor:
    """[V] bool: the views of ``observation`` with usable foreground (see
    ``TrackerConfig.lost_min_pixels``)."""
    fg = (observation.foreground > 0.5).flatten(1).sum(1)
    area = observation.foreground[0].numel()
    edges = observation.edges.flatten(1).amax(1) > 0
    return (fg >= config.lost_min_pixels) & (fg <= config.lost_max_foreground * area) & edges


class Tracker(Initialiser):
    """Tracks one person with any optimiser of :mod:`torchtrack.optim`.

    Args:
        model: the subject's body model (its device and dtype are the run's).
        cameras: the sequence's cameras.
        optimiser: e.g. :func:`~torchtrack.track.make_optimiser` ``("hpso")``.
        config: :class:`TrackerConfig`.
        likelihood: :class:`~torchtrack.likelihood.LikelihoodSettings`.
        observe_config: :class:`~torchtrack.observe.ObserveSettings`.
        limits: ([31] lower, [31] upper) search limits; default the model's anatomical limits.
        motion_std: [31] per-DOF std of the motion between frames (rad, mm), which sizes each
            frame's search window (``TrackerConfig.track_window_std``); default
            :func:`~torchtrack.body.default_std`. Pass the sequence's ``pose_std`` where it has one.
        observations: an :class:`~torchtrack.observe.ObservationStore` (or a root folder for
            :meth:`~torchtrack.observe.ObservationStore.for_sequence`) that :meth:`track` reads a
            frame's observation from, and writes it to when absent; the background model is then
            fitted only if some frame has to be computed. None: every frame is observed afresh.
        initial_pose: [31] the first frame's pose for ``init='given'`` / ``keypoints:``.
        init_searches: the first frame's searches (:class:`~torchtrack.track.init.InitSearches`).
    """

    def __init__(self, model: BodyModel, cameras: Cameras, optimiser, *,
                 config: TrackerConfig = TrackerConfig(), likelihood: LikelihoodSettings = LikelihoodSettings(),
                 observe_config: ObserveSettings = ObserveSettings(), limits=None, motion_std=None,
                 observations=None, initial_pose=None, init_searches: InitSearches = InitSearches()):
        self.model = model
        self.init_searches = init_searches
        #: [31] the first frame's pose for ``init='given'`` / ``keypoints:`` (None: the sequence's).
        self.initial_pose = initial_pose
        self.dtype, self.device = model.dtype, model.device
        self.cameras = cameras.to(device=self.device, dtype=self.dtype)
        if getattr(optimiser, "noise_std", 0) is None:      # a bare PF() / APF(): the body's spread
            from dataclasses import replace as _replace

            from .optimisers import body_spread
            optimiser = _replace(optimiser, noise_std=body_spread())
        self.optimiser = optimiser
        self.config = config
        self.likelihood = likelihood
        lo, hi = default_limits(self.dtype, self.device) if limits is None else limits
        self.bounds = Bounds(torch.as_tensor(lo, dtype=self.dtype, device=self.device),
                             torch.as_tensor(hi, dtype=self.dtype, device=self.device))
        std = default_std(self.dtype, self.device) if motion_std is None else motion_std
        std = torch.as_tensor(std, dtype=self.dtype, device=self.device)
        if std.shape != (NUM_DOFS,) or not bool((std > 0).all()):
            raise ValueError(f"expected motion_std [{NUM_DOFS}] > 0, got {tuple(std.shape)}")
        cap = torch.full_like(std, float(config.track_window_rad))
        cap[list(TRANSLATION_DOFS)] = float(config.track_window_mm)
        #: [31] per-DOF motion std between frames (rad, mm).
        self.motion_std = std
        #: [31] half-width of every later frame's search window around the previous pose.
        self.track_window = torch.minimum(std * float(config.track_window_std), cap)
        #: the observation stage (:class:`~torchtrack.track.observer.Observer`): background model
        #: and observation store; its lazy background fit calls :meth:`fit_background`
        self.observer = Observer(observe_config, self.device, self.dtype, observations,
                                 fit=lambda sequence: self.fit_background(sequence), cameras=self.cameras)
        self._last_centre = None     # [3] pelvis of the last pose found, where the person is looked for
        self._verbose = False        # progress lines on stderr (track(progress=True))
        #: the first-frame search's stages: dicts of stage, best_cost, hypotheses, evaluations
        self.init_trace: list[dict] = []
        #: failed-search detection and re-search (None where ``config.recovery.enabled`` is off)
        self.recovery = Recovery(config.recovery) if config.recovery.enabled else None
        self.detector = None         # the 2D keypoint detector (with_keypoints makes it)

    # ------------------------------------------------------------------ helpers
    def generator(self, t: int) -> torch.Generator:
        """The frame's own generator, seeded from (seed, t)."""
        g = torch.Generator(device=self.device)
        g.manual_seed((int(self.config.seed) * 1_000_003 + int(t)) % (2 ** 63))
        return g

    def cost(self, observation, **overrides) -> PoseCost:
        """The likelihood of ``observation`` with :attr:`likelihood`'s settings (``overrides``:
        :class:`~torchtrack.likelihood.PoseCost` keyword options)."""
        return PoseCost(self.model, self.cameras, observation, settings=self.likelihood, **overrides)

    # ------------------------------------------------------------------ observation stage
    @property
    def background(self):
        """The fitted background model (:attr:`Observer.background`)."""
        return self.observer.background

    @background.setter
    def background(self, model) -> None:
        self.observer.background = model

    @property
    def observe_config(self) -> ObserveSettings:
        """The observation settings (:attr:`Observer.settings`)."""
        return self.observer.settings

    @observe_config.setter
    def observe_config(self, settings: ObserveSettings) -> None:
        self.observer.settings = settings

    @property
    def observations(self):
        """The observation store, or its root folder, or None (:attr:`Observer.observations`)."""
        return self.observer.observations

    def fit_background(self, sequence) -> None:
        """Fit the background model of ``sequence`` (:meth:`Observer.fit_background`)."""
        self.observer.fit_background(sequence)

    def observe(self, frame):
        """The observation of ``frame`` (:meth:`Observer.observe`)."""
        return self.observer.observe(frame)

    def _store(self, sequence):
        return self.observer.store_for(sequence)

    def _observation(self, sequence, t: int, store):
        return self.observer.observation(sequence, t, store, compute=self.observe)

    def observation(self, sequence, t: int):
        """Frame ``t``'s observation of ``sequence``: read from :attr:`observations` where it is
        there, else computed (and stored); the background model is fitted when first needed."""
        return self._observation(sequence, t, self._store(sequence))

    def store_observations(self, sequence, frames=None) -> int:
        """Compute the observations of ``frames`` (indices of ``sequence``, default all) that
        :attr:`observations` lacks and write them there; returns how many were computed."""
        store = self._store(sequence)
        if store is None:
            raise ValueError("store_observations: this tracker has no observation store "
                             "(Tracker(..., observations=ObservationStore or folder))")
        frames = list(range(len(sequence))) if frames is None else list(frames)
        todo = [t for t in frames if sequence.frame_numbers[t] not in store]
        for t in todo:
            self._observation(sequence, t, store)
        return len(todo)

    def _say(self, line: str) -> None:
        if self._verbose:
            import sys
            print(line, file=sys.stderr, flush=True)

    def locate(self, observation, near_person=None, rank: int | None = None) -> PersonLocation:
        """The person's :class:`PersonLocation` in ``observation``: the chosen person (``person_near``,
        ``person``) on the first frame, then the one nearest where the tracked person was; with
        ``near_person`` ([3] world mm), the one nearest that point, as for a person tracked there;
        with ``rank``, the rank-th nearest hull part instead (0: the nearest)."""
        near, chosen = self.config.person_near, int(self.config.person)
        last = self._last_centre if near_person is None else near_person
        if last is not None:
            near, chosen = last, 0     # the person already tracked: the one nearest where they were
        if near is not None:
            near = torch.as_tensor(near, dtype=self.cameras.dtype, device=self.device)
        # the first search for a chosen person (near the scene centre or a given point) looks 2.5 m
        # around it, whoever is nearest; a person already tracked is looked for 0.9 m around them
        extent = 1200.0 if near is None else (900.0 if last is not None else 2500.0)
        return locate_person(observation.foreground, self.cameras, min_pixels=self.config.lost_min_pixels,
                             min_views=self.config.lost_min_views, misses=self.config.locate_misses,
                             near=near, half_extent_mm=extent, rank=chosen if rank is None else rank)

    def with_keypoints(self, observation, sequence, t: int, previous_pose: torch.Tensor):
        """``observation`` with the person's 2D keypoints (:func:`~torchtrack.track.detect.tracked_keypoints`)."""
        return tracked_keypoints(self, observation, sequence, t, previous_pose)

    def tracking_bounds(self, previous_pose: torch.Tensor) -> Bounds:
        """A later frame's limits: ``previous_pose +- track_window`` within the anatomical limits."""
        check_finite_start(previous_pose, "mean")       # a NaN start is an error, not NaN bounds
        lo = torch.maximum(self.bounds.lower, previous_pose - self.track_window)
        hi = torch.minimum(self.bounds.upper, previous_pose + self.track_window)
        return Bounds(torch.minimum(lo, hi), torch.maximum(lo, hi))

    # ------------------------------------------------------------------ tracking
    def predicted(self, previous_pose: torch.Tensor, before_pose: torch.Tensor | None) -> torch.Tensor:
        """[31] where a later frame's search is centred: ``previous_pose``, or with
        ``config.predict`` > 0 and a ``before_pose`` [31] (the accepted pose before it) the damped
        constant-velocity prediction, clamped to the anatomical limits."""
        if self.config.predict <= 0 or before_pose is None:
            return previous_pose
        step = previous_pose - before_pose.to(previous_pose)
        return self.bounds.clamp(previous_pose + self.config.predict * step)

    def track_frame(self, frame, previous_pose, previous_state, t: int, sequence=None, observation=None,
                    before_pose=None, backward: bool = False):
        """Track one frame. Returns ``(FrameResult, state)`` (state for filters, or None).

        ``observation``: the frame's observation if already computed (``frame`` is then not read).
        ``before_pose``: the accepted pose before ``previous_pose`` (for ``config.predict``).
        ``backward``: a frame tracked again from the one after it (:mod:`.backtrack`): its search
        and polish only, no one-arm restarts and no failed-search check."""
        t0 = time.perf_counter()
        if observation is None:
            observation = self.observe(frame)
        observe_seconds = time.perf_counter() - t0
        generator = self.generator(t)
        location = None
        if previous_pose is not None:
            observation = self.with_keypoints(observation, sequence, t, previous_pose=previous_pose)
        else:
            observation, location = first_person(self, observation, sequence, t)   # whom to track
        lost = int(usable_views(observation, self.config).sum()) < self.config.lost_min_views
        evaluations = 0
        researches, suspect, moved, fresh = 0, False, 0.0, False
        state = previous_state
        likelihood = None            # the frame's PoseCost, built once for the search and the result
        if lost:
            pose = previous_pose if previous_pose is not None else None
            state = None
        elif previous_pose is None:
            if not location.found:
                lost, pose = True, None
            else:
                self._say(f"init ({self.config.init}): the person found at "
                          f"{[round(float(v)) for v in location.centre]} mm, {location.top - location.bottom:.0f} mm tall")
                t_init = time.perf_counter()
                pose, evaluations = self.initialise(observation, location, generator, sequence, t)
                self._say(f"init: done in {time.perf_counter() - t_init:.1f} s, {evaluations} evaluations")
                state = None
        else:
            centre = self.predicted(previous_pose, before_pose)
            cost = likelihood = self.cost(observation)
            if self.config.motion_prior > 0:
                cost = MotionPrior(cost, centre, self.motion_std, self.config.motion_prior)
            cost = CountingCost(cost)
            spread = _spread(self.config.spread_angle_rad, self.config.spread_mm, centre)
            bounds = self.tracking_bounds(centre)
            pose, state = self.optimiser.run(cost, centre, bounds, generator,
                                             spread=spread, previous=previous_state)
            smooth = None
            if int(self.config.descent_steps) > 0:
                smooth = self.cost(observation, lookup="bilinear")
                if self.config.motion_prior > 0:
                    smooth = MotionPrior(smooth, centre, self.motion_std, self.config.motion_prior)
                smooth = CountingCost(smooth)
                pose = polish(self.config, cost, smooth, pose, bounds)
            searched = pose
            if smooth is not None and self.config.arm_restarts and not backward:
                pose = restart_arms(self.config, cost, smooth, pose, self.bounds)
            if self.recovery is not None and not backward:   # a failed search is searched again (recovery.py)
                before, starts = pose, self.recovery.restarted
                pose, state, researches, suspect = self.recovery.search(
                    self, cost, pose, state, previous_pose, previous_state, generator, t,
                    frame_seconds(sequence, t), observation=observation)
                fresh = self.recovery.restarted > starts        # a lost track searched afresh
                if smooth is not None and pose is not before:
                    pose = polish(self.config, cost, smooth, pose, self.bounds)
            if pose is not searched:
                moved = joint_gap_mm(*self.model(torch.stack([pose, searched])).joints)
            evaluations = cost.evaluations + (smooth.evaluations if smooth is not None else 0)
        if pose is None:   # never seen yet: nothing to report but NaNs
            nan = torch.full((NUM_DOFS,), math.nan, dtype=self.dtype, device=self.device)
            return FrameResult(t, nan, torch.full((15, 3), math.nan, dtype=self.dtype, device=self.device),
                               math.nan, math.nan, math.nan, math.nan, time.perf_counter() - t0, 0, True,
                               observe_seconds=observe_seconds), None
        terms = (likelihood if likelihood is not None else self.cost(observation)).terms(pose[None])
        joints = self.model(pose[None]).joints[0]
        result = FrameResult(t, pose.detach(), joints.detach(), float(terms.total[0]), float(terms.edge[0]),
                             float(terms.silhouette[0]), float(terms.overlap[0]),
                             time.perf_counter() - t0, evaluations, lost, observe_seconds=observe_seconds,
                             researches=researches, suspect=suspect, moved_mm=moved, restarted=fresh)
        if self.recovery is not None and not backward:
            self.recovery.accept(t, frame_seconds(sequence, t), result.pose, result.joints,
                                 result.cost, suspect or lost, fresh=fresh)
        return result, state

    def _replay_recovery(self, sequence, written) -> None:
        """Start the failed-search check afresh, with the frames a resumed run already wrote (on
        the tracker's device and dtype, as the uninterrupted run saw them), so a resume decides
        alike."""
        self.recovery.reset()
        like = self.bounds.lower                    # the tracker's device and dtype
        for r in written:
            self.recovery.accept(r.index, frame_seconds(sequence, r.index), r.pose.to(like),
                                 r.joints.to(like), r.cost, r.suspect or r.lost, fresh=r.restarted)

    def _revise(self, sequence, revised, earlier, results, writer):
        """``(earlier, results)`` with the frames of a backward re-track replaced, also in the
        run folder and the failed-search check's history (as a resumed run would read them)."""
        by = {r.index: r for r in revised}
        earlier, results = ([by.get(r.index, r) for r in rs] for rs in (earlier, results))
        if writer is not None:
            writer.revise(revised)
        if self.recovery is not None:
            self._replay_recovery(sequence, earlier + results)
        return earlier, results

    def track(self, sequence, frames=None, *, writer=None, start_state=None, progress: bool = False,
              perturb=None):
        """Track ``sequence`` (a :class:`~torchtrack.data.Sequence`), frame by frame.

        Args:
            sequence: the sequence (masks or empty-scene plates needed for the foreground).
            frames: frame indices to track (default all), in order.
            writer: a :class:`~torchtrack.track.results.RunWriter` receiving each frame as soon
                as it is found (and the optimiser state, for ``--resume``), and the frames that a
                backward re-track (``config.backtrack``) revises, again.
            start_state: ``(previous_pose [31] or None, optimiser state or None)`` to resume from.
            progress: show a progress bar with the running error (or cost).
            perturb: optional ``perturb(t, pose [31]) -> pose [31]`` applied to frame t's estimate
                before the next frame starts from it (recovery experiments); the reported result of
                frame t is the unperturbed estimate.
        Returns:
            list of :class:`FrameResult`, the revised ones in place of those they replaced.
        """
        from tqdm import tqdm

        store = self._store(sequence)
        if store is None and self.background is None:   # with a store: when a frame must be computed
            self.fit_background(sequence)
        frames = list(range(len(sequence))) if frames is None else list(frames)
        gt = sequence.ground_truth
        previous_pose, state = start_state if start_state is not None else (None, None)
        # the accepted poses the searches start from (the last two: config.predict); a resumed
        # run takes the one before its start from the written frames
        history = [previous_pose] if previous_pose is not None else []
        if previous_pose is not None and writer is not None:
            done = [r.pose for r in writer.previous if not math.isnan(r.cost)]
            history = done[-2:-1] + history
        resumed = start_state is not None and writer is not None
        if self.recovery is not None and (start_state is None or resumed):   # else: a chunk of a longer run
            self._replay_recovery(sequence, writer.previous if resumed else [])
        results, earlier = [], list(writer.previous) if resumed else []   # earlier: what a backtrack may revise
        recent = {}           # without a store: the last frames' observations (for a backtrack)
        self._verbose = progress
        bar = tqdm(frames, desc="tracking", unit="frame", disable=not progress, leave=False)
        errors = []
        for t in bar:
            t0 = time.perf_counter()
            observation = self._observation(sequence, t, store)
            observe_seconds = time.perf_counter() - t0
            if store is None and self.config.backtrack.enabled:
                recent = {**dict(list(recent.items())[-int(self.config.backtrack.frames):]), t: observation}
            result, state = self.track_frame(None, previous_pose, state, t, sequence, observation=observation,
                                             before_pose=history[-2] if len(history) >= 2 else None)
            result = replace(result, seconds=result.seconds + observe_seconds,
                             observe_seconds=result.observe_seconds + observe_seconds)
            if gt is not None and not math.isnan(result.cost):
                err = float(joint_error(result.joints.cpu().double(), gt[t].double())[0])
                result = replace(result, error_mm=err)
                errors.append(err)
            if not math.isnan(result.cost):
                previous_pose = result.pose if perturb is None else perturb(t, result.pose)
                history = [*history[-1:], previous_pose]
                if self.config.person_near is not None:
                    self._last_centre = previous_pose[list(TRANSLATION_DOFS)].detach()
            results.append(result)
            if writer is not None:
                writer.write(result, (previous_pose, state))
            if self.config.backtrack.enabled and result.moved_mm > self.config.backtrack.moved_mm:
                revised = backtrack(self, sequence, earlier + results[:-1], result,
                                    lambda i: recent[i] if i in recent else self._observation(sequence, i, store))
                if revised:
                    earlier, results = self._revise(sequence, revised, earlier, results, writer)
                    errors = [r.error_mm for r in results if r.error_mm is not None]
                    if len(history) == 2:
                        history[0] = revised[0].pose
            if progress:
                bar.set_postfix({"error_mm": f"{sum(errors) / len(errors):.1f}"} if errors
                                else {"cost": f"{result.cost:.3f}"})
        return results
