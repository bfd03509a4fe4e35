"""The 2D keypoint detector (torchtrack.observe.detector) and the person's cut (track.detect)."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from tests.made_runs import ring_cameras
from tests.shared_data import shared_path
from torchtrack.body import JOINT_NAMES
from torchtrack.observe.detector import DetectorSettings, detector_available, person_boxes

needs_mediapipe = pytest.mark.skipif(not detector_available(),
                                     reason="MediaPipe is not installed (pip install mediapipe==0.10.14, Python 3.8-3.12)")

LIMBS = [JOINT_NAMES.index(n) for n in ("l_elbow", "l_wrist", "r_elbow", "r_wrist",
                                        "l_knee", "l_ankle", "r_knee", "r_ankle")]


@pytest.mark.parametrize("field, value", [("name", "openpose"), ("min_confidence", 1.0), ("margin", -0.1),
                                          ("min_crop", 10)])
def test_settings_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=f"DetectorSettings.{field}"):
        DetectorSettings(**{field: value})


def test_person_boxes_cover_the_person_and_grey_out_the_other():
    cameras = ring_cameras(3, size=(320, 240))
    person = torch.tensor([[0.0, 0.0, z] for z in range(100, 1800, 100)], dtype=torch.float64)
    other = person + torch.tensor([900.0, 0.0, 0.0], dtype=torch.float64)
    boxes, keep = person_boxes(person, cameras, (240, 320), others=other)
    uv = cameras.project(person[None]).uv[:, 0]
    uv_other = cameras.project(other[None]).uv[:, 0]
    for v in range(3):
        x0, y0, x1, y1 = boxes[v].tolist()
        assert x0 <= float(uv[v, :, 0].min()) and float(uv[v, :, 0].max()) <= x1
        assert y0 <= float(uv[v, :, 1].min()) and float(uv[v, :, 1].max()) <= y1
        col, row = uv[v].round().long().T
        assert bool(keep[v, row.clamp(0, 239), col.clamp(0, 319)].all())      # the person is kept
        # where the other person is not in front of this one, their pixels are greyed out
        col, row = uv_other[v].round().long().T
        apart = (uv_other[v, :, 0] - uv[v, :, 0]).abs() > 40
        inside = (col >= 0) & (col < 320) & (row >= 0) & (row < 240) & apart
        if bool(inside.any()):
            assert not bool(keep[v, row[inside], col[inside]].any())


@needs_mediapipe
@pytest.mark.slow
def test_detections_of_the_man_on_a_real_frame_triangulate_near_the_reference():
    """Pose2Sim's demo, frame 0 at a quarter of the resolution: the man is cut out by his visual
    hull (the woman beside him greyed out), detected in each view and triangulated; his limbs
    land near the reference keypoints."""
    from torchtrack.cameras.triangulate import triangulate
    from torchtrack.data.recording import load_recording
    from torchtrack.observe.detector import PoseDetector
    from torchtrack.track.detect import detect_person
    from torchtrack.track.locate import locate_person, scene_centre
    from torchtrack.track.observer import Observer
    from torchtrack.track.start import keypoint_joints
    from torchtrack.observe.settings import ObserveSettings
    from torchtrack.observe.plate import PlateSettings

    root = shared_path("multiview", "pose2sim_multi")
    sequence = load_recording(root / "videos", root / "calibration" / "Calib.qca.txt", scale=0.25)[0:1]
    cameras = sequence.cameras
    observer = Observer(ObserveSettings(edge_gate=6, plate=PlateSettings(samples=16)), torch.device("cpu"),
                        torch.float64, None, cameras=cameras)
    observer.fit_background(sequence)
    frame = sequence[0]
    observation = observer.observe(frame)
    location = locate_person(observation.foreground, cameras, misses=1, near=scene_centre(cameras),
                             half_extent_mm=2500.0)
    assert location.found
    detector = PoseDetector()
    observed = detect_person(detector, observation, frame.images, cameras, location)
    assert observed.keypoints.shape == (4, 15, 3)
    points, _ = triangulate(cameras, observed.keypoints)
    reference = keypoint_joints(root / "reference" / "man_0-100.trc", [0])[0]
    errors = (points[LIMBS] - reference[LIMBS]).norm(dim=-1)
    assert bool(torch.isfinite(errors).all())
    assert float(errors.mean()) < 80.0, errors


class _FakeDetector:
    """Answers every view with the same joints and a mask of the box's left half; records the boxes."""

    def __init__(self):
        self.boxes = None

    def detect(self, images, boxes, regions=None):
        V, _, H, W = images.shape
        self.boxes = boxes.clone()
        keypoints = torch.zeros(V, 15, 3, dtype=torch.float64)
        keypoints[:, :, :2] = 10.0
        keypoints[:, :, 2] = 0.9
        masks = torch.zeros(V, 1, H, W)
        masks[..., : W // 2] = 1.0
        return keypoints, masks


def _observation(V, H, W, source):
    from torchtrack.observe.observation import Observation
    return Observation(edges=torch.zeros(V, 1, H, W), foreground=torch.zeros(V, 1, H, W), image_size=(H, W),
                       foreground_source=source)


def test_the_person_mask_is_added_to_an_estimated_foreground_only():
    from torchtrack.track.detect import detect_person

    cameras = ring_cameras(3, size=(32, 24))
    images = torch.rand(3, 3, 24, 32)
    joints = torch.tensor([[0.0, 0.0, 1000.0]] * 15, dtype=torch.float64) + torch.randn(15, 3).double() * 50
    estimated = detect_person(_FakeDetector(), _observation(3, 24, 32, "background"), images, cameras, None, joints)
    assert estimated.keypoints.shape == (3, 15, 3)
    assert float(estimated.foreground[..., :16].min()) == 1.0 and float(estimated.foreground[..., 16:].max()) == 0.0
    given = detect_person(_FakeDetector(), _observation(3, 24, 32, "masks"), images, cameras, None, joints)
    assert float(given.foreground.max()) == 0.0 and given.keypoints is not None   # the user's masks as given


def test_nobody_placed_means_every_view_whole():
    from torchtrack.track.detect import detect_person

    cameras = ring_cameras(3, size=(32, 24))
    detector = _FakeDetector()
    detect_person(detector, _observation(3, 24, 32, "background"), torch.rand(3, 3, 24, 32), cameras, None, None)
    assert detector.boxes.tolist() == [[0.0, 0.0, 32.0, 24.0]] * 3


def test_a_cut_showing_nobody_is_retried_in_the_whole_views():
    from types import SimpleNamespace

    from torchtrack.body import BodyModel, BodyShape, canonical_pose
    from torchtrack.observe.settings import ObserveSettings
    from torchtrack.track import Tracker, make_optimiser
    from torchtrack.track.detect import tracked_keypoints

    class OnlyWhole(_FakeDetector):
        """Finds the person only in a whole view (as where the last pose is far off)."""

        def __init__(self):
            super().__init__()
            self.calls = []

        def detect(self, images, boxes, regions=None):
            keypoints, masks = super().detect(images, boxes, regions)
            whole = bool((boxes == torch.tensor([0.0, 0.0, 32.0, 24.0], dtype=boxes.dtype)).all())
            self.calls.append(whole)
            return (keypoints if whole else keypoints * 0), masks

    cameras = ring_cameras(3, size=(32, 24))
    tracker = Tracker(BodyModel(BodyShape.default()).double(), cameras, make_optimiser("hpso"),
                      observe_config=ObserveSettings(detector=DetectorSettings(name="mediapipe")))
    tracker.detector = OnlyWhole()
    sequence = [SimpleNamespace(images=torch.rand(3, 3, 24, 32))]
    pose = canonical_pose(tracker.model.shape, translation=torch.tensor([0.0, 0.0, 950.0]), dtype=torch.float64)
    found = tracked_keypoints(tracker, _observation(3, 24, 32, "background"), sequence, 0, previous_pose=pose)
    assert tracker.detector.calls == [False, True]
    assert float(found.keypoints[..., 2].min()) == pytest.approx(0.9)


class _PeopleDetector:
    """Sees the people whose every joint projects inside a view's box and kept pixels, and answers
    with the one nearest the box's centre (exact joints, no head top, as BlazePose); no mask."""

    def __init__(self, cameras, people):
        self.cameras, self.people = cameras, people

    def detect(self, images, boxes, regions=None):
        V, _, H, W = images.shape
        keypoints = torch.zeros(V, 15, 3, dtype=torch.float64)
        nearest = torch.full((V,), float("inf"), dtype=torch.float64)
        for joints in self.people:
            uv = self.cameras.project(joints[None]).uv[:, 0]                       # [V, 15, 2]
            for v in range(V):
                x0, y0, x1, y1 = boxes[v].tolist()
                inside = ((uv[v, :, 0] >= x0) & (uv[v, :, 0] < x1) & (uv[v, :, 1] >= y0) & (uv[v, :, 1] < y1)).all()
                if regions is not None and bool(inside):
                    col, row = uv[v, :, 0].long().clamp(0, W - 1), uv[v, :, 1].long().clamp(0, H - 1)
                    inside = regions[v, row, col].all()
                off = float((uv[v].mean(0) - uv.new_tensor([x0 + x1, y0 + y1]) / 2).norm())
                if bool(inside) and off < float(nearest[v]):
                    keypoints[v, :, :2], keypoints[v, :, 2], nearest[v] = uv[v], 0.9, off
        keypoints[:, 2, 2] = 0.0
        return keypoints, None


def _two_people_scene(person: int = 0):
    """A tracker on 4 ring cameras, a phantom hull part at the scene centre that holds nobody, and
    two people standing 0.9 m and 1.8 m from it whom the foreground does not show."""
    from torchtrack.body import BodyModel, BodyShape, canonical_pose
    from torchtrack.observe.settings import ObserveSettings
    from torchtrack.track import Tracker, TrackerConfig, make_optimiser

    cameras = ring_cameras(4, size=(320, 240))
    model = BodyModel(BodyShape.default()).double()
    people = [model(canonical_pose(model.shape, heading=h, translation=torch.tensor([x, y, 950.0]),
                                   dtype=torch.float64)[None]).joints[0]
              for h, x, y in ((0.3, 900.0, 0.0), (1.2, -1300.0, 1300.0))]
    tracker = Tracker(model, cameras, make_optimiser("hpso"), config=TrackerConfig(person=person),
                      observe_config=ObserveSettings(detector=DetectorSettings(name="mediapipe")))
    tracker.detector = _PeopleDetector(cameras, people)
    observation = _observation(4, 240, 320, "background")
    phantom = torch.stack(torch.meshgrid(torch.linspace(-150, 150, 7), torch.linspace(-150, 150, 7),
                                         torch.linspace(0, 1700, 35), indexing="ij"), -1).reshape(1, -1, 3).double()
    uv = cameras.project(phantom).uv.round().long()
    for v in range(4):
        observation.foreground[v, 0, uv[v, 0, :, 1].clamp(0, 239), uv[v, 0, :, 0].clamp(0, 319)] = 1.0
    from torchtrack.observe.background import dilate
    observation = dataclasses.replace(observation, foreground=dilate(observation.foreground, 3))
    return tracker, observation, people


def test_the_first_person_is_the_nearest_one_the_detector_confirms():
    """The hull's only part is a phantom (the detector finds nobody in its cut); the people the
    foreground misses are found in cuts of the floor around the scene centre, nearest first, and
    ``person`` = 1 chooses the second nearest."""
    from types import SimpleNamespace

    from torchtrack.track.detect import first_person

    sequence = [SimpleNamespace(images=torch.rand(4, 3, 240, 320))]
    for person in (0, 1):
        tracker, observation, people = _two_people_scene(person)
        assert tracker.locate(observation).found                       # the phantom, nearest the centre
        found, location = first_person(tracker, observation, sequence, 0)
        assert location.found
        wanted = people[person][[j for j in range(15) if j != 2]].mean(0)
        assert float((location.centre[:2] - wanted[:2]).norm()) < 200.0, (person, location.centre)
        assert found.keypoints is not None and float(found.keypoints[..., 2].max()) == pytest.approx(0.9)
    # without a detector: the hull's part, as the silhouettes alone see it
    tracker.observe_config = dataclasses.replace(tracker.observe_config, detector=DetectorSettings(name="none"))
    _, location = first_person(tracker, observation, sequence, 0)
    assert location.found and float(location.centre[:2].norm()) < 100.0


def test_an_empty_frame_costs_few_cuts():
    """With nobody in any view, the first person's search cuts the hull's part, the whole views
    and the floor's nearest ring only (not all 5 rings), and returns the hull part."""
    from types import SimpleNamespace

    from torchtrack.track.detect import CANDIDATES, RING_MM, first_person, floor_cuts

    tracker, observation, _ = _two_people_scene()
    tracker.detector.people = []
    calls = []
    detect = tracker.detector.detect
    tracker.detector.detect = lambda *a, **k: calls.append(1) or detect(*a, **k)
    _, location = first_person(tracker, observation, [SimpleNamespace(images=torch.rand(4, 3, 240, 320))], 0)
    nearest_ring = len(floor_cuts(torch.zeros(3, dtype=torch.float64), RING_MM))
    assert len(floor_cuts(torch.zeros(3, dtype=torch.float64))) > 3 * nearest_ring
    # the hull's parts (up to CANDIDATES), the whole views, the nearest ring, the chosen hull part's cut
    assert nearest_ring + 3 <= len(calls) <= CANDIDATES + 1 + nearest_ring + 1
    assert location.found and float(location.centre[:2].norm()) < 100.0
