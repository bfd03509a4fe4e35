"""`ObserveSettings`: how a frame becomes an observation (edge map and foreground)."""
from __future__ import annotations

from dataclasses import dataclass

from torchtrack.observe.detector import DetectorSettings
from torchtrack.observe.plate import PlateSettings

#: The background models of sequences with empty-scene plates (see :class:`ObserveSettings`).
BACKGROUND_MODELS = ("mixture", "median")


@dataclass(frozen=True)
class ObserveSettings:
    """Observation options: the edge map, and the background model used where a frame has no masks.

    Without masks, the foreground comes from a model learnt from the sequence's empty-scene
    plates: by default the per-pixel Gaussian mixture (:class:`~torchtrack.observe.BackgroundModel`,
    whose defaults are these), or with ``background_model="median"`` the plates' per-pixel
    median and noise level (:class:`~torchtrack.observe.plate.RecordingBackground`: one colour
    a pixel, several times faster, for a static background);
    a sequence with neither masks nor plates (an ordinary recording) gets a background
    estimated from its own frames (:class:`~torchtrack.observe.plate.RecordingBackground`,
    settings ``plate``).

    Attributes:
        edge_threshold: gradient magnitude below which the edge map is 0 (the framework's 16).
        exact_edges: bit-exact framework edge maps (False: kornia's filters).
        background_model: ``"mixture"`` (the exact mixture model) or ``"median"`` (the fast
            single-colour model; its threshold, noise levels and shadow test are ``plate``'s).
        background_components: Gaussians per pixel of the mixture model.
        background_frames: empty-scene plates learnt from (0: all of the sequence's).
        morph_kernel: opening kernel: removes speckle, keeps thin limbs.
        close_kernel: closing kernel: bridges gaps in the foreground.
        fill_holes: fill enclosed holes (a shirt that matches the wall leaves holes).
        keep_largest: foreground blobs kept per view (one person; 0: all).
        shadows: shadow test on foreground pixels.
        shadow_value: foreground value of pixels only the shadow test removes (ambiguous).
        shadow_floor: a pixel the shadow test removes stays foreground unless the other views
            agree it is a shadow on the floor (:mod:`torchtrack.observe.shadows`; needs the
            world z axis up). False: the per-pixel test alone.
        floor_z_mm: height of the floor plane (world z, mm) for ``shadow_floor``.
        edge_gate: > 0: edges kept only this many pixels around the foreground (0: all edges).
        plate: background of a recording without plates.
        detector: the 2D keypoint detector (:mod:`torchtrack.observe.detector`; ``auto``: on for
            recordings given as videos where MediaPipe is installed, else off).
    """

    edge_threshold: float = 16.0
    exact_edges: bool = True
    background_model: str = "mixture"
    background_components: int = 5
    background_frames: int = 0
    morph_kernel: int = 3
    close_kernel: int = 7
    fill_holes: bool = True
    keep_largest: int = 1
    shadows: bool = True
    shadow_value: float = 0.5
    shadow_floor: bool = True
    floor_z_mm: float = 0.0
    edge_gate: int = 0
    plate: PlateSettings = PlateSettings()
    detector: DetectorSettings = DetectorSettings()

    def __post_init__(self):
        if self.background_model not in BACKGROUND_MODELS:
            raise ValueError(f"observe.background_model: expected one of {', '.join(BACKGROUND_MODELS)}, "
                             f"got {self.background_model!r}")
