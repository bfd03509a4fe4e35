"""The framework's edge + silhouette likelihood as a batched cost on particles.

Beside it, the cone model's silhouettes: :mod:`.render` (the soft rasteriser, hard masks at
``tau=0``), :mod:`.sdf` (signed distances to the projected outlines) and
:mod:`.silhouette_metrics` (IoU, the two-way error, mask pooling).
"""
from . import op  # noqa: F401  (registers the torchtrack:: operators)
from .cost import BACKENDS, CostTerms, PoseCost, lookup_bilinear, lookup_nearest
from .settings import FRAMEWORK_LIKELIHOOD, LikelihoodSettings
from .samples import SampleSet, edge_samples, sample_points, silhouette_samples
from .trapezoids import cone_trapezoids, guard_trapezoids, trapezoid_corners_world

__all__ = ["BACKENDS", "CostTerms", "FRAMEWORK_LIKELIHOOD", "LikelihoodSettings", "PoseCost", "SampleSet", "cone_trapezoids", "edge_samples", "guard_trapezoids",
           "lookup_bilinear", "lookup_nearest", "sample_points", "silhouette_samples",
           "trapezoid_corners_world"]
