"""Ray-cast renderer of the synthetic benchmark: a dressed person in a textured room.

Per pixel one ray from `Cameras.rays` (so the lens distortion is exact), intersected
analytically with the room (once per view, cached: colour split into its ambient and direct
light parts, depth, floor points) and, per frame, with the person's capsules and ellipsoids
only where a primitive's projected box covers the pixel (16 x 16 tiles, then per pixel). Shading is Lambertian (one directional light
plus ambient); clothes, skin, shoes and hair have procedural textures that move with the body.
An optional soft shadow darkens the floor's direct light under the body. Then a slight
optical blur, a per-frame and per-view gain and colour jitter (lighting changes) and Gaussian
sensor noise, both from a generator seeded by (seed, stream, frame index), so that a render
is a pure function of its inputs.

Everything is batched over views and pixels, in the cameras' dtype and device.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from torchtrack.cameras import Cameras
from torchtrack.experiments.synthetic.person import BodyPrimitives
from torchtrack.experiments.synthetic.raycast import capsule_hit, closest_on_segments, ellipsoid_hit
from torchtrack.experiments.synthetic.scene import FLOOR, Room, default_room, trace_room
from torchtrack.experiments.synthetic.textures import fractal_noise, smoothstep, stripes, value_noise

__all__ = ["RenderSettings", "RenderedFrame", "SceneRenderer", "shade_person", "floor_shadow"]

_STREAM_FRAME, _STREAM_PLATE, _STREAM_BACKGROUND = 1, 2, 3
_TILE = 16


@dataclass(frozen=True)
class RenderSettings:
    """Lighting, camera effects and limits of the renderer.

    Attributes:
        light_direction: direction towards the (directional) light, world; normalised.
        ambient: ambient light level.
        diffuse: directional light level (Lambert).
        noise_std: std of the Gaussian sensor noise on the [0, 1] scale (0: none).
        gain_jitter: per frame and view, a global gain uniform in 1 +- gain_jitter.
        colour_jitter: per frame, view and channel, an extra gain uniform in 1 +- this.
        shadow: draw the person's soft shadow on the floor.
        shadow_strength: fraction of the direct light the body takes away at the shadow's core.
        blur_sigma: std (px) of the optical blur (0: none).
        max_chunk: at most this many ray-primitive pairs per block (memory bound).
        skin, shirt, shirt_stripe, trousers, shoes, hair: clothing albedos in [0, 1].
    """

    light_direction: tuple[float, float, float] = (0.35, 0.25, 1.0)
    ambient: float = 0.40
    diffuse: float = 0.70
    noise_std: float = 0.008
    gain_jitter: float = 0.03
    colour_jitter: float = 0.01
    shadow: bool = True
    shadow_strength: float = 0.55
    blur_sigma: float = 0.6
    max_chunk: int = 1 << 21
    skin: tuple[float, float, float] = (0.86, 0.64, 0.52)
    shirt: tuple[float, float, float] = (0.70, 0.16, 0.14)
    shirt_stripe: tuple[float, float, float] = (0.92, 0.90, 0.84)
    trousers: tuple[float, float, float] = (0.20, 0.24, 0.40)
    shoes: tuple[float, float, float] = (0.10, 0.09, 0.08)
    hair: tuple[float, float, float] = (0.20, 0.12, 0.06)

    def __post_init__(self) -> None:
        if sum(c * c for c in self.light_direction) <= 0 or self.light_direction[2] <= 0:
            raise ValueError(f"RenderSettings: the light must shine from above (z > 0), "
                             f"got {self.light_direction}")
        for name in ("ambient", "diffuse", "noise_std", "gain_jitter", "colour_jitter",
                     "shadow_strength", "blur_sigma"):
            if getattr(self, name) < 0:
                raise ValueError(f"RenderSettings: expected {name} >= 0, got {getattr(self, name)}")
        if self.max_chunk < 1024:
            raise ValueError(f"RenderSettings: expected max_chunk >= 1024, got {self.max_chunk}")

    @property
    def clean(self) -> "RenderSettings":
        """The same settings without noise, lighting jitter and blur (for exact comparisons)."""
        return RenderSettings(**{**self.__dict__, "noise_std": 0.0, "gain_jitter": 0.0,
                                 "colour_jitter": 0.0, "blur_sigma": 0.0})


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One rendered multi-view frame.

    Attributes:
        images: [V, 3, H, W] in [0, 1], the person in the scene.
        masks: [V, 1, H, W] {0, 1} ground-truth person masks (pixels whose ray hits the body
            before the room).
        plate: [V, 3, H, W] in [0, 1] the same scene without the person (own noise and
            lighting), or None where not asked for.
    """

    images: Tensor
    masks: Tensor
    plate: Tensor | None = None


def _seed(seed: int, stream: int, index: int) -> int:
    """A 63-bit generator seed from (seed, stream, index), deterministic."""
    x = (int(seed) * 0x9E3779B1 + stream * 0x85EBCA77 + int(index) * 0xC2B2AE3D) & ((1 << 63) - 1)
    x ^= x >> 29
    return (x * 0xBF58476D1CE4E5B9) & ((1 << 63) - 1)


def shade_person(points: Tensor, normals: Tensor, local: Tensor, normals_local: Tensor,
                 material: Tensor, light: Tensor, settings: RenderSettings) -> Tensor:
    """Colour of body surface points (each material's texture on its own points only).

    Args:
        points: [Q, 3] hit points, world mm.
        normals: [Q, 3] unit world normals.
        local: [Q, 3] the points in their primitive's texture frame (e1, e2, axis), mm.
        normals_local: [Q, 3] the normals in that frame.
        material: [Q] int64 material ids (`Material`).
        light: [3] unit direction towards the light.

    Returns:
        [Q, 3] linear colour (albedo times light) before camera effects.
    """
    albedo = torch.empty_like(points)
    for m, texture in enumerate(_MATERIALS):  # five materials, each on its own points
        idx = (material == m).nonzero().squeeze(1)
        if idx.numel():
            albedo[idx] = texture(local[idx], normals_local[idx], settings)
    lambert = (normals * light).sum(-1, keepdim=True).clamp_min(0.0)
    return albedo.clamp(0.0, 1.0) * (settings.ambient + settings.diffuse * lambert)


def _rgb(c: tuple[float, float, float], like: Tensor) -> Tensor:
    return torch.tensor(c, dtype=like.dtype, device=like.device)


def _coords(local: Tensor) -> tuple[Tensor, Tensor]:
    """(axial mm, angle rad) texture coordinates: angle 0 = front, +-pi/2 = the sides."""
    return local[:, 2], torch.atan2(local[:, 1], local[:, 0])


def _skin(local: Tensor, normals_local: Tensor, st: RenderSettings) -> Tensor:
    axial, angle = _coords(local)
    fine = value_noise(axial / 14.0, angle * (40.0 / 14.0), seed=41)[:, None]
    return _rgb(st.skin, local) * (0.93 + 0.09 * fine)


def _shirt(local: Tensor, normals_local: Tensor, st: RenderSettings) -> Tensor:
    axial, angle = _coords(local)
    band = stripes(axial, 75.0, duty=0.4, soft=0.12)[:, None]
    fine = value_noise(axial / 14.0, angle * (40.0 / 14.0), seed=41)[:, None]
    return torch.lerp(_rgb(st.shirt, local), _rgb(st.shirt_stripe, local), band) * (0.95 + 0.07 * fine)


def _trousers(local: Tensor, normals_local: Tensor, st: RenderSettings) -> Tensor:
    axial, angle = _coords(local)
    denim = fractal_noise(axial / 5.0, angle * 8.0, seed=43, octaves=2)[:, None]
    seam = 1.0 - 0.35 * smoothstep(1.0 - (angle.abs() - math.pi / 2).abs() / 0.12)[:, None]
    return _rgb(st.trousers, local) * (0.80 + 0.35 * denim) * seam


def _shoes(local: Tensor, normals_local: Tensor, st: RenderSettings) -> Tensor:
    axial, angle = _coords(local)
    fine = value_noise(axial / 14.0, angle * (40.0 / 14.0), seed=41)[:, None]
    return _rgb(st.shoes, local) * (0.85 + 0.4 * fine)


def _head(local: Tensor, normals_local: Tensor, st: RenderSettings) -> Tensor:
    """Hair on the top, back and sides of the head; a face with eyes and a mouth in front."""
    axial, angle = _coords(local)
    nx, ny, nz = normals_local.unbind(-1)
    hair_region = (nz > 0.30) | ((nx < -0.15) & (nz > -0.55)) | ((ny.abs() > 0.8) & (nz > 0.05))
    hair = _rgb(st.hair, local) * (0.75 + 0.5 * value_noise(angle * 13.0, axial / 30.0, seed=47)[:, None])
    head = torch.where(hair_region[:, None], hair, _skin(local, normals_local, st))
    eyes = (nx > 0.80) & (ny.abs() > 0.15) & (ny.abs() < 0.42) & (nz > 0.02) & (nz < 0.22)
    mouth = (nx > 0.85) & (ny.abs() < 0.2) & (nz > -0.42) & (nz < -0.34)
    return torch.where((eyes | mouth)[:, None], _rgb((0.15, 0.08, 0.07), local).expand_as(head), head)


# in Material id order: SKIN, SHIRT, TROUSERS, SHOES, HEAD
_MATERIALS = (_skin, _shirt, _trousers, _shoes, _head)


def _shadow_segments(body: BodyPrimitives) -> tuple[Tensor, Tensor, Tensor]:
    """Capsule stand-ins for every primitive of one frame: a, b [S, 3], radius [S]."""
    a, b, r = body.capsule_a[0], body.capsule_b[0], body.capsule_radius
    radii, frame, centre = body.ellipsoid_radii, body.ellipsoid_frame[0], body.ellipsoid_centre[0]
    long_r, k = radii.max(dim=-1)
    axis = frame.gather(2, k[:, None, None].expand(-1, 3, 1))[..., 0]  # [E, 3]
    other = (radii.sum(-1) - long_r) / 2.0
    half = (long_r - other).clamp_min(0.0)[:, None]
    return (torch.cat((a, centre - half * axis)), torch.cat((b, centre + half * axis)),
            torch.cat((r, other)))


def floor_shadow(floor_xy: Tensor, body: BodyPrimitives, light: Tensor, strength: float) -> Tensor:
    """Soft shadow of the body on the floor plane z = 0.

    Each primitive is treated as a capsule (an ellipsoid as a capsule along its longest axis),
    projected onto the floor along the light; the penumbra widens with height. A floor point
    takes the darkest of the shadows on it, and only (point, primitive) pairs within the
    primitive's shadow box are evaluated.

    Args:
        floor_xy: [Q, 2] floor points (x, y), mm.
        body: one frame (T = 1).
        light: [3] unit direction towards the light.
        strength: darkening at the core, in [0, 1].

    Returns:
        [Q] fraction of the direct light removed, in [0, strength].
    """
    a, b, r = _shadow_segments(body)
    shear = light[:2] / light[2]
    a2 = a[:, :2] - a[:, 2:3] * shear  # [S, 2] on the floor
    b2 = b[:, :2] - b[:, 2:3] * shear
    height = 0.5 * (a[:, 2] + b[:, 2]).clamp_min(0.0)
    width = 30.0 + 0.12 * height  # penumbra, mm
    reach = (r + width)[:, None]
    lo, hi = torch.minimum(a2, b2) - reach, torch.maximum(a2, b2) + reach  # [S, 2]
    near = ((floor_xy[:, None] >= lo[None]) & (floor_xy[:, None] <= hi[None])).all(-1)  # [Q, S]
    q, s = near.nonzero(as_tuple=True)
    pa = floor_xy[q] - a2[s]
    ba = b2[s] - a2[s]
    u = ((pa * ba).sum(-1) / (ba * ba).sum(-1).clamp_min(1e-9)).clamp(0.0, 1.0)
    dist = torch.linalg.vector_norm(pa - u[:, None] * ba, dim=-1)
    cover = smoothstep((r[s] + 0.5 * width[s] - dist) / width[s])
    shade = floor_xy.new_zeros(floor_xy.shape[0])
    shade.scatter_reduce_(0, q, cover, reduce="amax")
    return strength * shade


def _gaussian_blur(images: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of [V, C, H, W] images (replicated borders), as shifted sums."""
    if sigma <= 0:
        return images
    radius = max(1, int(round(2.0 * sigma)))  # truncated at about 2 sigma
    weights = [math.exp(-0.5 * (i / sigma) ** 2) for i in range(-radius, radius + 1)]
    total = sum(weights)
    H, W = images.shape[-2:]
    pad = F.pad(images, (radius, radius, 0, 0), mode="replicate")
    out = sum(w / total * pad[..., :, i:i + W] for i, w in enumerate(weights))
    pad = F.pad(out, (0, 0, radius, radius), mode="replicate")
    return sum(w / total * pad[..., i:i + H, :] for i, w in enumerate(weights))


class SceneRenderer:
    """Renders a person (BodyPrimitives) in a room seen by V cameras.

    The room is traced once at construction; `render` then costs one ray cast per pixel of
    the tiles that the body's primitives' projected boxes overlap, plus a shadow pass over the floor under the body.

    Args:
        cameras: V cameras sharing one image size; their dtype and device are the render's.
        room: the scene (default `default_room()`).
        settings: lighting and camera effects (default `RenderSettings()`).

    Example:
        >>> renderer = SceneRenderer(default_rig(4, (160, 120)))            # doctest: +SKIP
        >>> frame = renderer.render(body.frame(0), index=0, seed=0)        # doctest: +SKIP
        >>> frame.images.shape                                             # doctest: +SKIP
        torch.Size([4, 3, 120, 160])
    """

    def __init__(self, cameras: Cameras, room: Room | None = None,
                 settings: RenderSettings | None = None) -> None:
        if not isinstance(cameras, Cameras):
            raise TypeError(f"SceneRenderer: expected Cameras, got {type(cameras).__name__}")
        sizes = cameras.image_size
        if cameras.num_views == 0 or bool((sizes != sizes[:1]).any()):
            raise ValueError(f"SceneRenderer: expected V >= 1 views of one image size, got "
                             f"{sizes.tolist()}")
        self.cameras = cameras
        self.room = default_room() if room is None else room
        self.settings = RenderSettings() if settings is None else settings
        self.width, self.height = (int(x) for x in sizes[0].tolist())
        dtype, device = cameras.dtype, cameras.device
        V, H, W = cameras.num_views, self.height, self.width
        light = torch.tensor(self.settings.light_direction, dtype=dtype, device=device)
        self.light = light / torch.linalg.vector_norm(light)
        v, u = torch.meshgrid(torch.arange(H, dtype=dtype, device=device),
                              torch.arange(W, dtype=dtype, device=device), indexing="ij")
        self._u, self._v = u.reshape(-1), v.reshape(-1)  # [HW]
        uv = torch.stack((self._u, self._v), dim=-1).expand(V, -1, -1)
        _, directions = cameras.rays(uv.contiguous())
        self._directions = directions.reshape(V * H * W, 3)
        self._centres = cameras.centres  # [V, 3]
        origins = self._centres.repeat_interleave(H * W, dim=0)
        depth, ambient, direct, floor_xy, is_floor = [], [], [], [], []
        step = 1 << 18
        for s in range(0, V * H * W, step):  # a loop over pixel blocks (memory)
            hit = trace_room(self.room, origins[s:s + step], self._directions[s:s + step])
            lambert = (hit.normals * self.light).sum(-1, keepdim=True).clamp_min(0.0)
            depth.append(hit.depth)
            ambient.append(hit.albedo * self.settings.ambient)
            direct.append(hit.albedo * self.settings.diffuse * lambert)
            floor_xy.append(hit.points[:, :2])
            is_floor.append(hit.surface == FLOOR)
        self._room_depth = torch.cat(depth)  # [V*H*W]
        self._room_ambient = torch.cat(ambient)  # [V*H*W, 3]
        self._room_direct = torch.cat(direct)
        self._floor_xy = torch.cat(floor_xy)  # [V*H*W, 2]
        self._is_floor = torch.cat(is_floor)

    @property
    def num_views(self) -> int:
        return self.cameras.num_views

    # ---------------------------------------------------------------- layers
    def room_colour(self) -> Tensor:
        """[V, 3, H, W] the lit, noise-free empty room."""
        return self._to_image(self._room_ambient + self._room_direct)

    def floor_mask(self) -> Tensor:
        """[V, 1, H, W] bool: pixels that see the floor."""
        return self._is_floor.view(self.num_views, 1, self.height, self.width)

    def _to_image(self, flat: Tensor) -> Tensor:
        return flat.view(self.num_views, self.height, self.width, -1).permute(0, 3, 1, 2).contiguous()

    def _primitive_boxes(self, body: BodyPrimitives) -> tuple[Tensor, Tensor]:
        """Pixel bounding boxes lo, hi [V, P, 2] (u, v) of the P = C + E primitives per view."""
        cams = self.cameras
        C = body.capsule_radius.shape[0]
        r_cap, r_ell = body.capsule_radius, body.ellipsoid_radii.max(dim=-1).values
        points = torch.cat((body.capsule_a[0], body.capsule_b[0], body.ellipsoid_centre[0]))
        radius = torch.cat((r_cap, r_cap, r_ell))
        proj = cams.project(points[None])
        uv, depth = proj.uv[:, 0], proj.depth[:, 0]  # [V, 2C + E, 2], [V, 2C + E]
        focal = cams.K[:, :2, :2].diagonal(dim1=-2, dim2=-1).max(dim=-1).values  # [V]
        # the lens shrinks sizes away from the centre; 1.2 and 3 px of slack cover the bow of
        # a projected segment and the tangential terms
        pix_r = 1.2 * radius[None] * focal[:, None] / depth.clamp_min(1.0) + 3.0
        lo, hi = uv - pix_r[..., None], uv + pix_r[..., None]
        near = depth <= 1.5 * radius[None]
        lo = torch.cat((torch.minimum(lo[:, :C], lo[:, C:2 * C]), lo[:, 2 * C:]), dim=1)
        hi = torch.cat((torch.maximum(hi[:, :C], hi[:, C:2 * C]), hi[:, 2 * C:]), dim=1)
        near = torch.cat((near[:, :C] | near[:, C:2 * C], near[:, 2 * C:]), dim=1)
        big = 4.0 * float(max(self.width, self.height))
        lo = torch.where(near[..., None], torch.full_like(lo, -big), lo)  # too close: everywhere
        hi = torch.where(near[..., None], torch.full_like(hi, big), hi)
        return lo, hi

    def _candidate_pairs(self, body: BodyPrimitives) -> tuple[Tensor, Tensor]:
        """(flat pixel index [M], primitive index [M]) of the ray-primitive pairs worth testing.

        Tiles of `_TILE` x `_TILE` pixels are matched with the primitives whose projected
        bounding box overlaps them, then each tile's pixels are kept where inside that box.
        """
        lo, hi = self._primitive_boxes(body)  # [V, P, 2]
        T, H, W = _TILE, self.height, self.width
        TW, TH = -(-W // T), -(-H // T)
        device = lo.device
        t_lo = torch.floor(lo / T).long()
        t_hi = torch.floor(hi / T).long()
        tx = torch.arange(TW, device=device)
        ty = torch.arange(TH, device=device)
        in_x = (tx >= t_lo[..., :1]) & (tx <= t_hi[..., :1])  # [V, P, TW]
        in_y = (ty >= t_lo[..., 1:]) & (ty <= t_hi[..., 1:])  # [V, P, TH]
        tiles = (in_y[..., :, None] & in_x[..., None, :]).nonzero()  # [N, 4]: v, p, ty, tx
        off = torch.arange(T, device=device)
        x = tiles[:, 3, None, None] * T + off[None, None, :]  # [N, 1, T]
        y = tiles[:, 2, None, None] * T + off[None, :, None]  # [N, T, 1]
        vp = (tiles[:, 0], tiles[:, 1])
        box_lo, box_hi = lo[vp], hi[vp]  # [N, 2]
        keep = ((x < W) & (x >= box_lo[:, None, None, 0]) & (x <= box_hi[:, None, None, 0])
                & (y < H) & (y >= box_lo[:, None, None, 1]) & (y <= box_hi[:, None, None, 1]))
        pixel = tiles[:, 0, None, None] * (H * W) + y * W + x  # [N, T, T]
        n, iy, ix = keep.nonzero(as_tuple=True)
        return pixel[n, iy, ix], tiles[n, 1]

    def _cast_person(self, body: BodyPrimitives) -> tuple[Tensor, Tensor, Tensor]:
        """Pixels [Q] (flat, view-major) whose ray hits the body before the room, with the hit
        distance t [Q] and primitive index k [Q] (capsules first, then ellipsoids)."""
        C = body.capsule_radius.shape[0]
        HW = self.height * self.width
        pixel, prim = self._candidate_pairs(body)
        t = torch.full(pixel.shape, float("inf"), dtype=self._room_depth.dtype,
                       device=pixel.device)
        step = self.settings.max_chunk
        for s in range(0, pixel.shape[0], step):  # a loop over blocks of pairs (memory)
            g, p = pixel[s:s + step], prim[s:s + step]
            d = self._directions[g]
            o = self._centres[g // HW]
            is_cap = p < C
            ic, ie = is_cap.nonzero().squeeze(1), (~is_cap).nonzero().squeeze(1)
            pc, pe = p[ic], p[ie] - C
            tb = torch.empty_like(d[:, 0])
            tb[ic] = capsule_hit(o[ic], d[ic], body.capsule_a[0][pc], body.capsule_b[0][pc],
                                 body.capsule_radius[pc])
            tb[ie] = ellipsoid_hit(o[ie], d[ie], body.ellipsoid_centre[0][pe],
                                   body.ellipsoid_frame[0][pe], body.ellipsoid_radii[pe])
            t[s:s + step] = tb
        nearest = self._room_depth.clone()  # a body hit must come before the room
        nearest.scatter_reduce_(0, pixel, t, reduce="amin")
        win = (t == nearest[pixel]) & torch.isfinite(t)
        best = torch.full_like(self._room_depth, -1, dtype=torch.long)
        best.scatter_reduce_(0, pixel[win], prim[win], reduce="amax")  # ties: deterministic
        hit = (best >= 0).nonzero().squeeze(1)
        return hit, nearest[hit], best[hit]

    def _person_colour(self, body: BodyPrimitives, pixels: Tensor, t: Tensor, k: Tensor) -> Tensor:
        """[Q, 3] shaded body colour at pixels whose rays hit primitive k at distance t."""
        C = body.capsule_radius.shape[0]
        HW = self.height * self.width
        d = self._directions[pixels]
        p = self._centres[pixels // HW] + t[:, None] * d
        is_cap = k < C
        kc = k.clamp(max=C - 1)
        ke = (k - C).clamp(min=0)
        a, b = body.capsule_a[0][kc], body.capsule_b[0][kc]
        n_cap = p - closest_on_segments(p, a, b)
        centre = body.ellipsoid_centre[0][ke]
        frame_e = body.ellipsoid_frame[0][ke]  # [Q, 3, 3]
        radii = body.ellipsoid_radii[ke]
        q = torch.einsum("qji,qj->qi", frame_e, p - centre) / radii  # unit-sphere coordinates
        n_ell = torch.einsum("qij,qj->qi", frame_e, q / radii)
        normal = torch.where(is_cap[:, None], n_cap, n_ell)
        normal = normal / torch.linalg.vector_norm(normal, dim=-1, keepdim=True).clamp_min(1e-9)
        frame = torch.where(is_cap[:, None, None], body.capsule_frame[0][kc], frame_e)
        origin = torch.where(is_cap[:, None], a, body.ellipsoid_tex_origin[0][ke])
        local = torch.einsum("qji,qj->qi", frame, p - origin)
        normal_local = torch.einsum("qji,qj->qi", frame, normal)
        material = torch.where(is_cap, body.capsule_material[kc], body.ellipsoid_material[ke])
        return shade_person(p, normal, local, normal_local, material, self.light, self.settings)

    def _finish(self, flat: Tensor, seed: int, stream: int, index: int) -> Tensor:
        """Blur, lighting jitter and noise: [V*H*W, 3] linear colour -> [V, 3, H, W] in [0, 1]."""
        st = self.settings
        image = _gaussian_blur(self._to_image(flat), st.blur_sigma)
        V = self.num_views
        if st.gain_jitter > 0 or st.colour_jitter > 0 or st.noise_std > 0:
            gen = torch.Generator(device=image.device)
            gen.manual_seed(_seed(seed, stream, index))
            jitter = torch.rand(V, 4, 1, 1, generator=gen, device=image.device, dtype=image.dtype)
            gain = (1.0 + st.gain_jitter * (2.0 * jitter[:, :1] - 1.0)
                    + st.colour_jitter * (2.0 * jitter[:, 1:] - 1.0))
            image = image * gain
            if st.noise_std > 0:
                noise = torch.randn(image.shape, generator=gen, device=image.device, dtype=image.dtype)
                image = image + st.noise_std * noise
        return image.clamp(0.0, 1.0)

    # ---------------------------------------------------------------- public
    def render_background(self, index: int, seed: int = 0) -> Tensor:
        """An empty-scene plate for background modelling.

        Args:
            index: plate number (each has its own lighting jitter and noise).
            seed: the render's seed.

        Returns:
            [V, 3, H, W] in [0, 1].
        """
        return self._finish(self._room_ambient + self._room_direct, seed, _STREAM_BACKGROUND, index)

    def render(self, body: BodyPrimitives, index: int, seed: int = 0, plate: bool = False) -> RenderedFrame:
        """Render one frame.

        Args:
            body: the person at this frame (T = 1, e.g. `primitives.frame(t)`), in the
                cameras' dtype and device.
            index: frame number (selects the frame's lighting jitter and noise).
            seed: the render's seed.
            plate: also return the empty scene with this frame's own jitter and noise.

        Returns:
            RenderedFrame with images [V, 3, H, W], masks [V, 1, H, W] and optional plate.
        """
        if not isinstance(body, BodyPrimitives) or body.num_frames != 1:
            got = body.num_frames if isinstance(body, BodyPrimitives) else type(body).__name__
            raise ValueError(f"SceneRenderer.render: expected BodyPrimitives of one frame (T = 1), got {got}")
        if body.capsule_a.dtype != self.cameras.dtype or body.capsule_a.device != self.cameras.device:
            raise ValueError(f"SceneRenderer.render: body is {body.capsule_a.dtype} on "
                             f"{body.capsule_a.device}, cameras are {self.cameras.dtype} on "
                             f"{self.cameras.device}; use body.to()")
        direct = self._room_direct
        if self.settings.shadow and self.settings.shadow_strength > 0:
            a, b, r = _shadow_segments(body)
            shear = self.light[:2] / self.light[2]
            ends = torch.cat((a, b))
            ends_xy = ends[:, :2] - ends[:, 2:3] * shear
            reach = float(r.max()) + 30.0 + 0.12 * float(ends[:, 2].clamp_min(0).max())
            lo, hi = ends_xy.min(dim=0).values - reach, ends_xy.max(dim=0).values + reach
            sel = (self._is_floor & (self._floor_xy >= lo).all(-1) & (self._floor_xy <= hi).all(-1))
            idx = sel.nonzero().squeeze(1)
            if idx.numel():
                shade = floor_shadow(self._floor_xy[idx], body, self.light, self.settings.shadow_strength)
                direct = direct.index_put((idx,), direct[idx] * (1.0 - shade[:, None]))
        colour = self._room_ambient + direct
        pixels, t, k = self._cast_person(body)
        if pixels.numel():
            colour = colour.index_put((pixels,), self._person_colour(body, pixels, t, k))
        mask = torch.zeros(colour.shape[0], dtype=colour.dtype, device=colour.device)
        mask[pixels] = 1.0
        images = self._finish(colour, seed, _STREAM_FRAME, index)
        masks = mask.view(self.num_views, 1, self.height, self.width)
        empty = (self._finish(self._room_ambient + self._room_direct, seed, _STREAM_PLATE, index)
                 if plate else None)
        return RenderedFrame(images=images, masks=masks, plate=empty)
