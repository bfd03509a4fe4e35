import math

import torch

from torchtrack.experiments.synthetic.raycast import (closest_on_segments, intersect_capsules,
                                               intersect_ellipsoids)
from torchtrack.experiments.synthetic.textures import fractal_noise, hash2, stripes, value_noise

f64 = torch.float64


def test_capsule_side_and_cap_hits():
    a = torch.tensor([[0.0, 0.0, 0.0]], dtype=f64)
    b = torch.tensor([[0.0, 0.0, 100.0]], dtype=f64)
    r = torch.tensor([10.0], dtype=f64)
    o = torch.tensor([[-50.0, 0.0, 50.0], [0.0, 0.0, 200.0], [0.0, 0.0, -30.0], [-50.0, 0.0, 200.0]],
                     dtype=f64)
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=f64)
    t = intersect_capsules(o, d, a, b, r)[:, 0]
    assert torch.allclose(t[:3], torch.tensor([40.0, 90.0, 20.0], dtype=f64))
    assert math.isinf(float(t[3]))


def test_capsule_hits_lie_on_the_surface():
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(5, 3, generator=gen, dtype=f64) * 50
    b = a + torch.randn(5, 3, generator=gen, dtype=f64) * 80
    r = torch.rand(5, generator=gen, dtype=f64) * 20 + 5
    o = torch.randn(400, 3, generator=gen, dtype=f64) * 30 + torch.tensor([0.0, 0.0, -1000.0], dtype=f64)
    target = torch.randn(400, 3, generator=gen, dtype=f64) * 60
    d = torch.nn.functional.normalize(target - o, dim=-1)
    t = intersect_capsules(o, d, a, b, r)  # [Q, C]
    hit = torch.isfinite(t)
    assert int(hit.sum()) > 50
    q, c = hit.nonzero().unbind(1)
    p = o[q] + t[q, c, None] * d[q]
    dist = (p - closest_on_segments(p, a[c], b[c])).norm(dim=-1)
    assert torch.allclose(dist, r[c], atol=1e-6)
    # nothing nearer: points a bit before the hit lie outside the capsule
    p0 = o[q] + (t[q, c, None] - 1e-3) * d[q]
    assert bool(((p0 - closest_on_segments(p0, a[c], b[c])).norm(dim=-1) > r[c]).all())


def test_ellipsoid_hits():
    centre = torch.tensor([[0.0, 0.0, 0.0]], dtype=f64)
    c, s = math.cos(0.3), math.sin(0.3)
    frame = torch.tensor([[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]], dtype=f64)
    radii = torch.tensor([[30.0, 10.0, 20.0]], dtype=f64)
    gen = torch.Generator().manual_seed(1)
    o = torch.randn(300, 3, generator=gen, dtype=f64) * 5 + torch.tensor([0.0, -500.0, 0.0], dtype=f64)
    d = torch.nn.functional.normalize(torch.randn(300, 3, generator=gen, dtype=f64) * 15 - o, dim=-1)
    t = intersect_ellipsoids(o, d, centre, frame, radii)[:, 0]
    hit = torch.isfinite(t)
    assert int(hit.sum()) > 30 and int((~hit).sum()) > 0
    p = o[hit] + t[hit, None] * d[hit]
    local = p @ frame[0] / radii[0]
    assert torch.allclose(local.norm(dim=-1), torch.ones(int(hit.sum()), dtype=f64), atol=1e-9)


def test_textures_deterministic_and_in_range(device):
    x = torch.linspace(-3000, 3000, 1001, dtype=torch.float32, device=device)
    y = x.flip(0) * 0.7
    for f in (lambda: value_noise(x / 37, y / 37, seed=3), lambda: fractal_noise(x / 50, y / 9, seed=1),
              lambda: stripes(x, 240.0)):
        v1, v2 = f(), f()
        assert torch.equal(v1, v2)
        assert float(v1.min()) >= 0.0 and float(v1.max()) <= 1.0 and float(v1.std()) > 0.05
    assert not torch.equal(value_noise(x / 37, y / 37, seed=3), value_noise(x / 37, y / 37, seed=4))
    ix = torch.arange(-5, 300, device=device)
    h = hash2(ix, ix * 3, 0)
    assert h.device.type == device.type and float(h.min()) >= 0 and float(h.max()) < 1
