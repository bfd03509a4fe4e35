"""Edge maps: golden bit-identity with the framework, fast-mode tolerance, hand checks."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from torchtrack.observe.edges import FRAMEWORK_GAUSSIAN, edge_map, sobel_edges, to_grey255


def _load_golden(golden):
    data = np.load(golden / "observation.npz")
    return data["images"], data["edges"]  # [4, 480, 640] uint8 each


def _to_uint8(edges: torch.Tensor) -> np.ndarray:
    return torch.round(edges.double() * 255).to(torch.uint8).squeeze(1).cpu().numpy()


def test_golden_edges_bit_identical(golden, device, dtype):
    images, expected = _load_golden(golden)
    x = torch.from_numpy(images).unsqueeze(1).to(device=device, dtype=dtype) / 255.0
    got = edge_map(x)
    assert got.shape == (4, 1, 480, 640) and got.dtype == dtype and got.device.type == device.type
    want = torch.from_numpy(expected).unsqueeze(1).to(device=device, dtype=dtype) / 255.0
    # Bit-identical maps, i.e. identical uint8 values for every pixel of all 4 views.
    assert torch.equal(got, want)
    assert np.array_equal(_to_uint8(got), expected)


def test_golden_edges_fast_mode_tolerance(golden, device, dtype):
    images, expected = _load_golden(golden)
    x = torch.from_numpy(images).unsqueeze(1).to(device=device, dtype=dtype) / 255.0
    got = _to_uint8(edge_map(x, exact=False)).astype(np.int64)
    diff = np.abs(got - expected.astype(np.int64))
    assert diff.max() <= 1
    per_view = (diff > 0).reshape(4, -1).mean(axis=1)
    assert (per_view <= 1e-3).all(), per_view


def test_sobel_matches_opencv_on_golden(golden):
    cv2 = pytest.importorskip("cv2")
    images, _ = _load_golden(golden)
    img = images[1]
    sx = cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3).astype(np.int64)
    sy = cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3).astype(np.int64)
    want = np.where(sx**2 + sy**2 >= 1024, 255, 0).astype(np.uint8)
    want[[0, -1], :] = 0
    want[:, [0, -1]] = 0
    got = sobel_edges(torch.from_numpy(img).view(1, 1, 480, 640)).squeeze().numpy()
    assert np.array_equal(got, want)


@pytest.mark.parametrize("step,is_edge", [(8, True), (7, False), (-8, True), (-7, False)])
def test_sobel_threshold_on_step_edge(step, is_edge):
    # Left columns 0..5 at level 100, right columns 6..11 at 100 + step: the Sobel x response
    # is 4 * step at columns 5 and 6 only, so (S/8)^2 = step^2 / 4 >= 16 iff |step| >= 8.
    grey = torch.full((1, 1, 9, 12), 100, dtype=torch.int32)
    grey[..., 6:] += step
    got = sobel_edges(grey)
    want = torch.zeros_like(got)
    if is_edge:
        want[..., 1:-1, 5:7] = 255
    assert torch.equal(got, want)
    # The same through edge_map's grey conversion (exact for integer levels / 255).
    binary_sum = edge_map(grey.double() / 255.0, kernel=(1.0,)).mul(255).round()
    assert torch.equal(binary_sum, want.double())


def test_threshold_parameter_moves_the_boundary():
    grey = torch.full((1, 1, 9, 12), 100, dtype=torch.int32)
    grey[..., 6:] += 7  # (S/8)^2 = 12.25
    assert sobel_edges(grey, threshold=12.25).sum() > 0
    assert sobel_edges(grey, threshold=12.26).sum() == 0


def test_blur_of_a_single_edge_pixel_matches_float32_reference():
    # One 255 pixel in the middle: each pass gives floor(float32 sum of tap * value).
    binary = np.zeros((15, 17), np.float32)
    binary[7, 8] = 255
    taps = np.asarray(FRAMEWORK_GAUSSIAN, np.float32)

    def blur_rows(a):  # reference: explicit loops, float32, kernel order, truncation
        out = np.zeros_like(a)
        for r in range(a.shape[0]):
            for c in range(3, a.shape[1] - 3):
                acc = np.float32(0)
                for k in range(7):
                    acc = np.float32(acc + np.float32(taps[k] * a[r, c - 3 + k]))
                out[r, c] = np.floor(acc)
        return out

    want = blur_rows(blur_rows(binary).T).T  # rows, then columns
    from torchtrack.observe.edges import _blur_pass_exact  # the blur stage on its own

    x = torch.from_numpy(binary).view(1, 1, 15, 17)
    t = torch.from_numpy(taps)
    got = _blur_pass_exact(_blur_pass_exact(x, t, dim=-1), t, dim=-2)
    assert torch.equal(got.view(15, 17), torch.from_numpy(want))
    assert want[7, 8] == np.floor(np.float32(taps[3] * np.floor(np.float32(taps[3] * 255))))


def test_colour_uses_bt601_luma():
    gen = torch.Generator().manual_seed(0)
    rgb = torch.rand(2, 3, 20, 24, generator=gen, dtype=torch.float64)
    grey = to_grey255(rgb)
    want = torch.round((0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2]) * 255)
    assert torch.equal(grey.squeeze(1).double(), want)
    assert torch.equal(edge_map(rgb), edge_map(grey.double() / 255.0))


def test_shapes_range_and_border(device, dtype):
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(3, 1, 32, 40, generator=gen).to(device=device, dtype=dtype)
    for exact in (True, False):
        e = edge_map(x, exact=exact)
        assert e.shape == (3, 1, 32, 40) and e.dtype == dtype and e.device.type == device.type
        assert float(e.min()) >= 0.0 and float(e.max()) <= 1.0 and float(e.max()) > 0.0
        # The blur's valid-only passes leave a 3-px border of zeros.
        assert e[..., :3, :].abs().sum() == 0 and e[..., -3:, :].abs().sum() == 0
        assert e[..., :, :3].abs().sum() == 0 and e[..., :, -3:].abs().sum() == 0


def test_fast_mode_close_on_random_images(dtype):
    gen = torch.Generator().manual_seed(2)
    x = torch.rand(2, 1, 64, 80, generator=gen, dtype=dtype)
    x = torch.nn.functional.avg_pool2d(x, 3, 1, 1)  # some smooth areas, some edges
    a, b = (edge_map(x, exact=m).mul(255).round() for m in (True, False))
    assert (a - b).abs().max() <= 1


@pytest.mark.parametrize(
    "images,kwargs,error",
    [
        (torch.zeros(1, 32, 32), {}, ValueError),
        (torch.zeros(1, 2, 32, 32), {}, ValueError),
        (torch.zeros(1, 1, 32, 32, dtype=torch.uint8), {}, TypeError),
        (np.zeros((1, 1, 32, 32)), {}, TypeError),
        (torch.zeros(1, 1, 5, 32), {}, ValueError),
        (torch.zeros(1, 1, 32, 32), {"kernel": (0.5, 0.5)}, ValueError),
        (torch.zeros(1, 1, 32, 32), {"threshold": -1.0}, ValueError),
    ],
)
def test_bad_input(images, kwargs, error):
    with pytest.raises(error, match="expected"):
        edge_map(images, **kwargs)


needs_op = pytest.mark.skipif(not __import__("torchtrack.native").native.available(),
                              reason="the C++ operators could not be built")


@needs_op
def test_operator_grey_levels_equal_to_grey255():
    """The operator's grey levels are to_grey255's, ties (k + 0.5) / 255 and clipping included."""
    g = torch.Generator().manual_seed(3)
    x = torch.rand(2, 3, 64, 96, generator=g)
    x[0, :, 0, :] = (torch.arange(96) + 0.5).div(255).expand(3, 96)      # exact ties
    x[1, :, 0, :6] = torch.tensor([-0.2, 0.0, 1.0, 1.3, 0.5 / 255, 254.5 / 255]).expand(3, 6)
    assert torch.equal(torch.ops.torchtrack.grey_levels(x), to_grey255(x))
    assert torch.equal(torch.ops.torchtrack.grey_levels(x[:, :1]), to_grey255(x[:, :1]))


@needs_op
@pytest.mark.parametrize("shape", [(4, 3, 120, 160), (2, 1, 31, 17), (1, 3, 7, 7), (3, 3, 64, 9)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_operator_equals_the_torch_passes(shape, dtype):
    """The C++ edge map is the torch reference's bit for bit (float32 images go in whole, other
    dtypes as grey levels)."""
    g = torch.Generator().manual_seed(sum(shape))
    x = torch.nn.functional.avg_pool2d(torch.rand(shape, generator=g), 3, 1, 1).to(dtype)
    for threshold in (16.0, 3.5):
        assert torch.equal(edge_map(x, threshold), edge_map(x, threshold, native_ok=False))


@needs_op
def test_operator_checks_its_inputs():
    taps = torch.tensor(FRAMEWORK_GAUSSIAN, dtype=torch.float32)
    with pytest.raises(RuntimeError, match="expected grey levels"):
        torch.ops.torchtrack.edge_map_exact(torch.zeros(2, 2, 9, 9), 1024, taps)
    with pytest.raises(RuntimeError, match="k taps <= its sides"):
        torch.ops.torchtrack.edge_map_exact(torch.zeros(1, 1, 5, 9), 1024, taps)
    with pytest.raises(RuntimeError, match="k odd"):
        torch.ops.torchtrack.edge_map_exact(torch.zeros(1, 1, 9, 9), 1024, taps[:6])
