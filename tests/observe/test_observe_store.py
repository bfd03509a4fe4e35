"""ObservationStore: lossless compact files, keys that separate options, whole-file writes."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import pytest
import torch

from torchtrack.observe import Observation, ObservationStore
from torchtrack.track.tracker import ObserveConfig


def _observation(dtype, quantised: bool = True) -> Observation:
    gen = torch.Generator().manual_seed(0)
    if quantised:       # the framework's edge maps are k / 255, foregrounds in {0, 0.5, 1}
        edges = torch.randint(0, 256, (2, 1, 96, 128), generator=gen).to(dtype) / 255
        foreground = torch.randint(0, 3, (2, 1, 96, 128), generator=gen).to(dtype) / 2
    else:
        edges = torch.rand(2, 1, 12, 16, generator=gen, dtype=dtype)
        foreground = torch.rand(2, 1, 12, 16, generator=gen, dtype=dtype)
    return Observation(edges=edges, foreground=foreground, image_size=(96, 128), index=3,
                       foreground_source="background")


@pytest.mark.parametrize("quantised", [True, False], ids=["uint8", "raw"])
def test_round_trip_is_bit_exact(tmp_path, dtype, quantised):
    store = ObservationStore(tmp_path / "s")
    obs = _observation(dtype, quantised)
    assert store.load(7) is None and 7 not in store
    store.save(7, obs, seconds=1.5)
    assert 7 in store and store.seconds(7) == 1.5
    back = store.load(7)
    for name in ("edges", "foreground"):
        a, b = getattr(obs, name), getattr(back, name)
        assert b.dtype == a.dtype and torch.equal(a, b)
    assert (back.image_size, back.index, back.foreground_source) == ((96, 128), 3, "background")
    assert store.load(7, index=0).index == 0        # the index in the sequence it is tracked in
    assert not list(store.folder.glob("*.tmp"))
    with pytest.raises(TypeError, match="expected an Observation"):
        store.save(8, {"edges": obs.edges})
    if quantised:   # kept as uint8: about a quarter (float32) or an eighth (float64) of the maps
        raw = sum(getattr(obs, n).numel() * getattr(obs, n).element_size() for n in ("edges", "foreground"))
        assert store.path(7).stat().st_size < raw / 2


def test_store_folder_depends_on_sequence_options_and_dtype(tmp_path):
    seq = SimpleNamespace(path=tmp_path / "walk", name="walk")
    key = lambda s, o, d: ObservationStore.for_sequence(tmp_path, s, o, d).folder  # noqa: E731
    base = key(seq, ObserveConfig(), torch.float32)
    assert base == key(seq, ObserveConfig(), torch.float32) and base.parent == tmp_path
    assert base.name.startswith("walk-")
    assert base != key(seq, dataclasses.replace(ObserveConfig(), edge_threshold=8.0), torch.float32)
    assert base != key(seq, ObserveConfig(), torch.float64)
    assert base != key(SimpleNamespace(path=tmp_path / "kick", name="walk"), ObserveConfig(), torch.float32)
    (tmp_path / "walk").mkdir()
    written = key(seq, ObserveConfig(), torch.float32)
    (tmp_path / "walk" / "sequence.yaml").write_text("num_frames: 3\n")
    rewritten = key(seq, ObserveConfig(), torch.float32)
    assert written != rewritten == key(seq, ObserveConfig(), torch.float32)
    (tmp_path / "walk" / "sequence.yaml").write_text("num_frames: 30\n")       # rendered again
    assert key(seq, ObserveConfig(), torch.float32) != rewritten
    with pytest.raises(ValueError, match="sequence.path"):
        key(SimpleNamespace(path=None, name="x"), ObserveConfig(), torch.float32)
