"""How far is the split sum itself from the truth, per pixel? An independent float64 numpy answer.

`envbake preview` reports, per metal sphere (F0 = 1, GGX, height-correlated Smith), pixel_error =
sum |Y_split - Y_ref| / sum Y_ref between its split-sum render and a Monte Carlo reference. This
script computes both sides with no envbake kernel and no Monte Carlo noise, to tell the error of the
approximation from errors of the bake:

  environment: sunset.exr box-filtered (block means, energy kept) to --env-width x --env-width/2,
    every texel a point light of radiance L and solid angle (2 pi / W)(pi / H) sin(theta), envbake's
    equirect convention (u = 0.5 + atan2(z, x) / 2 pi, v = acos(y) / pi, v = 0 the top row);
  camera: the preview's pinhole (kernels/preview.cl cell_ray: +Z at CAMERA_DIST = 3, yaw 0, the unit
    sphere filling SPHERE_FILL of the cell), a regular grid of --pixels pixel centres across the
    sphere's diameter; n and v per pixel from the real perspective ray;
  reference: Lo = sum L D(h) G2(l, v) / (4 n.v n.l) n.l dOmega (F = 1), the BRDF of preview.cl's
    spec_term / smith_lambda (alpha = r^2, GGX D, G2 = 1 / (1 + Lambda(v) + Lambda(l)));
  ideal split sum: prefiltered(R') DFG(n.v, r), prefiltered(R') = sum L D(h) (R'.l)+ dOmega /
    sum D(h) (R'.l)+ dOmega with h = normalize(R' + l) (Karis: n = v = R', exact, no mips) and
    DFG = the directional albedo at F0 = 1 (Gauss-Legendre x trapezoid quadrature over the GGX
    half-vector distribution, tabulated in n.v); R' = the mirror direction R, or the preview's
    dominant direction normalize(mix(n, R, s (sqrt(s) + a))), s = 1 - a, a = r^2.

Sanity checks first: the white furnace (constant environment: reference = DFG per pixel; the split
sum equals the reference, since prefiltered = the constant), and the DFG table against a 8x finer
quadrature. Then per roughness, for both directions: pixel_error over all / grazing (n.v < 0.3) / interior
pixels and the error of the mean, beside the preview's measured pixel_error.

    .venv/bin/python bench/ideal_split_sum.py [--env-width 512] [--pixels 40]

About 2 minutes on the 2-core machine at the defaults.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

ROOT = Path(__file__).resolve().parent.parent
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
CAMERA_DIST, SPHERE_FILL, GRAZING_NV = 3.0, 0.9, 0.3  # as envbake/preview.py
ROUGHNESS = (0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0)
# envbake preview's metal pixel_error on sunset.exr at these roughnesses (%), measured by the caller
MEASURED = {0.25: 3.6, 0.375: 4.7, 0.5: 6.2, 0.625: 8.0, 0.75: 8.85, 0.875: 7.9, 1.0: 4.5}
CHUNK = 16  # sphere pixels per (pixels x texels) block


def load_env(path: Path, width: int) -> np.ndarray:
    """(H, W, 3) float64 block means of the equirect's RGB."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise SystemExit(f"{path}: {oiio.geterror()}")
    img = inp.read_image(0, 0, 0, 3, "float").astype(np.float64)
    inp.close()
    h0, w0 = img.shape[:2]
    f = w0 // width
    if f * width != w0 or h0 % f:
        raise SystemExit(f"--env-width must divide {w0}")
    return img.reshape(h0 // f, f, width, f, 3).mean(axis=(1, 3))


def texel_lights(env: np.ndarray):
    """Directions (T, 3), radiance (T, 3) and solid angles (T) of the texel centres."""
    h, w = env.shape[:2]
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = ((np.arange(w) + 0.5) / w - 0.5) * 2.0 * np.pi
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    dirs = np.stack(np.broadcast_arrays(st * np.cos(phi), ct, st * np.sin(phi)), axis=-1).reshape(-1, 3)
    domega = np.broadcast_to((2.0 * np.pi / w) * (np.pi / h) * st, (h, w)).reshape(-1)
    return dirs, env.reshape(-1, 3), domega.copy()


def check_convention(dirs: np.ndarray, w: int, h: int) -> None:
    """The texel directions map back to their own (u, v) under envbake's dir_to_equirect."""
    u = 0.5 + np.arctan2(dirs[:, 2], dirs[:, 0]) / (2.0 * np.pi)
    v = np.arccos(np.clip(dirs[:, 1], -1, 1)) / np.pi
    idx = np.floor(v * h).astype(int) * w + np.floor(u * w).astype(int) % w
    assert np.array_equal(idx, np.arange(h * w)), "equirect convention mismatch"


def sphere_pixels(count: int):
    """n, v (P, 3) of a count x count grid of pixel centres across the sphere's image (perspective)."""
    tan_half = math.tan(math.asin(1.0 / CAMERA_DIST)) / SPHERE_FILL
    step = 2.0 * SPHERE_FILL / count
    p = -SPHERE_FILL + (np.arange(count) + 0.5) * step
    px, py = np.meshgrid(p, -p)
    d = np.stack([px * tan_half, py * tan_half, -np.ones_like(px)], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.array([0.0, 0.0, CAMERA_DIST])
    b = d @ o
    disc = b * b - (o @ o - 1.0)
    hit = disc >= 0
    d, b, disc = d[hit], b[hit], disc[hit]
    n = o + (-b - np.sqrt(disc))[:, None] * d
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, -d


def ggx_d(a2, c2):
    t = c2 * (a2 - 1.0) + 1.0
    return a2 / (np.pi * t * t)


def lambda_ggx(alpha, c):
    c2 = c * c
    return 0.5 * (-1.0 + np.sqrt(1.0 + alpha * alpha * np.maximum(1.0 - c2, 0.0) / c2))


def dfg_albedo(nv: np.ndarray, alpha: float, n_xi: int, n_phi: int) -> np.ndarray:
    """Directional albedo at F0 = 1, int D G2 / (4 n.v) dOmega_l, per n.v: over h with the pdf
    D (n.h) (xi -> tan^2 = a^2 xi / (1 - xi), Gauss-Legendre) and phi (trapezoid, periodic)."""
    x, wx = np.polynomial.legendre.leggauss(n_xi)
    xi, wxi = 0.5 * (x + 1.0), 0.5 * wx
    tan2 = alpha * alpha * xi / (1.0 - xi)
    ch = 1.0 / np.sqrt(1.0 + tan2)
    sh = np.sqrt(tan2) * ch
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2.0 * np.pi
    hx = (sh[:, None] * np.cos(phi)).reshape(-1)
    hz = np.repeat(ch, n_phi)
    wgt = np.repeat(wxi, n_phi) / n_phi
    out = np.empty(len(nv))
    for i, c in enumerate(nv):
        s = math.sqrt(max(1.0 - c * c, 0.0))
        vh = s * hx + c * hz              # v = (s, 0, c); h = (hx, hy, hz)
        nl = 2.0 * vh * hz - c
        ok = (vh > 0) & (nl > 0)
        g2 = 1.0 / (1.0 + lambda_ggx(alpha, c) + lambda_ggx(alpha, np.where(ok, nl, 1.0)))
        out[i] = np.sum(np.where(ok, wgt * g2 * vh / (c * hz), 0.0))
    return out


class DFGTable:
    """DFG(n.v) for one roughness: n.v nodes dense near 0 (sqrt spacing), linear interpolation."""

    def __init__(self, alpha: float, nodes: int = 384, n_xi: int = 384, n_phi: int = 192):
        self.x = np.linspace(0.0, 1.0, nodes) ** 2
        self.x[0] = 1e-4
        self.y = dfg_albedo(self.x, alpha, n_xi, n_phi)

    def __call__(self, nv):
        return np.interp(nv, self.x, self.y)


def reference(n, v, dirs, radiance, domega, alpha):
    """Exact sums over the texels: (Lo (P, 3), sum of the BRDF cos dOmega = the white-furnace Lo (P))."""
    a2 = alpha * alpha
    nv = np.maximum(np.einsum("ij,ij->i", n, v), 1e-4)
    lam_v = lambda_ggx(alpha, nv)
    lo, white = np.empty((len(n), 3)), np.empty(len(n))
    for s in range(0, len(n), CHUNK):
        e = slice(s, s + CHUNK)
        nl, vl = n[e] @ dirs.T, v[e] @ dirs.T
        below = nl <= 0.0
        np.maximum(nl, 1e-12, out=nl)
        # (n.h)^2 = (n.(v + l))^2 / |v + l|^2 into vl; the GGX D's denominator term into vl
        vl *= 2.0
        vl += 2.0
        np.divide(np.square(nl + nv[e, None]), vl, out=vl)
        vl *= a2 - 1.0
        vl += 1.0
        np.square(vl, out=vl)
        # Lambda(l) into nl, then 1 + Lambda(v) + Lambda(l)
        np.square(nl, out=nl)
        np.divide(1.0 - nl, nl, out=nl)
        np.maximum(nl, 0.0, out=nl)
        nl *= a2
        nl += 1.0
        np.sqrt(nl, out=nl)
        nl *= 0.5
        nl += 0.5 + lam_v[e, None]
        # D G2 / (4 n.v) dOmega (n.l cancels): a2 / (pi denom^2) / (1 + L_v + L_l) ...
        nl *= vl
        np.divide(domega * (a2 / (4.0 * np.pi)), nl, out=nl)
        nl /= nv[e, None]
        nl[below] = 0.0
        lo[e], white[e] = nl @ radiance, nl.sum(axis=1)
    return lo, white


def prefiltered(r, dirs, radiance, domega, alpha):
    """sum L D(h) (r.l)+ dOmega / sum D(h) (r.l)+ dOmega, h = normalize(r + l): (h.r)^2 = (1 + r.l) / 2;
    radiance (T, k) -> (P, k)."""
    a2 = alpha * alpha
    out = np.empty((len(r), radiance.shape[1]))
    for s in range(0, len(r), CHUNK):
        c = r[s:s + CHUNK] @ dirs.T
        np.maximum(c, 0.0, out=c)
        t = c * (0.5 * (a2 - 1.0))           # GGX: a2 / (pi ((h.r)^2 (a2 - 1) + 1)^2)
        t += 0.5 * (a2 + 1.0)
        np.square(t, out=t)
        np.divide(c, t, out=c)
        c *= domega                          # the a2 / pi factor cancels in the ratio
        out[s:s + CHUNK] = (c @ radiance) / c.sum(axis=1, keepdims=True)
    return out


def lookup_dirs(n, v, alpha):
    """(mirror R, the preview's dominant direction) per pixel."""
    nv = np.einsum("ij,ij->i", n, v)[:, None]
    refl = 2.0 * nv * n - v
    smooth = 1.0 - alpha
    dom = n + smooth * (math.sqrt(smooth) + alpha) * (refl - n)
    return refl, dom / np.linalg.norm(dom, axis=1, keepdims=True)


def errors(y_test, y_ref, grazing):
    """pixel_error over all / grazing / interior pixels, and the error of the mean."""
    def pe(m):
        return np.abs(y_test[m] - y_ref[m]).sum() / y_ref[m].sum()
    allm = np.ones_like(grazing)
    return pe(allm), pe(grazing), pe(~grazing), abs(y_test.sum() - y_ref.sum()) / y_ref.sum()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hdri", default=str(ROOT / "sample_hdris" / "sunset.exr"))
    ap.add_argument("--env-width", type=int, default=512)
    ap.add_argument("--pixels", type=int, default=40, help="grid pixels across the sphere's diameter")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    env = load_env(Path(args.hdri), args.env_width)
    dirs, radiance, domega = texel_lights(env)
    check_convention(dirs, env.shape[1], env.shape[0])
    y_env = radiance @ LUMINANCE
    print(f"environment {env.shape[1]}x{env.shape[0]} (box-filtered), max Y {y_env.max():.4g}, "
          f"solid angle sum / 4pi = {domega.sum() / (4 * np.pi):.6f}")
    n, v = sphere_pixels(args.pixels)
    nv = np.einsum("ij,ij->i", n, v)
    grazing = nv < GRAZING_NV
    print(f"sphere: {len(n)} pixels (perspective camera at {CAMERA_DIST}), {grazing.sum()} grazing "
          f"(n.v < {GRAZING_NV}), n.v in [{nv.min():.4f}, {nv.max():.4f}]")

    rows = []
    print("\nsanity: DFG table vs 8x finer quadrature (n.v >= the sphere's least), white furnace (constant env) per pixel")
    print("  r      DFG table rel.err   furnace: |ref - DFG|/DFG max / mean   split vs ref (const env) pixel_error")
    for r in ROUGHNESS:
        alpha = r * r
        table = DFGTable(alpha)
        probe = np.array([nv.min(), 0.1, 0.2, 0.3, 0.55, 0.8, 0.97, 1.0])  # the sphere's n.v range
        fine = dfg_albedo(probe, alpha, 1536, 384)
        table_err = np.max(np.abs(table(probe) - fine) / fine)
        dfg = table(np.maximum(nv, 1e-4))
        lo, white = reference(n, v, dirs, radiance, domega, alpha)
        furnace = np.abs(white - dfg) / dfg
        y_ref = lo @ LUMINANCE
        mirror, dominant = lookup_dirs(n, v, alpha)
        # column 4: a constant environment, where prefiltered is the constant and the split sum is DFG
        pre_r = prefiltered(mirror, dirs, np.column_stack([radiance, np.ones(len(radiance))]), domega, alpha)
        split_const = pre_r[:, 3] * dfg
        const_pe = np.abs(split_const - white).sum() / white.sum()
        print(f"  {r:<6.3f} {table_err:12.2e}        {furnace.max():10.2e} / {furnace.mean():.2e}"
              f"        {const_pe:.2e}")
        res = {"r": r}
        for name, pre in (("R", pre_r[:, :3]), ("dominant", prefiltered(dominant, dirs, radiance, domega, alpha))):
            res[name] = errors((pre @ LUMINANCE) * dfg, y_ref, grazing)
        rows.append(res)

    print("\nideal split sum vs exact reference, metal (F0 = 1, GGX), sunset: errors in %")
    print("  (pixel: sum|dY|/sum Y over all / grazing / interior pixels; mean: |sum dY|/sum Y)")
    print(f"  {'r':<6} {'measured':>8} | {'R: pixel':>8} {'grazing':>8} {'interior':>8} {'mean':>6} |"
          f" {'dom: pixel':>10} {'grazing':>8} {'interior':>8} {'mean':>6}")
    for res in rows:
        a, b = res["R"], res["dominant"]
        print(f"  {res['r']:<6.3f} {MEASURED[res['r']]:8.2f} | {100 * a[0]:8.2f} {100 * a[1]:8.2f} "
              f"{100 * a[2]:8.2f} {100 * a[3]:6.2f} | {100 * b[0]:10.2f} {100 * b[1]:8.2f} "
              f"{100 * b[2]:8.2f} {100 * b[3]:6.2f}")
    print(f"\n{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
