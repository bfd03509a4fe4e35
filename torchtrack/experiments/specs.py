"""What the paper sweep runs: its configuration and the list of single runs it plans.

Every single run (motion, rate, algorithm, setup, trial) is a :class:`RunSpec` with its own run
folder ``OUT/runs/<name>``; the recovery and automatic-initialisation experiments add their own.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from torchtrack.config import RunConfig, load_config, merge

from torchtrack.optim.hpso import HPSO_TRACKING

from .constants import ALGORITHMS, BUDGETS, RECOVERY_OFFSET_MM, SETUPS

KINDS = ("track", "recovery", "autoinit")


@dataclass(frozen=True)
class PaperConfig:
    """The sweep of ``python -m torchtrack.experiments paper``.

    Attributes:
        motions: benchmark motions (DeepMimic ``humanoid3d_<motion>.txt``; ``walk``/``wave``
            fall back to the built-in procedural motions where the mocap is absent).
        sequences: given sequence folders; when not empty they replace ``motions``.
        steps: frame steps of the rates: 1 = the sequence's rate (60 Hz), 2 = subsampled (30 Hz).
        setups: budgets of the paper's Setup A (equal evaluations) and B (equal Matlab time).
        algorithms: of ``pf``, ``apf``, ``hpso``.
        trials: seeds per (motion, rate, algorithm, setup); trial k uses tracker seed k.
        frames: frames tracked per run at every rate (the 60 Hz sequence holds steps[-1] x that;
            30: half a second at 60 Hz, a second at 30 Hz).
        size, views, render_seed, background_frames: of the rendered benchmark sequences.
        budget_scale: the budgets times this (PF/APF particles, HPSO iterations); 1 = the paper.
        hpso_passes: HPSO's hierarchy run this many times a frame with 60 / passes iterations a
            step, the paper's 7200 evaluations (3: the tracking default of
            ``python -m torchtrack.run``; 1: the paper's schedule exactly).
        recovery, recovery_limb, recovery_offset_mm: the recovery experiment (60 Hz, Setup A,
            trial 0): mid-sequence the limb's DOFs of the estimate are thrown that far off.
        autoinit, autoinit_seeds, autoinit_starts: the automatic-initialisation experiment:
            ``init="auto"`` on the first frame, for seeds x evenly spaced start frames.
        settings: dotted overrides applied to every run (``likelihood.edge_step=8``).
        autoinit_settings: dotted overrides of the auto-initialisation runs only.
        observation_cache: compute each frame's observation once, kept under ``out/observations``
            (:class:`~torchtrack.observe.ObservationStore`) and shared by every run on that frame
            (the results are the same; a run's seconds a frame then hold the search, and the
            observation's own time is reported apart).
        out: the sweep folder; data_cache: the rendered sequences; mocap: the DeepMimic folder.
        quick: a smoke-size sweep (stated in the report).
    """

    motions: tuple[str, ...] = ("walk", "kick", "punch")
    sequences: tuple[str, ...] = ()
    steps: tuple[int, ...] = (1, 2)
    setups: tuple[str, ...] = SETUPS
    algorithms: tuple[str, ...] = ALGORITHMS
    trials: int = 5
    frames: int = 30
    size: tuple[int, int] = (640, 480)
    views: int = 4
    render_seed: int = 0
    background_frames: int = 20
    budget_scale: float = 1.0
    hpso_passes: int = HPSO_TRACKING["passes"]
    recovery: bool = True
    recovery_limb: str = "right_upper_arm"
    recovery_offset_mm: float = RECOVERY_OFFSET_MM
    autoinit: bool = True
    autoinit_seeds: int = 5
    autoinit_starts: int = 5
    settings: tuple[str, ...] = ()
    autoinit_settings: tuple[str, ...] = ()
    observation_cache: bool = True
    out: str = "runs/paper"
    data_cache: str = "~/.cache/torchtrack/benchmark"
    mocap: str = str(Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap" / "deepmimic")
    quick: bool = False

    def __post_init__(self):
        bad = [a for a in self.algorithms if a not in ALGORITHMS]
        if bad or not self.algorithms:
            raise ValueError(f"algorithms: expected some of {list(ALGORITHMS)}, got {list(self.algorithms)}")
        bad = [s for s in self.setups if s not in SETUPS]
        if bad or not self.setups:
            raise ValueError(f"setups: expected some of {list(SETUPS)}, got {list(self.setups)}")
        if not self.steps or any(int(s) < 1 for s in self.steps):
            raise ValueError(f"steps: expected positive frame steps (1 = 60 Hz, 2 = 30 Hz), got {self.steps}")
        for name in ("trials", "frames", "views", "autoinit_seeds", "autoinit_starts", "hpso_passes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected at least 1, got {getattr(self, name)}")
        if not 0 < self.budget_scale <= 1:
            raise ValueError(f"budget_scale: expected 0 < scale <= 1, got {self.budget_scale}")
        if not self.sequences and not self.motions:
            raise ValueError("expected at least one motion or --sequence")

    @property
    def render_frames(self) -> int:
        """Frames rendered per motion so that every rate has ``frames`` frames."""
        return self.frames * max(self.steps)


QUICK = PaperConfig(
    motions=("walk",), trials=1, frames=4, size=(160, 120), views=3, background_frames=5,
    budget_scale=0.1, autoinit_seeds=1, autoinit_starts=1,
    autoinit_settings=("tracker.auto_headings=1", "tracker.auto_refinements=0"),
    out="runs/paper_quick", quick=True,
)


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep.

    Attributes:
        name: its folder name under ``OUT/runs``.
        kind: ``track`` (tables 3-5, figure 3), ``recovery`` or ``autoinit``.
        motion, step, algo, setup, trial: what it measures (step 1 = 60 Hz, 2 = 30 Hz).
        cfg: the complete :class:`~torchtrack.config.RunConfig` (data, frames, budgets, out).
        perturb_frame: recovery only: the frame after whose estimate the limb is thrown off.
        perturb_limb, perturb_mm: recovery only: the HPSO group name and the offset.
        reference: recovery only: the name of the undisturbed run it is compared with.
        start: autoinit only: the start frame.
        observations: the observation stores' root folder ("" = every frame observed afresh).
    """

    name: str
    kind: str
    motion: str
    step: int
    algo: str
    setup: str
    trial: int
    cfg: RunConfig
    perturb_frame: int = -1
    perturb_limb: str = ""
    perturb_mm: float = 0.0
    reference: str = ""
    start: int = 0
    observations: str = ""

    @property
    def out(self) -> Path:
        return Path(self.cfg.out)


def budget(setup: str, algo: str, scale: float = 1.0, hpso_passes: int = 1) -> dict:
    """The optimiser fields of ``algo`` in ``setup`` with the budget times ``scale``; HPSO's
    hierarchy run ``hpso_passes`` times with as many times fewer iterations a step."""
    b = dict(BUDGETS[(setup, algo)])
    if algo == "hpso":
        b["inertia_c"] = float(max(1, round(b["inertia_c"] * scale / hpso_passes)))
        b["passes"] = int(hpso_passes)
    else:
        b["particles"] = max(2, int(round(b["particles"] * scale)))
    return b


#: What the sweep changes from the tracker's defaults, before its own ``settings``: the paper's
#: method, so the tables stay comparable with it: no failed-search re-search, no gradient polish
#: of each frame's estimate (nor its one-arm restarts), no backward re-track, the framework's
#: per-pixel shadow test without the multi-view floor check, and its hard geometry test.
PAPER_METHOD = ("tracker.recovery.enabled=false", "tracker.descent_steps=0", "tracker.backtrack.enabled=false",
                "observe.shadow_floor=false", "likelihood.invalid_mode=hard")


def rate_label(fps: float, step: int) -> int:
    """The rate in Hz of a sequence at ``fps`` taken every ``step`` frames (60, 2 -> 30)."""
    return int(round(fps / step))


def _frames(step: int, count: int, start: int = 0) -> str:
    return f"{start}:{start + step * count}:{step}" if step > 1 else f"{start}:{start + count}"


def plan_runs(pc: PaperConfig, sequences: dict[str, str], fps: dict[str, float],
              lengths: dict[str, int]) -> list[RunSpec]:
    """Every run of the sweep, in a deterministic order.

    Args:
        pc: the sweep.
        sequences: motion name -> sequence folder (rendered at the sequence's own rate).
        fps: motion name -> that rate in Hz.
        lengths: motion name -> frames of the sequence.
    """
    base = load_config((), PAPER_METHOD + tuple(pc.settings))
    runs_dir = Path(pc.out) / "runs"
    specs: list[RunSpec] = []

    def track_cfg(seq, step, algo, setup, trial, name, frames=None):
        return merge(base, {"data": seq, "algo": algo, "optim": budget(setup, algo, pc.budget_scale, pc.hpso_passes),
                            "frames": frames or _frames(step, pc.frames), "out": str(runs_dir / name),
                            "overlays": 0, "tracker": {"init": "given", "seed": trial}})

    for motion, seq in sequences.items():
        for step in pc.steps:
            hz = rate_label(fps[motion], step)
            for setup in pc.setups:
                for algo in pc.algorithms:
                    if setup != "A" and algo == "hpso" and "A" in pc.setups:
                        continue      # HPSO has the same budget in both setups: Setup A's runs serve B
                    for trial in range(pc.trials):
                        name = f"{motion}_{hz}hz_{algo}_{setup}_t{trial}"
                        specs.append(RunSpec(name, "track", motion, step, algo, setup, trial,
                                             track_cfg(seq, step, algo, setup, trial, name)))
    if pc.recovery and pc.frames >= 3:
        setup = "A" if "A" in pc.setups else pc.setups[0]
        for motion, seq in sequences.items():
            hz = rate_label(fps[motion], 1)
            for algo in pc.algorithms:
                ref = f"{motion}_{hz}hz_{algo}_{setup}_t0"
                name = f"recovery_{motion}_{hz}hz_{algo}_{setup}_t0"
                specs.append(RunSpec(name, "recovery", motion, 1, algo, setup, 0,
                                     track_cfg(seq, 1, algo, setup, 0, name),
                                     perturb_frame=pc.frames // 2 - 1, perturb_limb=pc.recovery_limb,
                                     perturb_mm=pc.recovery_offset_mm, reference=ref))
    if pc.autoinit:
        auto = load_config((), PAPER_METHOD + tuple(pc.settings) + tuple(pc.autoinit_settings))
        for motion, seq in sequences.items():
            hz = rate_label(fps[motion], 1)
            n = min(lengths[motion], pc.render_frames)
            starts = sorted({int(round(i * (n - 1) / max(pc.autoinit_starts - 1, 1)))
                             for i in range(pc.autoinit_starts)}) if pc.autoinit_starts > 1 else [0]
            for start in starts:
                for seed in range(pc.autoinit_seeds):
                    name = f"autoinit_{motion}_{hz}hz_f{start}_s{seed}"
                    cfg = merge(auto, {"data": seq, "algo": "hpso", "frames": f"{start}:{start + 1}",
                                       "out": str(runs_dir / name), "overlays": 0,
                                       "tracker": {"init": "auto", "seed": seed}})
                    specs.append(RunSpec(name, "autoinit", motion, 1, "hpso", "-", seed, cfg, start=start))
    if pc.observation_cache:
        root = str(Path(pc.out) / "observations")
        specs = [dataclasses.replace(s, observations=root) for s in specs]
    return specs

