"""Reference shading for `envbake preview`: the rendering equation summed over every texel of an
equirect environment (float64 numpy, no sampling), and the sphere camera in numpy.

    from tests.reference import preview as ref
    n, v, col = ref.sphere_pixels(576, 32, 9)              # unit normals, view vectors, column, per pixel
    rgb = ref.shade(equirect, n[k], v[k], 0.5, "ggx", f0=1.0, albedo=0.0)

shade() = sum over texels l of L(l) f(v, l) max(n.l, 0) dOmega(l) with
f = albedo/pi + D(h) G2(v, l) F(v.h) / (4 n.v n.l), G2 height-correlated Smith, F Schlick
(F0 + (1 - F0)(1 - v.h)^5), texel solid angles exact for the latitude band. The BRDF pieces come
from tests.reference.lut, which is itself tested against closed forms.
"""

from __future__ import annotations

import numpy as np

from . import lut as lut_ref

CAMERA_DIST = 3.0
SPHERE_FILL = 0.9
SPHERE_TAN_HALF = np.tan(np.arcsin(1 / CAMERA_DIST)) / SPHERE_FILL  # the sphere cells' camera


def texel_directions(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(h * w, 3) texel-centre directions (envbake's equirect convention) and their solid angles."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    theta = v * np.pi
    phi = (u - 0.5) * 2 * np.pi
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.cos(phi)[None, :], ct, st * np.sin(phi)[None, :]), axis=-1)
    band = (np.cos(np.arange(h) * np.pi / h) - np.cos((np.arange(h) + 1) * np.pi / h)) * (2 * np.pi / w)
    omega = np.broadcast_to(band[:, None], (h, w))
    return d.reshape(-1, 3), omega.reshape(-1).copy()


def brdf_cos(n, v, l, roughness: float, ndf: str, f0: float, albedo: float):
    """f(v, l) max(n.l, 0) for one n, v (3,) and many l (K, 3)."""
    alpha = max(roughness * roughness, 1e-3)
    nl = l @ n
    nv = max(float(n @ v), 1e-4)
    above = nl > 0
    nl_safe = np.where(above, nl, 1.0)
    h = l + v
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nh = np.clip(h @ n, 1e-6, 1.0)
    vh = np.clip(h @ v, 1e-6, 1.0)
    d = lut_ref.ndf(alpha, nh, ndf)
    g = lut_ref.geometry_term(alpha, nv, nl_safe, ndf, "correlated")
    fresnel = f0 + (1 - f0) * (1 - vh) ** 5
    f = albedo / np.pi + d * g * fresnel / (4 * nv * nl_safe)
    return np.where(above, f * nl_safe, 0.0)


def shade(equirect: np.ndarray, n, v, roughness: float, ndf: str, f0: float, albedo: float,
          table=None) -> np.ndarray:
    """Outgoing radiance (3,) toward v of a surface with normal n: the exact texel sum."""
    h, w = equirect.shape[:2]
    dirs, omega = table if table is not None else texel_directions(h, w)
    weight = brdf_cos(np.asarray(n, float), np.asarray(v, float), dirs, roughness, ndf, f0, albedo) * omega
    return weight @ equirect[..., :3].reshape(-1, 3).astype(np.float64)


def sphere_pixels(width: int, height: int, columns: int):
    """Per pixel of a sphere strip: unit normal (h, w, 3), view vector toward the camera (h, w, 3),
    column (w,) and a hit mask (h, w), for the unturned camera (yaw 0) of envbake.preview."""
    cell_w = width / columns
    x = np.arange(width) + 0.5
    y = np.arange(height) + 0.5
    col = np.minimum((np.arange(width) / cell_w).astype(int), columns - 1)
    half = 0.5 * min(cell_w, height)
    px = (x - (col + 0.5) * cell_w) / half
    py = -(y - 0.5 * height) / half
    d = np.stack(np.broadcast_arrays(px[None, :] * SPHERE_TAN_HALF, py[:, None] * SPHERE_TAN_HALF,
                                     -np.ones((height, 1))), -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    hit, p = _hit_unit_sphere(d)
    return p, -d, col, hit


def _hit_unit_sphere(d: np.ndarray):
    """Where rays from the camera at (0, 0, CAMERA_DIST) along unit `d` meet the unit sphere: the hit
    mask and the first hit point (its unit normal; meaningless where there is no hit)."""
    o = np.array([0.0, 0.0, CAMERA_DIST])
    b = d @ o
    disc = b * b - (o @ o - 1.0)
    t = -b - np.sqrt(np.maximum(disc, 0))
    return disc >= 0, o + t[..., None] * d


def cell_geometry(cell: int):
    """Per pixel of a reference cell (rows top first), in envbake's world: the view ray d, whether it
    hits the unit sphere, the normal n there and n.v (envbake.preview.reference_spheres' camera:
    at CAMERA_DIST on +Z, tan(half field of view) = SPHERE_TAN_HALF)."""
    c = (np.arange(cell) + 0.5) / cell * 2 - 1
    px, py = np.meshgrid(c, -c)
    d = np.stack([px * SPHERE_TAN_HALF, py * SPHERE_TAN_HALF, -np.ones_like(px)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    hit, n = _hit_unit_sphere(d)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return d, hit, n, np.where(hit, np.sum(-d * n, -1), -1.0)


def ground_checker(eye, axes, tan_half: float, width: int, height: int, ground: float, cell: float,
                   samples: int = 16):
    """The preview's ground checker (squares of side `cell` on the plane y = ground, 0.8 where
    floor(x / cell) + floor(z / cell) is odd, else 0.7) averaged over samples x samples points
    spread evenly over each pixel of a width x height panel (the kernel's pinhole: pixel (x, y) spans
    [x, x + 1] x [y, y + 1], ray fwd + px right + py up); NaN where a point's ray misses the plane.
    Also the distance along the normalised ray through each pixel's centre to the plane (NaN if none)."""
    eye = np.asarray(eye, np.float64)
    right, up, fwd = (np.asarray(a, np.float64) for a in axes)
    aspect = width / height

    def rays(sx, sy):
        px = (2.0 * sx / width - 1.0) * tan_half * aspect
        py = (1.0 - 2.0 * sy / height) * tan_half
        return fwd + px[..., None] * right + py[..., None] * up

    def plane_t(d):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(d[..., 1] < 0, (ground - eye[1]) / d[..., 1], np.nan)

    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    total = np.zeros((height, width))
    for j in range(samples):
        for i in range(samples):
            d = rays(xs + (i + 0.5) / samples, ys + (j + 0.5) / samples)
            p = eye + plane_t(d)[..., None] * d
            odd = (np.floor(p[..., 0] / cell) + np.floor(p[..., 2] / cell)) % 2
            total += np.where(np.isfinite(odd), 0.7 + 0.1 * odd, np.nan)
    d = rays(xs + 0.5, ys + 0.5)
    t_centre = plane_t(d) * np.linalg.norm(d, axis=-1)
    return total / samples ** 2, t_centre
