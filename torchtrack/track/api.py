"""Tracking a sequence or a recording as configured: the function below the command line.

:func:`run` is what ``python -m torchtrack.run`` calls after parsing its flags, and what the
experiments call for each of their runs: a :class:`~torchtrack.config.RunConfig` with ``data`` (a
sequence folder) or ``recording`` (videos and a calibration) in, a run folder and its summary
out. The built-in demo's render belongs to the command line (``torchtrack.run.demo_sequence``),
not here.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

from torchtrack.config import ConfigError, RunConfig, merge, to_dict

__all__ = ["RECORDING_DEFAULTS", "check_rig", "load_recording_sequence", "make_optimiser_for", "parse_frames",
           "pick_device", "recording_defaults", "recording_shape", "run", "search_limits"]


def pick_device(name: str) -> torch.device:
    """``auto`` -> cuda where available, else cpu; ``cuda`` without CUDA is a UsageError."""
    from torchtrack.cli import UsageError

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda, but CUDA is not available here (use --device cpu or auto)")
    if name not in ("cpu", "cuda"):
        raise UsageError(f"--device must be auto, cpu or cuda, got {name!r}")
    return torch.device(name)

def parse_frames(text: str | None) -> slice:
    """``"a:b[:step]"`` (any part may be empty) -> slice."""
    if text is None:
        return slice(None)
    parts = text.split(":")
    if not 1 <= len(parts) <= 3:
        raise ConfigError(f"--frames: expected a:b[:step], got {text!r}")
    try:
        vals = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise ConfigError(f"--frames: expected integers in a:b[:step], got {text!r}") from None
    if len(vals) == 1:
        return slice(vals[0], vals[0] + 1)
    if len(vals) == 3 and vals[2] is not None and vals[2] <= 0:
        raise ConfigError(f"--frames: step must be positive, got {text!r}")
    return slice(*vals)


#: What tracking an ordinary recording changes from the defaults, where the user set nothing else:
#: the person nearest the scene centre is kept (another person in view is left out), a hull voxel
#: may miss one view's foreground (a foreground estimated without plates has gaps), and the edge
#: map is gated by the foreground (a cluttered room's edges otherwise pull the model's outline),
#: and later frames' cost includes a smooth-motion term (a foreground estimated without plates
#: is incomplete, and limbs otherwise wander into other foreground; docs/results.md measures it).
#: With ``observe.detector.name=auto`` (the default), a recording also gets the 2D keypoint
#: detector where MediaPipe is installed (installed with torchtrack): the start, the body and every
#: frame's likelihood use its keypoints (:func:`recording_defaults` says which it is).
RECORDING_DEFAULTS = {"tracker": {"locate_misses": 1, "motion_prior": 0.3}, "observe": {"edge_gate": 6}}


def recording_defaults(cfg: RunConfig) -> RunConfig:
    """``cfg`` with :data:`RECORDING_DEFAULTS` applied to the fields still at their defaults."""
    base = RunConfig()
    updates = {}
    for section, values in RECORDING_DEFAULTS.items():
        for key, value in values.items():
            if getattr(getattr(cfg, section), key) == getattr(getattr(base, section), key):
                updates.setdefault(section, {})[key] = value
    if cfg.observe.detector.name == "auto":
        from torchtrack.observe.detector import detector_available
        if detector_available():
            updates.setdefault("observe", {})["detector"] = {"name": "mediapipe"}
            print("detector: MediaPipe Pose's 2D keypoints guide the start and every frame "
                  "(--set observe.detector.name=none for the silhouettes alone)", file=sys.stderr)
        else:
            updates.setdefault("observe", {})["detector"] = {"name": "none"}
            print("detector: none (MediaPipe does not import here: pip install mediapipe==0.10.14, on "
                  "Python 3.8-3.12); the start and the likelihood use the silhouettes alone", file=sys.stderr)
    return merge(cfg, updates)

def load_recording_sequence(cfg: RunConfig):
    """The recording of ``cfg.recording`` (the view match printed), sliced to ``cfg.frames``."""
    from torchtrack.data.recording import load_recording

    rc = cfg.recording
    full = load_recording(rc.videos, rc.calibration, scale=rc.scale, masks=rc.masks, fps=rc.fps)
    for line in full.metadata["match"].lines:
        print(line, file=sys.stderr)
    sequence = full[parse_frames(cfg.frames)]
    if len(sequence) == 0:
        raise ConfigError(f"--frames {cfg.frames!r} selects no frame of the {len(full)}-frame recording")
    return sequence

def recording_shape(cfg: RunConfig, sequence, tracker=None):
    """The subject's body of a recording (see :class:`~torchtrack.data.recording.RecordingConfig`),
    and a line saying where it came from."""
    from torchtrack.body import BodyShape
    from torchtrack.track.start import STATURE_RANGE_MM, keypoint_joints, shape_from_height, shape_from_keypoints

    rc = cfg.recording
    init = cfg.tracker.init
    if rc.shape not in ("auto", "default"):
        path = Path(rc.shape)
        if not path.is_file():
            raise FileNotFoundError(f"--shape {path}: no such file (expected auto, default or a BodyShapeParameters.txt)")
        return BodyShape.from_file(path), f"body shape from {path}"
    if rc.shape == "auto" and init.startswith("keypoints:"):
        file = init.split(":", 1)[1]
        shape = shape_from_keypoints(keypoint_joints(file, list(sequence.frame_numbers)), where=file)
        return shape, f"body shape fitted to the keypoints of {file}"
    if rc.height is not None:
        return shape_from_height(rc.height * 1000.0), f"body shape: the default adult at {rc.height:.2f} m"
    if rc.shape == "auto" and tracker is not None and cfg.observe.detector.enabled:
        print(f"body shape: detecting the person in up to {STATURE_FRAMES} frames of the first half second",
              file=sys.stderr, flush=True)
        joints = detected_joints_over(tracker, sequence)
        if len(joints) >= 3:
            try:
                shape = shape_from_keypoints(torch.stack(joints), where="the detector's keypoints")
            except ValueError:
                shape = None
            if shape is not None:
                from torchtrack.body.fit import estimate_stature
                return shape, (f"body shape fitted to the detector's keypoints over {len(joints)} frames "
                               f"(stature {estimate_stature(shape.lengths) / 1000:.2f} m; --height H or "
                               f"--shape FILE to set it)")
    if rc.shape == "auto" and tracker is not None:
        stature, seen = hull_stature(tracker, sequence)
        low, high = STATURE_RANGE_MM             # beyond them the hull holds clutter, or misses
        if stature is not None and low <= stature <= high:
            shape = shape_from_height(stature)
            return shape, (f"body shape: the default adult scaled to the visual hull's height over the first "
                           f"{seen} frames ({stature / 1000:.2f} m; --height H or --shape FILE to set it)")
        if stature is not None:
            return BodyShape.default(), (f"body shape: the default adult (1.75 m); the visual hull's height, "
                                         f"{stature / 1000:.2f} m, is not a person's (--height H to set it)")
    return BodyShape.default(), "body shape: the default adult (1.75 m)"


#: Frames whose visual hull the stature is read from (spread over the first second).
STATURE_FRAMES = 8


def _stature_frames(sequence, seconds: float) -> list[int]:
    """Up to :data:`STATURE_FRAMES` frame indices spread over the first ``seconds`` of ``sequence``."""
    fps = float(getattr(sequence, "fps", 0) or 30.0)
    span = max(1, min(len(sequence), int(round(seconds * fps))))
    count = min(STATURE_FRAMES, span)
    return sorted({int(round(i * (span - 1) / max(count - 1, 1))) for i in range(count)})


def detected_joints_over(tracker, sequence, seconds: float = 0.5) -> list:
    """The triangulated detections ([15, 3] mm each, :meth:`Initialiser.detected_joints`, NaN
    where fewer than two views agree) of the frames of
    :func:`_stature_frames` over the first ``seconds`` where at least
    :data:`~torchtrack.track.detect.MIN_JOINTS` joints are found; the person is the one
    :func:`~torchtrack.track.detect.first_person` chooses on the first frame, then the one
    nearest them, and a frame whose person is more than :data:`STEP_MM` from the last one found
    is left out (someone else)."""
    from torchtrack.track.detect import MIN_JOINTS, first_person

    found, centre = [], None
    for t in _stature_frames(sequence, seconds):
        observation, location = first_person(tracker, tracker.observation(sequence, t), sequence, t, centre)
        if not location.found:
            continue
        # each length is a median over the frames, which outvotes a wrong one; the proportions
        # check would also leave frames under MIN_JOINTS (docs/results.md: starting at another frame)
        joints = tracker.detected_joints(observation, location.points, complete=False, proportions=False)
        seen = None if joints is None else joints[torch.isfinite(joints).all(-1)]
        if seen is None or seen.shape[0] < MIN_JOINTS:
            continue
        if centre is not None and float((seen.mean(0) - centre).norm()) > STEP_MM:
            continue
        centre = seen.mean(0)
        found.append(joints.to(torch.float64).cpu())
    return found


#: How far (mm) the person's joints' centre may move between two of the body's frames.
STEP_MM = 500.0


def hull_stature(tracker, sequence, seconds: float = 1.0) -> tuple[float | None, int]:
    """The subject's stature (mm) from the visual hull: its tallest extent over up to
    :data:`STATURE_FRAMES` frames spread over the first ``seconds`` of ``sequence``, plus one
    voxel (50 mm); and the number of frames it was found in (0: None).

    One frame underestimates a moving person: mid-stride, with bent knees or a bowed head the
    hull is lower than the standing body; the tallest of several frames is closer (raised arms
    make it taller). The later frames' hulls are those nearest the first frame's person, looked
    for within 0.9 m as in tracking (not the wide first search, which other people or clutter can
    join). The figures are in ``docs/results.md`` (the subject's body)."""
    heights, first = [], None
    for t in _stature_frames(sequence, seconds):            # the chosen person on the first frame, then the one nearest them
        location = tracker.locate(tracker.observation(sequence, t), None if first is None else first.centre)
        if location.found:
            if first is None:
                first = location
            heights.append(location.top - location.bottom)
    if not heights:
        return None, 0
    return max(heights) + 50.0, len(heights)

def make_optimiser_for(cfg: RunConfig, sequence, dtype):
    """The configured optimiser; filters get the sequence's std (or the default) as noise."""
    from torchtrack.body import default_std
    from torchtrack.optim import optimiser_fields
    from torchtrack.track import make_optimiser

    params = dict(cfg.optim)
    if cfg.algo in ("pf", "apf") and params.get("noise_std") is None and "noise_std" in optimiser_fields(cfg.algo):
        std = sequence.pose_std if sequence.pose_std is not None else default_std()
        params["noise_std"] = tuple(float(x) for x in std)
    try:
        return make_optimiser(cfg.algo, **params)
    except (TypeError, KeyError, ValueError) as err:
        raise ConfigError(f"optim ({cfg.algo}): {err.args[0] if err.args else err}") from None

def run(cfg: RunConfig, device: torch.device, resume: bool = False, progress: bool = True,
        observations=None) -> dict:
    """Track as configured; returns the run's summary (also in ``metrics.json``).

    ``observations``: an observation store or its root folder (see :class:`~torchtrack.track.Tracker`);
    an execution detail, not part of the configuration (the results are the same).

    The run folder is locked while it is written (:class:`~torchtrack.track.results.RunLock`)."""
    from torchtrack.track.results import RunLock, prepare_run_folder

    with RunLock(prepare_run_folder(cfg.out)):
        return _run(cfg, device, resume, progress, observations)

def check_rig(sequence) -> None:
    """Every camera of ``sequence`` must face the scene centre (where the rig has one: two or
    more views with optical axes that are not parallel); a SequenceError names the folder and
    the camera."""
    from torchtrack.data.errors import SequenceError

    try:
        centre = sequence.cameras.scene_centre()
    except ValueError:
        return
    if not bool(torch.isfinite(centre).all()):
        return
    try:
        sequence.cameras.validate(centre[None])
    except ValueError as err:
        raise SequenceError(f"{sequence.path or sequence.name}: {err}") from None

def search_limits(cfg: RunConfig, sequence):
    """``(lower [31], upper [31])`` the tracker searches within (None: the anatomical limits),
    and a note on the sequence's own limits (None: nothing to say); see the module docstring."""
    where = sequence.path or sequence.name
    if cfg.tracker.pose_limits == "sequence":
        if sequence.pose_limits is None:
            raise ConfigError(f"tracker.pose_limits=sequence, but {where} has no pose limits "
                              f"(pose_limits.txt or PoseParameters.txt)")
        return sequence.pose_limits, f"search limits: the pose limits of {where} (tracker.pose_limits=sequence)"
    if sequence.pose_limits is not None:
        return None, (f"note: the pose limits of {where} are not used (the framework never enforces its "
                      f"box and real poses lie outside it); the search keeps to the anatomical limits "
                      f"(--set tracker.pose_limits=sequence to use them)")
    return None, None

def _run(cfg: RunConfig, device: torch.device, resume: bool, progress: bool, observations) -> dict:
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.cli import Interrupted
    from torchtrack.data import load_sequence
    from torchtrack.track import Tracker
    from torchtrack.track.budget import check_search_memory
    from torchtrack.track.results import RunWriter

    dtype = getattr(torch, cfg.dtype)
    recording = cfg.recording.videos is not None
    if recording:
        sequence = load_recording_sequence(cfg)
        data = cfg.recording.videos
        check_rig(sequence)
        if cfg.tracker.person_near is None:
            from torchtrack.track.locate import scene_centre
            centre = [round(float(v), 1) for v in scene_centre(sequence.cameras)]
            print(f"person: tracking the person nearest the scene centre {centre} mm (--near X,Y,Z to choose)",
                  file=sys.stderr)
            cfg = merge(cfg, {"tracker": {"person_near": centre}})
    else:
        if cfg.data is None:
            raise ConfigError("nothing to track: give data (a sequence folder) or recording.videos "
                              "(python -m torchtrack.run renders its built-in demo itself)")
        data = cfg.data
        sequence = load_sequence(data)[parse_frames(cfg.frames)]
        if len(sequence) == 0:
            raise ConfigError(f"--frames {cfg.frames!r} selects no frame of the {len(load_sequence(data))}-frame sequence")
        check_rig(sequence)
    shape = sequence.body_shape if sequence.body_shape is not None else BodyShape.default()
    model = BodyModel(shape).to(device=device, dtype=dtype)
    optimiser = make_optimiser_for(cfg, sequence, dtype)
    check_search_memory(optimiser, sequence.num_views, dtype, device)
    limits, note = search_limits(cfg, sequence)
    if note:
        print(note, file=sys.stderr)
    tracker = Tracker(model, sequence.cameras, optimiser, config=cfg.tracker, likelihood=cfg.likelihood,
                      observe_config=cfg.observe, motion_std=sequence.pose_std, observations=observations,
                      limits=limits)
    if recording:
        shape, how = recording_shape(cfg, sequence, tracker)
        print(how, file=sys.stderr)
        tracker.model = model = BodyModel(shape).to(device=device, dtype=dtype)
    if cfg.tracker.init.startswith("keypoints:"):
        from torchtrack.track.start import keypoint_joints, pose_from_keypoints
        file = cfg.tracker.init.split(":", 1)[1]
        joints = keypoint_joints(file, [sequence.frame_numbers[0]])[0]
        tracker.initial_pose = pose_from_keypoints(model.shape, joints)
        print(f"start: the pose fitted to {file} at frame {sequence.frame_numbers[0]}", file=sys.stderr)
    resolved = to_dict(cfg)
    resolved["data"] = data
    writer = RunWriter(cfg.out, resolved, resume=resume)
    try:
        start = writer.start_state()
    except BaseException:
        writer.close()
        raise
    done = {r.index for r in writer.previous}
    todo = [t for t in range(len(sequence)) if t not in done]
    t0 = time.perf_counter()
    try:
        results = tracker.track(sequence, todo, writer=writer, start_state=start, progress=progress)
    except KeyboardInterrupt:
        last = writer.last_index
        raise Interrupted(f"interrupted after frame {last}; --resume continues (same flags, --resume)"
                          if last is not None else "interrupted before the first frame was written; "
                          "run again to start") from None
    finally:
        writer.close()      # finish() needs no lock of its own: run() holds the folder
    if tracker.init_trace:
        from torchtrack.vis.plots import save_search_progress
        save_search_progress(tracker.init_trace, Path(cfg.out))
    summary = writer.finish(results, sequence=sequence, model=model, cameras=tracker.cameras,
                            overlays=cfg.overlays, title=f"torchtrack {cfg.algo} on {sequence.name}",
                            extra={"algo": cfg.algo, "device": str(device), "wall_seconds": time.perf_counter() - t0,
                                   "data": data})
    return summary
