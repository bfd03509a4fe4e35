"""The tracker's observation stage on its own: masks, lazy background fit, the store."""
from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from shared_data import shared_path
from torchtrack.data import load_sequence
from torchtrack.observe import ObservationStore, ObserveSettings
from torchtrack.track.observer import Observer


@pytest.fixture(scope="module")
def brown():
    return load_sequence(shared_path("golden", "brown_layout"))


def test_masks_need_no_background_and_a_maskless_frame_says_what_is_missing(brown):
    observer = Observer(ObserveSettings(), torch.device("cpu"), torch.float32)
    obs = observer.observe(brown[0])
    assert obs.foreground_source == "masks" and obs.edges.dtype == torch.float32
    with pytest.raises(ValueError, match="no masks and no background model was fitted"):
        observer.observe(replace(brown[0], masks=None))


def test_the_background_is_fitted_once_and_only_when_a_frame_is_computed(brown, tmp_path):
    fits = []
    observer = Observer(ObserveSettings(), torch.device("cpu"), torch.float32, fit=fits.append)
    store = ObservationStore(tmp_path / "store")
    assert observer.store_for(brown) is None                  # no store given: None, the sequence remembered
    observer.observations = store
    assert observer.store_for(brown) is store
    computed = []
    first = observer.observation(brown, 0, store, compute=lambda f: computed.append(f) or observer.observe(f))
    again = observer.observation(brown, 0, store, compute=lambda f: computed.append(f) or observer.observe(f))
    assert len(computed) == 1 and torch.equal(first.edges, again.edges)     # the second one read from the store
    assert fits == []                                                       # the frame had masks: nothing fitted
    with pytest.raises(ValueError, match="no background model"):           # the fit hook fitted nothing
        observer.observe(replace(brown[0], masks=None))
    assert fits == [brown]
