
import pytest
import torch

from torchtrack.experiments.synthetic import default_rig, look_at


def test_shapes_names_dtype():
    cams = default_rig(4, (640, 480))
    assert cams.num_views == 4
    assert cams.names == ("cam1", "cam2", "cam3", "cam4")
    assert cams.dtype == torch.float64
    assert cams.image_size.tolist() == [[640, 480]] * 4
    assert default_rig(2, (64, 48), dtype=torch.float32).dtype == torch.float32


@pytest.mark.parametrize("views", [1, 4, 5, 8])
def test_cameras_high_in_the_room_and_look_at_the_centre(views):
    cams = default_rig(views, (320, 240))
    c = cams.centres
    assert torch.allclose(c[:, 2], torch.full((views,), 2500.0, dtype=c.dtype))
    assert bool((c[:, :2].abs() < 2500.0).all())  # inside the 5 x 5 m room
    assert len({tuple(x) for x in c.round().tolist()}) == views
    proj = cams.project(torch.tensor([[[0.0, 0.0, 1000.0]]], dtype=torch.float64))
    centre = (cams.image_size.double() - 1) / 2
    assert bool(((proj.uv[:, 0, 0] - centre).abs() < 0.03 * cams.image_size.double()).all())


def test_corners_first_then_wall_midpoints():
    c = default_rig(8).centres[:, :2]
    assert bool((c[:4].abs() > 2000).all())  # corners: both coordinates large
    assert bool(((c[4:].abs() < 1).sum(dim=1) == 1).all())  # midpoints: one coordinate zero


def _box(half: float, height: float = 1900.0) -> torch.Tensor:
    g = torch.tensor([-half, 0.0, half], dtype=torch.float64)
    x, y, z = torch.meshgrid(g, g, torch.tensor([0.0, height / 2, height], dtype=torch.float64),
                             indexing="ij")
    return torch.stack((x, y, z), -1).reshape(1, -1, 3)


def test_standing_person_inside_every_view():
    # a person standing at the centre (a 0.6 m wide, 1.9 m high box) is seen whole by all 8
    assert bool(default_rig(8, (640, 480)).project(_box(300.0)).inside.all())
    # the corner cameras see the whole walking area within 0.75 m of the centre
    assert bool(default_rig(4, (640, 480)).project(_box(750.0)).inside.all())


def test_distortion_and_field_of_view():
    cams = default_rig(4, (640, 480), fov_deg=65.0)
    assert bool((cams.dist[:, 0] < -0.25).all()) and bool((cams.dist[:, 1] > 0.05).all())
    assert bool((cams.dist[:, 2:4].abs() < 0.005).all())
    # the border pixels of the principal row see rays fov_deg apart (through the distortion)
    cy = cams.K[:, 1, 2]
    uv = torch.stack((torch.stack((torch.full_like(cy, -0.5), cy), -1),
                      torch.stack((torch.full_like(cy, 639.5), cy), -1)), dim=1)
    _, d = cams.rays(uv)
    angle = torch.rad2deg(torch.acos((d[:, 0] * d[:, 1]).sum(-1)))
    assert torch.allclose(angle, torch.full_like(angle, 65.0), atol=0.5)


def test_look_at_is_a_rotation_with_level_horizon():
    centres = torch.tensor([[1000.0, 2000.0, 2500.0], [-3000.0, 10.0, 100.0]], dtype=torch.float64)
    R = look_at(centres, torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(2, 3, 3)
    assert torch.allclose(R @ R.transpose(1, 2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(2, dtype=torch.float64))
    assert torch.allclose(R[:, 0, 2], torch.zeros(2, dtype=torch.float64), atol=1e-12)  # x level
    assert bool((R[:, 1, 2] < 0).all())  # image down points down in the world


@pytest.mark.parametrize("kwargs, message", [
    ({"views": 0}, "views in 1..8"), ({"views": 9}, "views in 1..8"),
    ({"size": (640,)}, "size"), ({"size": (4, 4)}, "size"), ({"fov_deg": 170.0}, "fov_deg"),
    ({"wall_distance_mm": 3000.0}, "inside the room"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        default_rig(**kwargs)
