"""lut: the split-sum BRDF lookup table — the scale A and bias B of F0 in the specular integral.

    import envbake
    result = envbake.lut("brdf_lut.ktx2", envbake.LutOptions(size=512, ndf="ggx"))
    table = envbake.lut.bake(envbake.LutOptions())   # (512, 512, 2) float32, no file

Column i holds n.v = (i + 0.5)/N, row j (row 0 first) perceptual roughness r = (j + 0.5)/N with
alpha = r^2, so a shader samples uv = (n.v, r) with a top-left origin (KTXorientation "rd").
R = A = Int (f/F)(1 - (1 - v.h)^5) n.l dl, G = B = Int (f/F)(1 - v.h)^5 n.l dl, f/F = D G / (4 n.l n.v).
With multiscatter the texels are Filament's DFG pair (R = B = Int Fc V, G = A + B = Int V), so a
shader takes mix(R, G, f0).

Each texel is a deterministic Gauss–Legendre quadrature over the half vector (kernels/lut.cl): the
azimuth runs only over the part of the lobe that reflects above the horizon (a closed form per
theta_h), and theta_h is cut into panels where that range changes form, so the integrand is smooth
on every panel and a few nodes reach 1e-3 even at grazing n.v.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import containers, runtime
from .constants import NDF_IDS
from .options import GEOMETRIES, LUT_DEFAULTS, LutOptions, check_lut as check_options
from .stages import STAGES, open_input
from .texture import Texture

Progress = Callable[[int, int], None]  # (done, total) in row bands

@dataclass
class LutResult:
    path: Path
    texture: Texture
    manifest: dict = field(default_factory=dict)


def lut(output, options: LutOptions = LUT_DEFAULTS, progress: Progress | None = None) -> LutResult:
    """Bake the BRDF LUT and write it to `output` (plus `output`.json describing axes and channels)."""
    container = containers.container_for(output, options.container)  # a bad extension fails before the bake
    check_options(options)
    open_input(STAGES["lut"], None, options, [output], container)
    table = bake(options, progress)
    texture = Texture("2d", [table], options.format)  # the KTX2 writer records KTXorientation "rd"
    manifest = describe(options)
    path = containers.write(Path(output), texture, container=options.container, zstd=options.zstd,
                            manifest=manifest)
    return LutResult(Path(path), texture, manifest)


def bake(options: LutOptions = LUT_DEFAULTS, progress: Progress | None = None) -> np.ndarray:
    """The table as float32 (N, N, 2): [j, i] is (n.v, r) = ((i + 0.5)/N, (j + 0.5)/N)."""
    check_options(options)
    rt = runtime.get(options.device)
    n = options.size
    theta_rule, phi_rule = quadrature_rules(options.samples)
    # The kernel takes theta nodes eight at a time (one float8); pad with zero-weight nodes.
    chunks = -(-len(theta_rule) // 8)
    padded = np.zeros((chunks * 8, 2), np.float32)
    padded[:, 0] = 0.5
    padded[:len(theta_rule)] = theta_rule
    nodes_buf, weights_buf = rt.to_device(padded[:, 0].copy()), rt.to_device(padded[:, 1].copy())
    phi_buf = rt.to_device(phi_rule)
    out = rt.empty(n * n * 8)
    band = max(1, min(n, 64))  # rows per launch, so progress moves and no launch runs for long
    bands = range(0, n, band)
    for done, row0 in enumerate(bands, 1):
        rows = min(band, n - row0)
        rt.run("brdf_lut", (n, rows), np.int32(n), np.int32(row0), np.int32(NDF_IDS[options.ndf]),
               np.int32(GEOMETRIES.index(options.geometry)), np.int32(options.multiscatter),
               np.int32(chunks), nodes_buf, weights_buf, np.int32(len(phi_rule)), phi_buf,
               np.float32(panel_width(options.samples)), out)
        if progress:
            rt.queue.finish()
            progress(done, len(bands))
    return rt.to_host(out, (n, n, 2))


def describe(options: LutOptions) -> dict:
    """The sidecar record: what the axes and channels mean and how the table was integrated."""
    channels = (["R: B = Int Fc V (Fc = (1 - v.h)^5)", "G: A + B = Int V; shade with mix(R, G, f0)"]
                if options.multiscatter else
                ["R: A, the scale of F0", "G: B, the bias; shade with F0 * A + B"])
    return {
        "kind": "brdf_lut",
        "size": options.size,
        "format": options.format,
        "axes": {"u": "n.v = (i + 0.5)/N, column i", "v": "perceptual roughness r = (j + 0.5)/N, row j; alpha = r^2"},
        "orientation": "rd",
        "channels": channels,
        "ndf": options.ndf,
        "geometry": {"correlated": "height-correlated Smith G2", "schlick": "Schlick-GGX, k = alpha/2"}[options.geometry],
        "samples": options.samples,
        "integration": (f"Gauss-Legendre over ln tan(theta_h) in panels of at most {panel_width(options.samples):g}, "
                        f"{options.samples} nodes each, x {len(quadrature_rules(options.samples)[1])} azimuth nodes "
                        "(even half of a Gauss-Legendre rule) over the part of the lobe above the horizon"),
        "multiscatter": options.multiscatter,
    }


# -- helpers -----------------------------------------------------------------------------------

def quadrature_rules(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(node, weight) pairs: Gauss–Legendre on [0, 1] for theta_h (samples nodes), and for phi the
    positive half of the 2m-point rule on [-1, 1] (m = samples // 2): the integrand is even in phi,
    so m evaluations give the accuracy of a 2m-point rule."""
    x, w = np.polynomial.legendre.leggauss(samples)
    theta = np.stack([(x + 1) / 2, w / 2], axis=1)
    x, w = np.polynomial.legendre.leggauss(2 * max(2, samples // 2))
    phi = np.stack([x[x > 0], w[x > 0]], axis=1)
    return theta.astype(np.float32), phi.astype(np.float32)


def panel_width(samples: int) -> float:
    """Widest theta_h panel in ln tan(theta_h): half a unit per node keeps the NDF's bump resolved."""
    return samples / 2.0
