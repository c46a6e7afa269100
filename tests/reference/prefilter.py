"""Reference prefiltering: brute-force float64 sums over every source texel, the exact SH9 projection,
the issue's error measure, and a vectorised numpy version of the kernels' FIS estimator (for the bench).

Independent of the kernels: float64, envbake.cube's numpy conventions and exact texel solid angles.
"""

from __future__ import annotations

import math

import numpy as np

from envbake import cube

LUMA = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb, np.float64)[..., :3] @ LUMA


def source_table(faces: np.ndarray):
    """(directions (T, 3), solid angles (T,), radiance (T, 3)) of every texel of a cube (6, m, m, C)."""
    m = faces.shape[1]
    dirs = cube.texel_directions(m).reshape(-1, 3)
    omega = np.broadcast_to(cube.texel_solid_angles(m), (6, m, m)).reshape(-1)
    return dirs, omega, faces[..., :3].reshape(-1, 3).astype(np.float64)


def ndf(name: str, alpha: float, cos_h: np.ndarray) -> np.ndarray:
    c2 = cos_h * cos_h
    a2 = alpha * alpha
    if name == "ggx":
        return a2 / (math.pi * (c2 * (a2 - 1) + 1) ** 2)
    if name == "beckmann":
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            tan2 = (1 - c2) / c2
            d = np.exp(-tan2 / a2) / (math.pi * a2 * c2 * c2)
        return np.where(c2 > 0, d, 0.0)
    raise ValueError(name)


def _weights(lobe: str, alpha: float, n: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Lobe weight of every source direction for each output direction: (B, T)."""
    nl = n @ dirs.T
    if lobe == "cosine":
        return np.maximum(nl, 0.0)
    # the half vector h = n + l per component, (B, T) each: no (B, T, 3) temporaries
    h = [n[:, k, None] + dirs[None, :, k] for k in range(3)]
    norm = np.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
    with np.errstate(invalid="ignore", divide="ignore"):
        nh = (n[:, 0, None] * h[0] + n[:, 1, None] * h[1] + n[:, 2, None] * h[2]) / norm
    nh = np.nan_to_num(nh)
    return np.where(nl > 0, ndf(lobe, alpha, nh) * nl, 0.0)


def brute_force(faces: np.ndarray, lobe: str, alpha: float, n: np.ndarray, normalise: bool = True,
                chunk_elements: int = 2_000_000) -> np.ndarray:
    """For unit directions n (B, 3): Σ L w Ω / Σ w Ω over every texel of `faces` (w the lobe weight:
    D(h) max(n·l, 0) for ggx/beckmann, max(n·l, 0) for cosine). With normalise=False the cosine
    sum is divided by π instead (E/π). Returns (B, 3) float64."""
    dirs, omega, rad = source_table(faces)
    n = np.asarray(n, np.float64).reshape(-1, 3)
    out = np.empty((len(n), 3))
    step = max(1, chunk_elements // len(dirs))
    for a in range(0, len(n), step):
        w = _weights(lobe, alpha, n[a:a + step], dirs) * omega[None, :]
        out[a:a + step] = (w @ rad) / (w.sum(axis=1, keepdims=True) if normalise else math.pi)
    return out


def specular(faces, ndf_name: str, alpha: float, n) -> np.ndarray:
    """The issue's reference for a specular level: Σ L D(h) max(n·l,0) Ω / Σ D(h) max(n·l,0) Ω."""
    return brute_force(faces, ndf_name, alpha, n)


def irradiance(faces, n) -> np.ndarray:
    """E/π = Σ L max(n·l, 0) Ω / π over every texel of `faces`, for unit directions n (B, 3). One
    output direction at a time: the (T,) vectors stay in cache, 8x faster than brute_force's blocks."""
    dirs, omega, rad = source_table(faces)
    flux = rad * omega[:, None]
    n = np.asarray(n, np.float64).reshape(-1, 3)
    out = np.empty((len(n), 3))
    for b, d in enumerate(n):
        out[b] = np.maximum(dirs @ d, 0.0) @ flux
    return out / math.pi


def sh_basis(d: np.ndarray) -> np.ndarray:
    """The 9 real SH basis functions (order Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22) at d (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([0.282095 * np.ones_like(x), 0.488603 * y, 0.488603 * z, 0.488603 * x,
                     1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z,
                     0.546274 * (x * x - y * y)], -1)


def sh9(faces) -> np.ndarray:
    """Exact projection (9, 3) of the piecewise-constant cube onto sh_basis, texel centres, exact Ω."""
    dirs, omega, rad = source_table(faces)
    return (sh_basis(dirs) * omega[:, None]).T @ rad


def relative_errors(estimate: np.ndarray, reference: np.ndarray, floor: float) -> np.ndarray:
    """|Δ luminance| / max(reference luminance, floor), per texel (the issue's measure)."""
    le, lr = luminance(estimate), luminance(reference)
    return np.abs(le - lr) / np.maximum(lr, floor)


def edge_pairs(n: int) -> np.ndarray:
    """Pairs of flat texel indices (into (6, n, n)) that touch across a face edge, each pair once."""
    dirs = cube.texel_directions(n)
    inv = 1.0 / n
    pairs = set()
    for f in range(6):
        for edge in range(4):
            k = np.arange(n)
            if edge == 0:
                i, j, di, dj = np.zeros_like(k), k, -1, 0
            elif edge == 1:
                i, j, di, dj = np.full_like(k, n - 1), k, 1, 0
            elif edge == 2:
                i, j, di, dj = k, np.zeros_like(k), 0, -1
            else:
                i, j, di, dj = k, np.full_like(k, n - 1), 0, 1
            s = (i + di + 0.5) * inv
            t = (j + dj + 0.5) * inv
            d = cube.face_direction(f, s, t)
            f2, s2, t2 = cube.direction_to_face(d)
            i2 = np.clip(np.floor(s2 * n), 0, n - 1).astype(int)
            j2 = np.clip(np.floor(t2 * n), 0, n - 1).astype(int)
            a = (f * n + j) * n + i
            b = (f2 * n + j2) * n + i2
            for p, q in zip(a, b):
                pairs.add((min(p, q), max(p, q)))
    del dirs
    return np.array(sorted(pairs))


def seam_ratio(level: np.ndarray) -> tuple[float, float]:
    """(largest relative luminance jump across face edges, largest between interior neighbours)."""
    n = level.shape[1]
    lum = luminance(level)
    flat = lum.reshape(-1)
    p = edge_pairs(n)
    a, b = flat[p[:, 0]], flat[p[:, 1]]
    edge = np.max(np.abs(a - b) / np.maximum(np.minimum(a, b), 1e-30))
    ja = np.abs(np.diff(lum, axis=2)) / np.maximum(np.minimum(lum[:, :, 1:], lum[:, :, :-1]), 1e-30)
    jb = np.abs(np.diff(lum, axis=1)) / np.maximum(np.minimum(lum[:, 1:, :], lum[:, :-1, :]), 1e-30)
    return float(edge), float(max(ja.max(), jb.max()))


def fis_numpy(chain: list[np.ndarray], h: np.ndarray, mips: np.ndarray, n: int) -> np.ndarray:
    """The kernels' filtered importance sampling estimator, vectorised in numpy, for an n-face level:
    Σ_s w_s L(mip_s, l_s) / Σ_s w_s with the same samples (h: (K, 4) tangent-frame half-vector + n·l
    weight, mips: (K,) the mip each sample reads) and the same tangent frame (+Y x n)."""
    nrm = cube.texel_directions(n).reshape(-1, 3)
    t = np.cross(np.array([0.0, 1.0, 0.0]), nrm)
    tl = np.linalg.norm(t, axis=-1, keepdims=True)
    t = np.where(tl > 1e-6, t / np.maximum(tl, 1e-30), np.array([1.0, 0.0, 0.0]))
    b = np.cross(nrm, t)
    total = np.zeros((len(nrm), chain[0].shape[-1]))
    for (hx, hy, hz, w), m in zip(h.astype(np.float64), mips):
        l = 2 * hz * (hx * t + hy * b + hz * nrm) - nrm
        total += w * cube.sample_cube_bilinear(chain[min(int(m), len(chain) - 1)], l)
    return (total / h[:, 3].astype(np.float64).sum()).reshape(6, n, n, -1)
