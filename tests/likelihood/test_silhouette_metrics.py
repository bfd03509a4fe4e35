"""Overlap measure, IoU, bidirectional error and mask pooling on tiny hand-made examples."""
import pytest
import torch

from torchtrack.likelihood.silhouette_metrics import (bidirectional_silhouette_error, downsample_mask, overlap_measure,
                               silhouette_iou, soft_silhouette_iou)


def _tiny(dtype=torch.float64):
    masks = torch.zeros(2, 1, 4, 4, dtype=dtype)
    masks[0, 0, :2, :2] = 1                                          # 4 px
    masks[1, 0, :, :2] = 1                                           # 8 px
    rendered = torch.zeros(3, 2, 4, 4, dtype=dtype)
    rendered[0] = masks[:, 0]                                        # perfect
    rendered[1, 0, :2, :3] = 1                                       # 6 px, 4 shared
    rendered[1, 1, :, 1:3] = 1                                       # 8 px, 4 shared
    rendered[2, 0] = 0.4                                             # below threshold
    return rendered, masks


def test_overlap_measure():
    o = overlap_measure(torch.tensor([0.2, 0.0]), torch.tensor([0.3, 0.0]))
    torch.testing.assert_close(o, torch.tensor([1.5, 2.0]))
    with pytest.raises(ValueError, match=r"edge_mean \[N\]"):
        overlap_measure(torch.zeros(2, 1), torch.zeros(2))
    with pytest.raises(ValueError, match="one shape"):
        overlap_measure(torch.zeros(2), torch.zeros(3))


def test_iou(dtype):
    rendered, masks = _tiny(dtype)
    iou = silhouette_iou(rendered, masks)
    assert iou.shape == (3, 2) and iou.dtype == dtype
    want = torch.tensor([[1.0, 1.0], [4 / 6, 4 / 12], [0.0, 0.0]], dtype=dtype)
    torch.testing.assert_close(iou, want)
    torch.testing.assert_close(silhouette_iou(rendered, masks[:, 0]), want)   # [V, H, W] masks
    empty = silhouette_iou(torch.zeros(1, 1, 2, 2), torch.zeros(1, 2, 2))
    assert empty.item() == 1.0
    soft = soft_silhouette_iou(rendered, masks)
    torch.testing.assert_close(soft[:2], want[:2], atol=1e-5, rtol=0)
    torch.testing.assert_close(soft[2, 0], torch.tensor(1.6 / (6.4 + 4 - 1.6), dtype=dtype),
                               atol=1e-5, rtol=0)


def test_bidirectional_error():
    rendered, masks = _tiny()
    e = bidirectional_silhouette_error(rendered, masks, eps=0.0)
    # pose 1: view 0 (2 + 0) / 6, view 1 (4 + 4) / 12
    torch.testing.assert_close(e[:2], torch.tensor([0.0, (2 / 6 + 8 / 12) / 2],
                                                   dtype=torch.float64))
    ef = bidirectional_silhouette_error(rendered, masks, normalize="foreground", eps=0.0)
    torch.testing.assert_close(ef[1], torch.tensor((2 / 4 + 8 / 8) / 2, dtype=torch.float64))
    torch.testing.assert_close(e, 1 - soft_silhouette_iou(rendered, masks, eps=0.0).mean(-1))
    r = rendered.clone().requires_grad_()
    bidirectional_silhouette_error(r, masks).sum().backward()
    assert r.grad[1, 0, 0, 2] > 0 and r.grad[1, 0, 0, 0] < 0        # drop extra, keep shared
    with pytest.raises(ValueError, match="normalize"):
        bidirectional_silhouette_error(rendered, masks, normalize="area")


def test_downsample_mask():
    m = torch.zeros(2, 1, 8, 8)
    m[0, 0, :4, :4] = 1
    m[1, 0, 1:3, :] = 1
    d = downsample_mask(m, (2, 2))
    torch.testing.assert_close(d[0, 0], torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
    torch.testing.assert_close(d[1, 0], torch.tensor([[0.5, 0.5], [0.0, 0.0]]))
    assert downsample_mask(m.bool()[:, 0], (4, 4)).shape == (2, 1, 4, 4)
    assert downsample_mask(m, (8, 8)).data_ptr() != m.data_ptr()
    torch.testing.assert_close(downsample_mask(m, (4, 4)).mean((-2, -1)), m.mean((-2, -1)))


def test_bad_shapes():
    rendered, masks = _tiny()
    with pytest.raises(ValueError, match=r"expected rendered \[N, V, H, W\], got \[2, 4, 4\]"):
        silhouette_iou(rendered[0], masks)
    with pytest.raises(ValueError, match=r"masks \[V, 1, H, W\] or \[V, H, W\] = \[2, 4, 4\]"):
        silhouette_iou(rendered, masks[:1])
    with pytest.raises(ValueError, match="masks"):
        bidirectional_silhouette_error(rendered, masks[..., :3])
    with pytest.raises(TypeError, match="float masks"):
        soft_silhouette_iou(rendered, (masks * 255).to(torch.uint8))
    with pytest.raises(ValueError, match=r"mask \[V, 1, H, W\]"):
        downsample_mask(torch.zeros(2, 3, 4, 4), (2, 2))
    with pytest.raises(ValueError, match="positive size"):
        downsample_mask(torch.zeros(2, 1, 4, 4), (0, 2))
