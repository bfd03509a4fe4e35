"""Runs that share stored observations track exactly as runs that observe every frame afresh."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from torchtrack.body import BodyModel
from torchtrack.config import load_config, merge
from torchtrack.data import load_sequence
from torchtrack.experiments.execute import observation_jobs, store_observations
from torchtrack.experiments.specs import plan_runs
from torchtrack.observe import ObservationStore
from torchtrack.run import run
from torchtrack.track import Tracker


def _cfg(data, out):
    return merge(load_config((), ()), {"data": data, "algo": "pf", "frames": "0:3", "out": str(out), "overlays": 0,
                                       "optim": {"particles": 20}, "tracker": {"init": "given", "seed": 1}})


def test_stored_observations_give_the_same_run(tiny_data, tmp_path, monkeypatch):
    data = tiny_data.sequences["walk"]
    root = tmp_path / "observations"
    fresh = run(_cfg(data, tmp_path / "fresh"), torch.device("cpu"), progress=False)
    first = run(_cfg(data, tmp_path / "first"), torch.device("cpu"), progress=False, observations=root)
    stores = list(root.iterdir())
    assert len(stores) == 1 and len(list(stores[0].glob("frame_*.pt"))) == 3

    fits = []
    monkeypatch.setattr(Tracker, "fit_background", lambda self, seq: fits.append(seq))
    second = run(_cfg(data, tmp_path / "second"), torch.device("cpu"), progress=False, observations=root)
    assert fits == []            # every frame came from the store: no background model was needed
    for name in ("first", "second"):
        assert np.array_equal(np.load(tmp_path / name / "poses.npy"), np.load(tmp_path / "fresh" / "poses.npy"))
    assert first["mean_error_mm"] == second["mean_error_mm"] == fresh["mean_error_mm"]
    frames = json.loads((tmp_path / "second" / "metrics.json").read_text())["frames"]
    assert all(0 < f["observe_seconds"] <= f["seconds"] for f in frames)


def test_observation_jobs_cover_the_frames_of_every_planned_run(tiny_config, tiny_data, tmp_path):
    pc = dataclasses.replace(tiny_config, out=str(tmp_path / "sweep"), steps=(1, 2), recovery=False)
    specs = plan_runs(pc, tiny_data.sequences, tiny_data.fps, tiny_data.lengths)
    assert {s.observations for s in specs} == {str(tmp_path / "sweep" / "observations")}
    jobs = observation_jobs(specs, chunks=2)
    wanted = sorted(n for job in jobs for n in job[2])
    assert wanted == [0, 1, 2]       # 60 Hz frames 0:3 and 30 Hz 0:6:2 of the 3-frame render, once each
    for job in jobs:
        assert store_observations(job)[1] == len(job[2])
    assert observation_jobs(specs, chunks=2) == []
    seq = load_sequence(tiny_data.sequences["walk"])
    cfg = specs[0].cfg
    store = ObservationStore.for_sequence(specs[0].observations, seq, cfg.observe, getattr(torch, cfg.dtype))
    assert all(n in store and store.seconds(n) > 0 for n in wanted)
    model = BodyModel(seq.body_shape).to(dtype=getattr(torch, cfg.dtype))
    reader = Tracker(model, seq.cameras, None, observe_config=cfg.observe, observations=specs[0].observations)
    assert torch.equal(reader.observation(seq, 2).edges, store.load(2).edges)
    assert reader.background is None          # read, not computed
    off = plan_runs(dataclasses.replace(pc, observation_cache=False), tiny_data.sequences, tiny_data.fps,
                    tiny_data.lengths)
    assert observation_jobs(off) == [] and {s.observations for s in off} == {""}
