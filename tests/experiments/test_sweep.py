"""A tiny end-to-end sweep: every table, figure and experiment; caching and resume."""
from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
import torch

from torchtrack.experiments.execute import execute_all, run_status
from torchtrack.experiments.paper import run_paper
from torchtrack.experiments.specs import plan_runs


@pytest.fixture(scope="module")
def swept(tiny_config, tiny_data):
    results = run_paper(tiny_config, torch.device("cpu"), threads=2, progress=False)
    return tiny_config, tiny_data, results


def test_fallback_to_builtin_motion_is_reported(tiny_data):
    assert list(tiny_data.sequences) == ["walk"]
    assert any("built-in procedural" in n for n in tiny_data.notes)
    assert tiny_data.oracle["walk"].shape == (tiny_data.lengths["walk"],)


def test_cached_render_is_reused_only_for_the_same_motion_source(tiny_data):
    """A render of the built-in walk is not taken for the mocap walk of the same name."""
    from torchtrack.experiments.data import _complete
    folder = Path(tiny_data.sequences["walk"])
    assert _complete(folder, "builtin:walk")
    assert not _complete(folder, "/data/mocap/deepmimic/humanoid3d_walk.txt")
    assert not _complete(folder.parent / "missing", "builtin:walk")


def test_sweep_writes_every_table_and_figure(swept):
    pc, data, results = swept
    out = Path(pc.out)
    md = (out / "report.md").read_text()
    for title in ("Table 3", "Table 4", "Table 5", "Recovery", "figure3_walk_60hz.png", "built-in procedural"):
        assert title in md
    assert "data:image/png;base64," in (out / "report.html").read_text()
    saved = json.loads((out / "results.json").read_text())
    assert {r["algo"] for r in saved["table4"]} == {"pf", "apf", "hpso"}
    assert all(r["mean"] is not None and r["mean"] > r["oracle_mm"] for r in saved["table4"])
    evals = {r["algo"]: r["evaluations_per_frame"] for r in saved["table3"]}
    assert evals == {"pf": 72.0, "apf": 70.0, "hpso": 360.0}   # HPSO: 3 passes x 12 steps x 1 iteration x 10
    hpso = next(r for r in saved["table3"] if r["algo"] == "hpso")
    assert hpso["budget"]["passes"] == pc.hpso_passes == 3 and "3 x 12 x 1 x 10" in md
    assert len(saved["recovery"]) == 3 and all(abs(r["displacement_mm"] - 200.0) < 10 for r in saved["recovery"])
    assert (out / "figures" / "figure3_walk_60hz.png").stat().st_size > 1000
    assert saved["meta"]["observation_seconds_per_frame"] > 0 and "was computed once" in md


def test_second_invocation_does_no_work_and_resumes_a_partial_run(swept):
    pc, data, _ = swept
    specs = plan_runs(pc, data.sequences, data.fps, data.lengths)
    assert all(run_status(s) == "done" for s in specs)
    log = io.StringIO()
    execute_all(specs, torch.device("cpu"), log=log)
    assert "0 to do" in log.getvalue()
    victim = next(s for s in specs if s.kind == "track" and s.algo == "pf")
    frames_before = (victim.out / "frames.jsonl").read_text().splitlines()
    (victim.out / "metrics.json").unlink()        # interrupted after its last frame
    assert run_status(victim) == "partial"
    log = io.StringIO()
    summaries = execute_all(specs, torch.device("cpu"), log=log)
    assert "1 to do" in log.getvalue()
    assert summaries[victim.name]["frames"] == pc.frames
    after = (victim.out / "frames.jsonl").read_text().splitlines()
    assert after == frames_before                 # resumed: nothing re-tracked
    (victim.out / "metrics.json").unlink()        # frames cut inconsistently with the checkpoint
    (victim.out / "frames.jsonl").write_text("\n".join(frames_before[:1]) + "\n")
    assert run_status(victim) == "new"


def test_changed_config_is_not_taken_from_the_cache(swept):
    import dataclasses
    pc, data, _ = swept
    other = dataclasses.replace(pc, budget_scale=0.1)    # every budget differs (HPSO 2 iterations, not 1)
    specs = plan_runs(other, data.sequences, data.fps, data.lengths)
    assert all(run_status(s) == "new" for s in specs if s.kind == "track")


def test_truth_table_costs_the_oracle_pose_with_the_runs_likelihood(swept):
    """The truth's cost is the run likelihood at the oracle pose, on a freshly observed frame."""
    import numpy as np

    from torchtrack.body import BodyModel
    from torchtrack.data import load_sequence
    from torchtrack.track import Tracker
    pc, data, results = swept
    assert "The likelihood at the truth" in (Path(pc.out) / "report.md").read_text()
    (row,) = [r for r in results["truth"] if r["motion"] == "walk" and r["rate_hz"] == 60]
    assert row["frames"] == pc.frames - 1 and set(row["algos"]) == {"pf", "apf", "hpso"}
    seq = load_sequence(data.sequences["walk"])
    spec = next(s for s in plan_runs(pc, data.sequences, data.fps, data.lengths) if s.kind == "track")
    tracker = Tracker(BodyModel(seq.body_shape).to(dtype=getattr(torch, spec.cfg.dtype)), seq.cameras, None,
                      likelihood=spec.cfg.likelihood, observe_config=spec.cfg.observe)   # no store
    tracker.fit_background(seq)
    oracle = torch.as_tensor(np.load(Path(seq.path) / "ground_truth" / "oracle_poses.npy"), dtype=tracker.dtype)
    costs = [float(tracker.cost(tracker.observe(seq[t]))(oracle[t][None])[0]) for t in range(1, pc.frames)]
    assert row["truth_cost"] == pytest.approx(sum(costs) / len(costs), rel=1e-6)
    pf = results["runs"]["walk_60hz_pf_A_t0"]
    assert row["algos"]["pf"]["cost"] == pytest.approx(sum(pf["cost"][1:]) / (pc.frames - 1), rel=1e-9)


def test_a_fully_cached_invocation_says_so(swept):
    pc, data, first = swept
    done = sum(run_status(s) == "done" for s in plan_runs(pc, data.sequences, data.fps, data.lengths))
    assert done >= 1
    again = run_paper(pc, torch.device("cpu"), threads=2, progress=False)
    assert again["meta"]["cached_runs"] == done and first["meta"]["cached_runs"] == 0
    assert again["meta"]["run_seconds"] > 0
    assert "runs taken from earlier invocations" in (Path(pc.out) / "report.md").read_text()
    assert again["table4"] == first["table4"]


def test_median_background_model_from_the_plates(swept):
    """``observe.background_model="median"`` learns the single-colour model of the sequence's
    plates; against the rendered frames' true masks its foreground is about as good as the
    mixture model's."""
    from dataclasses import replace

    from torchtrack.body import BodyModel
    from torchtrack.data import load_sequence
    from torchtrack.observe import ObserveSettings
    from torchtrack.observe.plate import RecordingBackground
    from torchtrack.track import Tracker
    pc, data, _ = swept
    seq = load_sequence(data.sequences["walk"])
    iou = {}
    for name in ("mixture", "median"):
        tracker = Tracker(BodyModel(seq.body_shape), seq.cameras, None,
                          observe_config=ObserveSettings(background_model=name))
        tracker.fit_background(seq)
        assert isinstance(tracker.background, RecordingBackground) == (name == "median")
        inter = union = 0
        for t in range(1, pc.frames):
            fg = tracker.observe(replace(seq[t], masks=None)).foreground > 0.75
            truth = seq.ground_truth_masks(t) > 0.5
            inter, union = inter + (fg & truth).flatten(1).sum(1), union + (fg | truth).flatten(1).sum(1)
        iou[name] = inter / union
    assert bool((iou["median"] > 0.7).all()) and float(iou["median"].mean()) > float(iou["mixture"].mean()) - 0.05, iou


def test_the_sweep_runs_the_paper_s_method_unless_told_otherwise(swept):
    import dataclasses
    pc, data, _ = swept
    for spec in plan_runs(pc, data.sequences, data.fps, data.lengths):
        assert spec.cfg.tracker.recovery.enabled is False         # no failed-search re-search
        assert spec.cfg.observe.shadow_floor is False             # the per-pixel shadow test alone
    told = dataclasses.replace(pc, settings=("observe.shadow_floor=true",))
    assert all(s.cfg.observe.shadow_floor for s in plan_runs(told, data.sequences, data.fps, data.lengths))
