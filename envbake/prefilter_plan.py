"""prefilter_plan: how each specular level is filtered, and what that costs, without numpy.

envbake.prefilter bakes each level by the method plan_level picks (the module docstring there
describes them); envbake.cost reads the same plans to estimate a bake's seconds before it starts
(lobe_terms), so `envbake build` can order its bakes without loading the stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_SUN_TEXELS = 1024      # longest sun list: its exact sum costs outputs x this many lobe evaluations
EXACT_TEXELS_PER_LOBE = 8  # exact sums run on the smallest mip with this many texels across the lobe
CASCADE_TEXELS_PER_LOBE = 4  # cascade: its finest mip has this many texels across the lobe
BECKMANN_REACH = 3.0        # window: Beckmann's cap, tan θ_h <= this x α (D below e^-9 of its peak beyond)
WINDOW_TEXELS_PER_LOBE = 4  # window: its mip has this many texels across the lobe
CASCADE_MIN_MIP = 8        # cascade: coarsest mip (the whole-sphere scale)
CASCADE_MIN_OUTPUT = 8     # cascade: smallest output face a scale is evaluated on
FIS_SAMPLE_COST = 16       # one FIS sample (bilinear cube read) costs about this many exact-sum terms on PoCL


def roughness_of(level: int, levels: int) -> float:
    """Perceptual roughness of specular level `level` of `levels` (lod = r (L - 1))."""
    return level / (levels - 1)


@dataclass
class Plan:
    method: str                 # "exact", "window", "cascade" or "fis"
    mip_size: int = 0           # exact, window: the rest mip summed over
    radius: float = 0.0         # window: the cap summed over (radians)
    samples: int = 0            # fis: samples per texel
    scales: tuple = ()          # cascade: (mip size, cap radius or None for the whole sphere, output size)
    cost: float = 0.0           # lobe terms per output texel (FIS: samples x FIS_SAMPLE_COST)


def plan_level(k: int, n: int, alpha: float, samples: int, source_size: int, method: str = "auto",
                ndf: str = "ggx") -> Plan:
    """The cheapest method for level k (n-face, roughness α) among those that meet the accuracy bars.

    exact: the whole-sphere sum on the smallest mip with EXACT_TEXELS_PER_LOBE texels across the lobe's
    half-width (≈ 2·atan(0.64 α) in l, GGX's half maximum), 6m² terms per texel, no noise.
    window (Beckmann): the same sum over the cap that holds all but e^-9 of the lobe's peak density.
    cascade: the same sum split over scales (the peak on a fine mip, the tail on coarser ones), a few
    hundred terms per scale. fis: samples · 2^(k-1) per texel (method="fis" only: with the budget's
    sample counts its noise breaks the bars on high-contrast HDRIs such as courtyard.exr).
    """
    half_width = 2 * math.atan(0.64 * alpha)

    def coarsest_mip(texels_per_lobe: float) -> int:
        m = source_size
        while m > 1 and half_width / (2.0 / (m // 2)) >= texels_per_lobe:
            m //= 2
        return m

    m = coarsest_mip(EXACT_TEXELS_PER_LOBE)
    exact = Plan("exact", mip_size=m, cost=6.0 * m * m)
    if ndf == "beckmann" and method != "fis":
        # A Gaussian lobe: beyond tan θ_h = BECKMANN_REACH α its weight is below e^-9 of the peak,
        # so the exact sum over that cap is the whole sum.
        radius = 2 * math.atan(BECKMANN_REACH * alpha)
        w = coarsest_mip(WINDOW_TEXELS_PER_LOBE)
        texels = 6.0 * w * w * (1 - math.cos(radius)) / 2  # the cap's share of the mip
        window = Plan("window", mip_size=w, radius=radius, cost=texels * 1.3)
        return window if radius < math.pi / 2 and window.cost < exact.cost else exact
    if method == "fis":
        per_texel = samples << min(k - 1, 16)
        fis = Plan("fis", samples=per_texel, cost=float(per_texel * FIS_SAMPLE_COST))
        return exact if exact.cost <= fis.cost else fis
    m = coarsest_mip(CASCADE_TEXELS_PER_LOBE)
    shape = cascade_shape(ndf, alpha)
    scales, cost, radius = [], 0.0, shape.radius_texels * 2.0 / m
    while radius < shape.max_radius and m // 2 >= CASCADE_MIN_MIP:
        size = shape.output_size(m, n) if scales else n  # the finest scale holds the peak: full size
        scales.append((m, radius, size))
        cost += 6.0 * shape.radius_texels ** 2 * (size / n) ** 2  # the cap's bounding boxes
        m //= 2
        radius *= 2
    size = shape.output_size(m, n)
    scales.append((m, None, size))
    cost += 6.0 * m * m * (size / n) ** 2 + len(scales)
    cascade = Plan("cascade", scales=tuple(scales), cost=cost)
    if len(scales) == 1:  # no cap fits: the lobe is wide, and the exact sum (finer mip) is the one that meets the bars
        return exact
    return exact if exact.cost <= cascade.cost else cascade


@dataclass(frozen=True)
class CascadeShape:
    radius_texels: int         # each scale's cap spans this many of its mip's texels (radius)
    output_shift: int          # scales after the first are evaluated on (mip size >> this)² output
                               # faces and interpolated
    max_radius: float          # caps stop growing here (radians); the last scale covers the sphere

    def output_size(self, m: int, n: int) -> int:
        """Output face size a scale on mip m is evaluated at: its term vanishes within a few of m's
        texels of n (the partition), so it varies slowly; prefilter_combine interpolates it."""
        return min(n, max(CASCADE_MIN_OUTPUT, m >> self.output_shift))


def cascade_shape(ndf: str, alpha: float) -> CascadeShape:
    """Cascade shape (GGX: Beckmann's short lobe takes a window), the cheapest that met the bars on
    the shared HDRIs at 256² (studio.exr is the hardest: lights 2·10⁴ x its median)."""
    if alpha < 0.25 ** 2:  # r < 0.25: bars twice as tight, so more scales
        return CascadeShape(8, 1, 0.8)
    return CascadeShape(10, 0, 0.8)


def lobe_terms(n0: int, roughness: list[float], samples: int, method: str, ndf: str,
               sun_texels: int) -> dict[str, float]:
    """The lobe evaluations an n0-face bake's specular levels make (level 0 is the mirror), by the
    kernel that makes them: {"lobe terms": exact and cascade sums' terms plus one per output texel
    and sun texel, "window terms": Beckmann's windows', "fis terms": FIS samples' (in exact-sum
    terms, FIS_SAMPLE_COST each)}."""
    kinds = {"exact": "lobe terms", "cascade": "lobe terms", "window": "window terms", "fis": "fis terms"}
    total = {"lobe terms": 0.0, "window terms": 0.0, "fis terms": 0.0}
    for k in range(1, len(roughness)):
        n = n0 >> k
        plan = plan_level(k, n, roughness[k] ** 2, samples, n0, method, ndf)
        total[kinds[plan.method]] += 6.0 * n * n * plan.cost
        total["lobe terms"] += 6.0 * n * n * sun_texels
    return total
