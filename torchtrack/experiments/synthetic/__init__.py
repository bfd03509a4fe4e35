"""Synthetic multi-view benchmark: real mocap drawn by calibrated cameras.

- `default_rig`: V cameras around a 5 x 5 m room, barrel distortion like the Brown cameras.
- `default_room` / `Room`: a textured room with clutter, traced analytically.
- `body_primitives`: the rendered person (capsules and ellipsoids, not the tracker's cones).
- `SceneRenderer`: ray-cast rendering of frames, masks and empty-scene plates.
- `synthesize`: mocap -> placed, fitted, rendered sequence on disk (`python -m torchtrack.synth`).
"""
from torchtrack.experiments.synthetic.person import (BodyPrimitives, Material, body_primitives, foot_points,
                                              subject_scale)
from torchtrack.experiments.synthetic.render import RenderedFrame, RenderSettings, SceneRenderer
from torchtrack.experiments.synthetic.rig import default_rig, look_at
from torchtrack.experiments.synthetic.scene import Room, RoomHit, default_room, trace_room
from torchtrack.experiments.synthetic.pipeline import cone_radii, floor_height, place_motion, synthesize

__all__ = [
    "BodyPrimitives", "Material", "body_primitives", "foot_points", "subject_scale",
    "RenderedFrame", "RenderSettings", "SceneRenderer", "default_rig", "look_at", "Room",
    "RoomHit", "default_room", "trace_room", "cone_radii", "floor_height", "place_motion",
    "synthesize",
]
