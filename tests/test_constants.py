"""Constants defined once: the SH basis and irradiance constants derived in envbake/sh.py against
closed forms, an orthonormality quadrature and the published values; the NDF ids against the
kernels' defines; every module using the one definition."""

from __future__ import annotations

import math
import re
import tomllib
from fractions import Fraction

import numpy as np
import pytest

from envbake import constants, sh
from tests.conftest import ROOT

PUBLISHED_SH9 = (0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392, 1.092548, 0.546274)


def test_sh9_scale_matches_closed_forms_and_published_values():
    """Sloan's "Stupid SH tricks" forms, and the six-digit values Filament's shader and cmgen use."""
    pi = math.pi
    closed = (math.sqrt(1 / (4 * pi)), *[math.sqrt(3 / (4 * pi))] * 3, *[math.sqrt(15 / (4 * pi))] * 2,
              math.sqrt(5 / (16 * pi)), math.sqrt(15 / (4 * pi)), math.sqrt(15 / (16 * pi)))
    assert sh.SH9_SCALE == pytest.approx(closed, rel=1e-14)
    assert [round(c, 6) for c in sh.SH9_SCALE] == list(PUBLISHED_SH9)


def test_sh9_basis_is_orthonormal_and_the_polynomials_times_the_scale():
    """Σ Y_i Y_j dω = δ_ij by Gauss-Legendre in cos θ x a uniform rule in φ (exact for degree 4);
    Filament's basis (with its signs) is ± SH9_SCALE x polynomial at random directions."""
    mu, w_mu = np.polynomial.legendre.leggauss(8)
    phi = (np.arange(16) + 0.5) * 2 * np.pi / 16
    mu, phi = np.meshgrid(mu, phi, indexing="ij")
    weight = np.meshgrid(w_mu, np.full(16, 2 * np.pi / 16), indexing="ij")
    weight = weight[0] * weight[1]
    s = np.sqrt(1 - mu * mu)
    x, y, z = s * np.cos(phi), s * np.sin(phi), mu
    ys = np.stack([c * p(x, y, z) * np.ones_like(x) for c, p in zip(sh.SH9_SCALE, sh.SH9_POLYNOMIALS)])
    gram = np.einsum("iab,jab,ab->ij", ys, ys, weight)
    assert np.abs(gram - np.eye(9)).max() < 1e-12
    rng = np.random.default_rng(3)
    for d in rng.standard_normal((20, 3)):
        d = d / np.linalg.norm(d)
        basis = np.array(sh.sh9(*d))
        poly = np.array([c * p(*d) for c, p in zip(sh.SH9_SCALE, sh.SH9_POLYNOMIALS)])
        assert np.abs(np.abs(basis) - np.abs(poly)).max() < 1e-13


def test_cosine_band_is_the_clamped_cosine_lobe():
    """Â_l / π = 2 ∫_0^1 μ P_l(μ) dμ (Ramamoorthi & Hanrahan), by Gauss-Legendre on [0, 1]."""
    nodes, weights = np.polynomial.legendre.leggauss(16)
    mu, w = 0.5 * (nodes + 1), 0.5 * weights
    for l in range(7):
        p_l = np.polynomial.legendre.Legendre.basis(l)(mu)
        assert float(sh.cosine_band(l)) == pytest.approx(2 * float(np.sum(w * mu * p_l)), abs=1e-14)
    assert [sh.cosine_band(l) for l in range(5)] == [1, Fraction(2, 3), Fraction(1, 4), 0, Fraction(-1, 24)]
    assert sh.IRRADIANCE_BAND == (1.0, 2 / 3, 2 / 3, 2 / 3, 0.25, 0.25, 0.25, 0.25, 0.25)


def test_irradiance_polynomial_constants_match_babylon():
    """π cosine_band(l) x SH9_SCALE against the constants of Babylon's SphericalPolynomial.FromHarmonics
    to their printed precision: x, y, z 1.02333; xx, yy, zz from l00 0.886227 (Babylon's source has
    0.886277, a transposition of sqrt(π) / 2 = 0.8862269); l20 0.247708 (zz: 0.495417, twice it,
    rounded up in the last place); l22 0.429043; xy, yz, zx 0.858086."""
    k = sh.IRRADIANCE_POLY_SCALE
    assert k[0] == pytest.approx(math.sqrt(math.pi) / 2, rel=1e-14)
    assert k[1] == pytest.approx(math.sqrt(math.pi / 3), rel=1e-14)
    for value, published, digits in ((k[0], 0.886227, 6), (k[1], 1.02333, 5), (k[2], 1.02333, 5), (k[3], 1.02333, 5),
                                     (k[4], 0.858086, 6), (k[5], 0.858086, 6), (k[6], 0.247708, 6),
                                     (k[7], 0.858086, 6), (k[8], 0.429043, 6)):
        assert round(value, digits) == published
    assert abs(2 * k[6] - 0.495417) <= 1.5e-6


def test_sh9_basis_text_names_the_published_constants():
    """The manifest's basis text (unchanged since the constants were typed in)."""
    assert sh.SH9_BASIS == (
        "real SH, l <= 2, in world x, y, z (right-handed, +Y up), order Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, "
        "Y20, Y21, Y22 = 0.282095; 0.488603 (y, z, x); 1.092548 xy, 1.092548 yz, 0.315392 (3z^2 - 1), "
        "1.092548 xz, 0.546274 (x^2 - y^2); irradiance: diffuse = albedo * sum c_i Y_i(n) (E/pi)")


def test_ndf_ids_are_the_kernels_defines():
    from envbake.options import NDFS
    assert tuple(constants.NDF_IDS) == NDFS
    defines = dict(re.findall(r"#define NDF_(\w+) (\d+)", (ROOT / "kernels" / "microfacet.h").read_text()))
    assert {name.lower(): int(value) for name, value in defines.items()} == constants.NDF_IDS
    for kernel in (ROOT / "kernels").glob("*.cl"):  # the ids are defined in microfacet.h alone
        assert "#define NDF_" not in kernel.read_text(), kernel.name


def test_constants_are_defined_once():
    """The stages use envbake.constants' and envbake.sh's objects, not copies."""
    from envbake import babylon_env, ibl_writers, prefilter, sdf
    from envbake import preview as pv
    assert prefilter.LUMINANCE is constants.LUMINANCE and pv.LUMINANCE is constants.LUMINANCE
    assert sdf.FLOAT32_MAX is constants.FLOAT32_MAX and pv.FLOAT32_MAX is constants.FLOAT32_MAX
    assert constants.FLOAT32_MAX == float(np.float32(3.4028235e38))
    assert ibl_writers.FILAMENT_SH_SCALE is sh.SH9_SCALE and prefilter.SH9_BASIS is sh.SH9_BASIS
    assert babylon_env.IRRADIANCE_POLY_SCALE is sh.IRRADIANCE_POLY_SCALE
    typed = re.compile(r"0\.282095|0\.488603|1\.092548|0\.315392|0\.546274|0\.886\d+|1\.0233\d*|0\.2477\d+")
    for path in ("envbake/prefilter.py", "envbake/babylon_env.py", "kernels/prefilter.cl"):
        assert not typed.search((ROOT / path).read_text()), path


def test_every_package_is_listed_for_the_wheel():
    """pyproject's [tool.setuptools] packages names every folder of envbake/ that is a package."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"envbake." + p.parent.name for p in (ROOT / "envbake").glob("*/__init__.py")} | {"envbake"}
    assert found <= listed, found - listed
