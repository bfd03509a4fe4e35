"""Mocap -> placed, fitted, rendered multi-view sequence in torchtrack's own layout.

`synthesize` is what `python -m torchtrack.synth` runs:

1. `place_motion`: the motion is moved (not turned) so that the centre of the bounding box of
   its pelvis's ground-plane path is at x = y = 0 and it stands on the floor z = 0. The floor
   height is the lowest sole point over the whole motion: the lowest heel / toe point where
   the skeleton names such points (they lie on the sole), else the lowest ankle minus the
   ankle height (`person.ANKLE_HEIGHT_MM` times the subject's scale).
2. The tracker's body shape is fitted to the subject (`fit_body_shape`, lengths from the
   mocap, radii from the rendered body via `cone_radii`), and its oracle poses
   (`fit_pose`): the best the cone model can do on this motion.
3. Every frame is rendered into V views; empty-scene plates come first (background/), then
   the frames (images/, no masks: a tracker must make its own silhouettes), their true person
   masks under ground_truth/masks/, and the 15 mocap joints as ground truth.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchtrack.body import BodyShape
from torchtrack.body.fit import fit_body_shape, fit_pose
from torchtrack.cameras import Cameras
from torchtrack.experiments.mocap import Motion
from torchtrack.experiments.synthetic.person import BodyPrimitives, body_primitives, foot_points, subject_scale
from torchtrack.experiments.synthetic.render import RenderSettings, SceneRenderer
from torchtrack.experiments.synthetic.rig import default_rig, distance_rig
from torchtrack.experiments.synthetic.scene import Room, default_room
from torchtrack.data.writer import SequenceWriter

__all__ = ["place_motion", "floor_height", "cone_radii", "synthesize"]


def floor_height(motion: Motion) -> float:
    """The motion's floor z in mm: its lowest sole point over all frames (see the module doc)."""
    s = subject_scale(motion.joints)
    heel, toe = foot_points(motion, s)
    return float(torch.minimum(heel[..., 2].min(), toe[..., 2].min()))


def _mask_heights(masks: torch.Tensor) -> torch.Tensor:
    """[V] height in pixels of each view's mask's bounding box (0 where empty), from [V, 1, H, W]."""
    rows = (masks[:, 0] > 0.5).any(-1)                                       # [V, H]
    H = rows.shape[-1]
    idx = torch.arange(H, device=rows.device)
    top = torch.where(rows, idx, H).amin(-1)
    bottom = torch.where(rows, idx, -1).amax(-1)
    return (bottom - top + 1).clamp(min=0).double().cpu()


def place_motion(motion: Motion) -> Motion:
    """The motion centred in the room and standing on the floor z = 0 (module docstring, 1.)."""
    if len(motion) == 0:
        raise ValueError("place_motion: expected a motion with at least one frame, got 0")
    pelvis = motion.joint("pelvis")[:, :2]
    centre = 0.5 * (pelvis.min(dim=0).values + pelvis.max(dim=0).values)
    offset = torch.stack((-centre[0], -centre[1], pelvis.new_tensor(-floor_height(motion))))
    return motion.translated(offset)


def cone_radii(body: BodyPrimitives) -> dict[str, tuple[float, float]]:
    """The rendered body's radii for the tracker's cones (for `fit_body_shape(radii=...)`).

    Limbs take their capsule's radius at both ends (the rendered limbs do not taper). The
    torso takes, at the pelvis and at the thorax, the radius whose elliptical cross-section
    (with the default x/y scales) has the area of the pelvis / chest ellipsoid's horizontal
    section; the head likewise from the head ellipsoid.
    """
    r = dict(zip(("l_thigh", "l_shin", "r_thigh", "r_shin", "l_upper_arm", "l_forearm",
                  "r_upper_arm", "r_forearm"), body.capsule_radius[:8].tolist()))
    scales = BodyShape.default().limbs[:, 2:]  # [10, 2]
    ell = body.ellipsoid_radii.double().cpu()  # chest, waist, pelvis, head: (fwd, lat, up)

    def area_radius(e: torch.Tensor, cone: int) -> float:
        return float(torch.sqrt(e[0] * e[1] / (scales[cone, 0] * scales[cone, 1])))

    torso = (area_radius(ell[2], 0), area_radius(ell[0], 0))
    head = area_radius(ell[3], 9)
    return {
        "torso": torso, "head": (head, head),
        "l_thigh": (r["l_thigh"],) * 2, "l_calf": (r["l_shin"],) * 2,
        "r_thigh": (r["r_thigh"],) * 2, "r_calf": (r["r_shin"],) * 2,
        "l_upper_arm": (r["l_upper_arm"],) * 2, "l_lower_arm": (r["l_forearm"],) * 2,
        "r_upper_arm": (r["r_upper_arm"],) * 2, "r_lower_arm": (r["r_forearm"],) * 2,
    }


def synthesize(motion: Motion, out: str | Path, *, views: int = 4,
               size: tuple[int, int] = (640, 480), seed: int = 0, background_frames: int = 20,
               cameras: Cameras | None = None, room: Room | None = None,
               settings: RenderSettings | None = None, dtype: torch.dtype = torch.float32,
               device: torch.device | str | None = None, overwrite: bool = False,
               progress: bool = True, source: str = "", distance_mm: float | None = None,
               fov_deg: float = 65.0) -> Path:
    """Render a motion into a synthetic multi-view sequence folder.

    Args:
        motion: the (resampled, sliced) motion in any placement; it is placed by `place_motion`.
        out: the sequence folder to write.
        views, size: the default rig's views and (width, height), unless `cameras` is given.
        seed: seeds the noise and lighting jitter (same seed -> identical files).
        background_frames: K empty-scene plates written under background/.
        cameras: a rig of your own (world Z up, mm, the room centred at the origin).
        room, settings: the scene and the renderer's settings (defaults when None).
        dtype, device: of the rendering (the saved calibration keeps the cameras' precision).
        overwrite: replace an existing sequence in `out`.
        progress: show a tqdm progress bar.
        source: where the motion came from (stored in the metadata).
        distance_mm: where `cameras` is None: the corner cameras stand this far from the room's
            centre at 1 m height (:func:`~torchtrack.experiments.synthetic.rig.distance_rig`; the
            room, and its furniture, move with them); None: the default rig (about 3.58 m).
        fov_deg: the default rig's horizontal field of view (a narrower one makes the person
            taller in the images).

    The metadata (`sequence.yaml`, `synthetic`) records the corner cameras' distance and the
    person's height in pixels (the true masks' bounding boxes: median and range over views and
    frames).

    Returns:
        The sequence folder; `torchtrack.data.load_sequence(out)` reads it.
    """
    if len(motion) == 0:
        raise ValueError("synthesize: the motion has no frames")
    if not (isinstance(background_frames, int) and background_frames >= 0):
        raise ValueError(f"synthesize: expected background_frames >= 0, got {background_frames!r}")
    placed = place_motion(motion)
    room_size = None
    if cameras is not None:
        cams = cameras
    elif distance_mm is not None:
        cams, room_size = distance_rig(views, size, distance_mm=distance_mm, fov_deg=fov_deg)
        if room is None:
            room = default_room(size_mm=room_size)
    else:
        cams = default_rig(views, size, fov_deg=fov_deg)
    render_cams = cams.to(device=device, dtype=dtype)
    renderer = SceneRenderer(render_cams, room=room, settings=settings)
    body = body_primitives(placed)
    shape = fit_body_shape(placed, radii=cone_radii(body))
    fit = fit_pose(shape, placed.joints, return_residual=True)
    body = body.to(device=render_cams.device, dtype=dtype)

    out = Path(out)
    writer = SequenceWriter(out, cams, placed.fps, name=motion.name or out.name, overwrite=overwrite)
    gt = out / "ground_truth"
    gt.mkdir(parents=True, exist_ok=True)
    np.save(gt / "oracle_poses.npy", fit.poses.detach().cpu().numpy().astype(np.float64))
    np.save(gt / "oracle_residual.npy", fit.residual.detach().cpu().numpy().astype(np.float64))
    for k in range(background_frames):
        writer.write_background(renderer.render_background(k, seed))
    frames = range(len(placed))
    if progress:
        from tqdm import tqdm
        frames = tqdm(frames, desc=f"rendering {out.name}", unit="frame")
    heights = []
    for t in frames:
        frame = renderer.render(body.frame(t), t, seed)
        # the true masks first: a render stopped between the two leaves a frame count that only
        # counts frames whose masks are on disk
        writer.write_ground_truth_masks(frame.masks)
        writer.write_frame(frame.images)
        heights.append(_mask_heights(frame.masks))
    residual = fit.residual.double()
    st = renderer.settings
    tall = torch.cat(heights)
    tall = tall[tall > 0]
    centres = cams.centres.double().cpu()
    target = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    writer.close(
        ground_truth=placed.joints, body_shape=shape, initial_pose=fit.poses[0],
        synthetic={
            "source": str(source), "motion": motion.name, "seed": int(seed),
            "frames": len(placed), "fps": float(placed.fps),
            "subject_scale": float(body.scale),
            "placement_mm": [float(v) for v in (placed.joints[0, 0] - motion.joints[0, 0]).tolist()],
            "oracle_poses": "ground_truth/oracle_poses.npy",
            "oracle_residual": "ground_truth/oracle_residual.npy",
            "oracle_residual_mm": {"mean": float(residual.mean()), "max": float(residual.max())},
            "camera_distance_mm": [round(float(d), 1) for d in (centres - target).norm(dim=1).tolist()],
            "room_size_mm": None if room_size is None else round(float(room_size), 1),
            "fov_deg": float(fov_deg),
            "subject_height_px": ({"median": float(tall.median()), "min": float(tall.min()),
                                   "max": float(tall.max())} if tall.numel() else None),
            "render": {"noise_std": st.noise_std, "gain_jitter": st.gain_jitter,
                       "colour_jitter": st.colour_jitter, "shadow": st.shadow,
                       "blur_sigma": st.blur_sigma, "light_direction": list(st.light_direction)},
            "renderer": "torchtrack.experiments.synthetic (capsules and ellipsoids, not the cone model)",
        },
    )
    return out
