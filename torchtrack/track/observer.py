"""Frames to observations: the :class:`Observer` stage of :class:`~torchtrack.track.Tracker`.

It owns what turns a frame into the likelihood's :class:`~torchtrack.observe.Observation`: the
background model (learnt from a sequence's empty-scene plates, or estimated from its own frames
where it has none; fitted lazily, only when some frame has to be computed) and the optional
observation store (observations read from disk when there, written when computed).
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace

from torchtrack.observe import ObserveSettings

__all__ = ["Observer"]


class Observer:
    """The observation stage: background model and observation store of one tracker.

    Args:
        settings: :class:`~torchtrack.observe.ObserveSettings`.
        device, dtype: of the observations (the tracker's model's).
        observations: an :class:`~torchtrack.observe.ObservationStore`, a root folder for
            :meth:`~torchtrack.observe.ObservationStore.for_sequence`, or None (no store).
        fit: the callable that fits the background of a sequence when it is first needed
            (default :meth:`fit_background`; the tracker passes its own, so that it stays the
            one place that does).
        cameras: the rig, for the floor-shadow check (``settings.shadow_floor``; None: no check).
    """

    def __init__(self, settings: ObserveSettings, device, dtype, observations=None, fit=None, cameras=None):
        self.settings = settings
        #: the multi-view floor-shadow check passed to the background model (None: off)
        self.floor = None
        if settings.shadow_floor and cameras is not None:
            from torchtrack.observe.shadows import FloorShadows
            self.floor = FloorShadows(cameras, float(settings.floor_z_mm))
        self.device, self.dtype = device, dtype
        self.observations = observations
        #: the fitted background model (None: the frames' masks are used, or not fitted yet)
        self.background = None
        self._unfitted = None        # the sequence whose plates are fitted when first needed
        self._fit = self.fit_background if fit is None else fit

    def fit_background(self, sequence) -> None:
        """The background model of a sequence without masks: learnt from its empty-scene plates, or
        estimated from its own frames where it has none."""
        from torchtrack.observe import BackgroundModel
        self._unfitted = None
        oc = self.settings
        if sequence.has_masks:
            self.background = None
            return
        if sequence.background is None:
            from torchtrack.observe.plate import RecordingBackground
            whole = sequence.whole()        # sampled over the whole recording, not only the frames tracked
            n = RecordingBackground.sample_count(whole, oc.plate)
            print(f"background: no empty-scene plates, estimating it from {n} frames of the recording",
                  file=sys.stderr)
            self.background = RecordingBackground.from_sequence(whole, oc.plate, device=self.device,
                                                                dtype=self.dtype)
            return
        plates = sequence.background
        n = len(plates) if oc.background_frames <= 0 else min(oc.background_frames, len(plates))
        if oc.background_model == "median":
            from torchtrack.observe.plate import RecordingBackground
            settings = replace(oc.plate, morph_kernel=oc.morph_kernel, close_kernel=oc.close_kernel,
                               fill_holes=oc.fill_holes, keep_largest=oc.keep_largest, shadows=oc.shadows)
            self.background = RecordingBackground.from_plates(plates[:n], settings, device=self.device,
                                                              dtype=self.dtype)
            return
        model = BackgroundModel.from_settings(oc)
        model.fit(plates[t].images.to(device=self.device, dtype=self.dtype) for t in range(n))
        self.background = model

    def observe(self, frame):
        """The :class:`~torchtrack.observe.Observation` of ``frame`` (its masks, or the background
        model's foreground, fitted first where a sequence is waiting for it)."""
        from torchtrack.observe import observe
        if frame.masks is None and self.background is None and self._unfitted is not None:
            self._fit(self._unfitted)
        if frame.masks is None and self.background is None:
            raise ValueError("frame has no masks and no background model was fitted: the sequence "
                             "needs masks or empty-scene plates (Tracker.fit_background)")
        oc = self.settings
        return observe(frame.to(device=self.device, dtype=self.dtype), self.background,
                       edge_threshold=oc.edge_threshold, exact_edges=oc.exact_edges, edge_gate=oc.edge_gate,
                       floor=self.floor)

    def store_for(self, sequence):
        """The :class:`~torchtrack.observe.ObservationStore` of ``sequence`` (None: no store).
        Until a background model is fitted, :meth:`observe` fits one from ``sequence``'s plates
        when a frame first has to be computed."""
        if self.background is None and self._unfitted is None:
            self._unfitted = sequence
        store = self.observations
        if store is not None and not hasattr(store, "load"):
            from torchtrack.observe import ObservationStore
            store = ObservationStore.for_sequence(store, sequence, self.settings, self.dtype)
        return store

    def observation(self, sequence, t: int, store, compute=None):
        """Frame ``t``'s observation: read from ``store``, or computed by ``compute(frame)``
        (default :meth:`observe`) and written to it."""
        compute = self.observe if compute is None else compute
        if store is None:
            return compute(sequence[t])
        number = sequence.frame_numbers[t]
        found = store.load(number, device=self.device, index=t)
        if found is None:
            t0 = time.perf_counter()
            found = compute(sequence[t])
            store.save(number, found, seconds=time.perf_counter() - t0)
        return found
