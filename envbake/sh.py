"""sh: the real spherical-harmonics constants of bands l <= 2, derived (in float64) the way Filament's
libs/ibl/src/CubemapSH.cpp derives them, rather than typed in.

  Y_lm = K(l, m) P_l^|m|(cos θ) {cos |m| φ, sin |m| φ}, times sqrt(2) for m != 0, with
  K(l, m) = sqrt((2l + 1) / (4π) · (l - |m|)! / (l + |m|)!)   (CubemapSH::Kml, CubemapSH::Ki)
and the associated Legendre polynomials by the recurrences of CubemapSH::computeShBasis. In x, y, z
each Y_lm of l <= 2 is a constant times one polynomial (SH9_POLYNOMIALS); envbake's basis is those
constants, without the Condon-Shortley sign (SH9_SCALE: 0.282095, 0.488603, 1.092548, 0.315392, ...).

The clamped cosine lobe's SH coefficients (Ramamoorthi & Hanrahan 2001; CubemapSH::computeTruncatedCosSh)
are Â_l = π, 2π/3, π/4 for l = 0, 1, 2: irradiance E_lm = Â_l L_lm, so E/π scales the bands by
cosine_band(l) = 1, 2/3, 1/4. IRRADIANCE_POLY_SCALE folds π · cosine_band(l) into SH9_SCALE: the
constants of the irradiance polynomial (0.886227, 1.023328, 0.858086, 0.247708, 0.429043, Babylon's
SphericalPolynomial.FromHarmonics).
"""

from __future__ import annotations

import math
from fractions import Fraction

SH9_ORDER = ((0, 0), (1, -1), (1, 0), (1, 1), (2, -2), (2, -1), (2, 0), (2, 1), (2, 2))
"""(l, m) of the nine coefficients, in envbake's (and Filament's) order."""

SH9_POLYNOMIALS = (
    lambda x, y, z: 1, lambda x, y, z: y, lambda x, y, z: z, lambda x, y, z: x,
    lambda x, y, z: x * y, lambda x, y, z: y * z, lambda x, y, z: 3 * z * z - 1, lambda x, y, z: x * z,
    lambda x, y, z: x * x - y * y,
)
"""The polynomial in x, y, z (a unit direction) that each Y_lm is a constant multiple of."""


def sh_index(l: int, m: int) -> int:
    return l * (l + 1) + m


def kml(l: int, m: int) -> float:
    """K(l, m) = sqrt((2l + 1) / (4π) · (l - |m|)! / (l + |m|)!)."""
    m = abs(m)
    return math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - m) / math.factorial(l + m))


def ki(bands: int) -> list[float]:
    """The normalisation of every coefficient: K(l, 0), and sqrt(2) K(l, |m|) for m != 0."""
    k = [0.0] * (bands * bands)
    for l in range(bands):
        k[sh_index(l, 0)] = kml(l, 0)
        for m in range(1, l + 1):
            k[sh_index(l, m)] = k[sh_index(l, -m)] = math.sqrt(2.0) * kml(l, m)
    return k


def sh_basis(bands: int, x: float, y: float, z: float) -> list[float]:
    """The non-normalised basis at a unit direction: P_l^|m|(z) / sin^|m| θ by the Legendre
    recurrences, times Re or Im of (x + i y)^|m| (cos or sin |m| φ, times sin^|m| θ)."""
    b = [0.0] * (bands * bands)
    p_2, p_1 = 0.0, 1.0
    b[0] = p_1
    for l in range(1, bands):
        p = ((2 * l - 1) * p_1 * z - (l - 1) * p_2) / l
        p_2, p_1 = p_1, p
        b[sh_index(l, 0)] = p
    pmm = 1.0
    for m in range(1, bands):
        pmm = (1 - 2 * m) * pmm  # P_m^m / sin^m θ, with the Condon-Shortley phase
        p_2, p_1 = pmm, (2 * m + 1) * pmm * z
        b[sh_index(m, -m)] = b[sh_index(m, m)] = p_2
        if m + 1 < bands:
            b[sh_index(m + 1, -m)] = b[sh_index(m + 1, m)] = p_1
        for l in range(m + 2, bands):
            p = ((2 * l - 1) * p_1 * z - (l + m - 1) * p_2) / (l - m)
            p_2, p_1 = p_1, p
            b[sh_index(l, -m)] = b[sh_index(l, m)] = p
    cm, sm = x, y
    for m in range(1, bands):
        for l in range(m, bands):
            b[sh_index(l, -m)] *= sm
            b[sh_index(l, m)] *= cm
        cm, sm = cm * x - sm * y, sm * x + cm * y
    return b


def sh9(x: float, y: float, z: float) -> list[float]:
    """Y_lm of l <= 2 at a unit direction, Filament's normalised real basis (with its signs)."""
    return [k * b for k, b in zip(ki(3), sh_basis(3, x, y, z))]


def _basis_scale() -> tuple[float, ...]:
    """sqrt(2)^[m != 0] K(l, m) times |basis / polynomial|, the ratio taken exactly (in fractions) at a
    unit direction with rational components where no polynomial vanishes (it holds everywhere)."""
    d = (Fraction(2, 7), Fraction(3, 7), Fraction(6, 7))
    return tuple(k * float(abs(b / poly(*d))) for k, b, poly in zip(ki(3), sh_basis(3, *d), SH9_POLYNOMIALS))


def cosine_band(l: int) -> Fraction:
    """Â_l / π: the clamped cosine lobe's zonal coefficient over π (CubemapSH::computeTruncatedCosSh)."""
    if l == 0:
        return Fraction(1)
    if l == 1:
        return Fraction(2, 3)
    if l % 2:
        return Fraction(0)
    half = l // 2
    a0 = Fraction(1 if half % 2 else -1, (l + 2) * (l - 1))
    a1 = Fraction(math.factorial(l), math.factorial(half) * math.factorial(half) * 2 ** l)
    return 2 * a0 * a1


SH9_SCALE = _basis_scale()
"""Y_lm = SH9_SCALE[i] · SH9_POLYNOMIALS[i](x, y, z) (envbake's basis, no Condon-Shortley sign)."""

IRRADIANCE_BAND = tuple(float(cosine_band(l)) for l, _ in SH9_ORDER)
"""Per coefficient, E/π = IRRADIANCE_BAND · radiance (1, 2/3, 1/4 by band)."""

IRRADIANCE_POLY_SCALE = tuple(math.pi * band * scale for band, scale in zip(IRRADIANCE_BAND, SH9_SCALE))
"""Per coefficient, π · cosine_band(l) · SH9_SCALE: E(n) = Σ IRRADIANCE_POLY_SCALE[i] L_i polynomial_i(n)."""

SH9_BASIS = ("real SH, l <= 2, in world x, y, z (right-handed, +Y up), order Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, "
             "Y20, Y21, Y22 = {0:.6f}; {1:.6f} (y, z, x); {4:.6f} xy, {5:.6f} yz, {6:.6f} (3z^2 - 1), "
             "{7:.6f} xz, {8:.6f} (x^2 - y^2); irradiance: diffuse = albedo * sum c_i Y_i(n) (E/pi)"
             ).format(*SH9_SCALE)
"""The manifest's description of the basis, its constants printed to six decimals."""
