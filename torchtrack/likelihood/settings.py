"""`LikelihoodSettings`: the options of :class:`~torchtrack.likelihood.PoseCost`, with the
defaults the tracker uses; :data:`FRAMEWORK_LIKELIHOOD` is the framework's likelihood exactly."""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


def check_likelihood_options(*, edge_step: float, silhouette_step: float, min_segments: int,
                             invalid_penalty: float, bidirectional_weight: float, coverage_points: int,
                             render_tau: float, limit_weight: float, where: str = "PoseCost: ") -> None:
    """Raises ValueError naming the first option out of its range: the sample steps (pixels)
    and ``render_tau`` > 0, ``min_segments`` and ``coverage_points`` >= 1, the weights and the
    penalty >= 0, all finite."""
    for name, value in (("edge_step", edge_step), ("silhouette_step", silhouette_step), ("render_tau", render_tau)):
        if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
            raise ValueError(f"{where}{name} must be a finite number of pixels > 0, got {value!r}")
    for name, value in (("min_segments", min_segments), ("coverage_points", coverage_points)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise ValueError(f"{where}{name} must be an integer >= 1, got {value!r}")
    for name, value in (("invalid_penalty", invalid_penalty), ("bidirectional_weight", bidirectional_weight),
                        ("limit_weight", limit_weight)):
        if not (isinstance(value, numbers.Real) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{where}{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class LikelihoodSettings:
    """The options of :class:`~torchtrack.likelihood.PoseCost` (each documented there).

    The defaults are the likelihood the tracker uses: the framework's edge + silhouette cost
    plus the two-way silhouette term at weight 3, because with the one-way term alone a limb
    hidden inside the torso's silhouette costs as little as the right one and the arms drift
    into the torso. :data:`FRAMEWORK_LIKELIHOOD` (``bidirectional_weight=0``) is the framework's
    likelihood exactly (:meth:`PoseCost.framework <torchtrack.likelihood.PoseCost.framework>`).

    Attributes:
        edge_step, silhouette_step: sample spacing in pixels (the framework's 5 and 10).
        min_segments: minimum segments per side / grid direction (the framework's 4).
        lookup: ``"nearest"`` (the framework's rounding) or ``"bilinear"`` (smooth).
        reject_invalid: apply the framework's geometry test (forearms against the torso, shins
            against each other).
        invalid_penalty: added to the cost of a pose failing that test (the cost is <= 2).
        invalid_mode: ``"soft"`` (a penalty on the penetration depth, so that real poses, whose
            limbs touch, stay reachable) or ``"hard"`` (the framework's test: a flat penalty on
            every failing pose). Soft needs the two-way term: without it a forearm can sink
            into the torso at no cost, so :data:`FRAMEWORK_LIKELIHOOD` keeps the hard test.
        invalid_tolerance_mm, invalid_scale_mm: penetration the soft mode tolerates, and its scale.
        bidirectional_weight: weight of the two-way silhouette term (0: the framework's one-way
            likelihood); it charges the foreground the model leaves uncovered.
        coverage_points: foreground pixels per view at which the two-way term is evaluated.
        render_tau: softness in pixels of the two-way term's rasterisation.
        limit_weight: weight of the joint-limit penalty (0: off, as in the framework).
        keypoint_weight: weight of the 2D keypoint term (:mod:`~torchtrack.likelihood.keypoints`),
            used where the observation holds a detector's keypoints (0: off).
        keypoint_scale_mm: the keypoint term's robust scale: a joint this far from its
            detection (at its depth) costs half of a joint far off.
        compile: ``torch.compile`` the torch path (off: compile time).
    """

    edge_step: float = 5.0
    silhouette_step: float = 10.0
    min_segments: int = 4
    lookup: str = "nearest"
    reject_invalid: bool = True
    invalid_penalty: float = 10.0
    invalid_mode: str = "soft"
    invalid_tolerance_mm: float = 50.0
    invalid_scale_mm: float = 20.0
    bidirectional_weight: float = 3.0
    coverage_points: int = 192
    render_tau: float = 2.0
    limit_weight: float = 0.0
    keypoint_weight: float = 1.0
    keypoint_scale_mm: float = 50.0
    compile: bool = False

    def __post_init__(self):   # the ranges PoseCost accepts, checked when the settings are made
        check_likelihood_options(**{k: getattr(self, k) for k in (
            "edge_step", "silhouette_step", "min_segments", "invalid_penalty", "bidirectional_weight",
            "coverage_points", "render_tau", "limit_weight")}, where="")
        if not (math.isfinite(self.keypoint_weight) and self.keypoint_weight >= 0):
            raise ValueError(f"keypoint_weight must be finite and >= 0, got {self.keypoint_weight}")
        if not (math.isfinite(self.keypoint_scale_mm) and self.keypoint_scale_mm > 0):
            raise ValueError(f"keypoint_scale_mm must be finite and > 0, got {self.keypoint_scale_mm}")


#: The framework's likelihood exactly: its steps, lookup and hard geometry test, no two-way term.
FRAMEWORK_LIKELIHOOD = LikelihoodSettings(bidirectional_weight=0.0, invalid_mode="hard", keypoint_weight=0.0)
