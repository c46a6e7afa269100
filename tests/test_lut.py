"""envbake lut: the split-sum BRDF LUT against an independent float64 quadrature (tests/reference/lut.py).

The reference itself is checked first: the issue's known values, the r -> 0 closed form, convergence
when its nodes double, and a brute-force rule over the l hemisphere that shares none of its changes of
variable. The kernel's table is then held to 1e-3 absolute on a strided grid plus the grazing columns
and the roughest and smoothest rows, for both NDFs and both geometry terms.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from envbake import containers
from envbake.errors import OptionError
from envbake.lut import LUT_DEFAULTS, LutOptions, bake, lut
from tests.conftest import run_cli
from tests.reference import lut as ref

COMBOS = [(n, g) for n in ("ggx", "beckmann") for g in ("correlated", "schlick")]
KNOWN_GGX_CORRELATED = [((0.5, 0.5), (0.8349, 0.0223)), ((0.25, 0.5), (0.7593, 0.0808)),
                        ((0.5, 1.0), (0.4477, 0.0030))]
TOLERANCE = 1e-3


def _check_texels(size: int):
    """(rows, cols) to compare: every 32nd texel, the three grazing columns, the last two and first rows."""
    stride = np.arange(0, size, 32)
    cols = np.unique(np.r_[stride, 0, 1, 2, 5, size - 1])
    rows = np.unique(np.r_[stride, 0, size - 2, size - 1, 3 * size // 4])
    return rows, cols


# -- the reference -----------------------------------------------------------------------------

@pytest.mark.parametrize("point, expected", KNOWN_GGX_CORRELATED)
def test_reference_known_values(point, expected):
    a, b = ref.split_sum([point[0]], [point[1]], "ggx", "correlated")
    assert abs(a[0] - expected[0]) <= 6e-5 and abs(b[0] - expected[1]) <= 6e-5, (a, b)


@pytest.mark.parametrize("ndf, geometry", COMBOS)
def test_reference_smooth_limit(ndf, geometry):
    mu = np.linspace(0.05, 0.999, 40)
    a, b = ref.split_sum(mu, np.full_like(mu, 0.5 / 512), ndf, geometry)
    la, lb = ref.smooth_limit(mu)
    assert np.abs(a - la).max() < 1e-4 and np.abs(b - lb).max() < 1e-4


@pytest.mark.parametrize("ndf, geometry", COMBOS)
def test_reference_converges_when_nodes_double(ndf, geometry):
    # The hard places: grazing n.v (the horizon cuts the lobe), the roughest rows, a near-mirror row.
    mu = np.array([0.5, 1.5, 3.5, 10.5, 100.5, 300.5, 511.5]) / 512
    r = np.array([0.5, 24.5, 80.5, 255.5, 400.5, 511.5]) / 512
    m, rr = np.meshgrid(mu, r)
    base = np.stack(ref.split_sum(m, rr, ndf, geometry, 96, 24))
    double = np.stack(ref.split_sum(m, rr, ndf, geometry, 192, 48))
    assert np.abs(base - double).max() < 2e-5


@pytest.mark.parametrize("ndf, geometry", COMBOS)
@pytest.mark.parametrize("mu, r", [(0.02, 0.9), (0.3, 0.6), (0.9, 0.5), (0.05, 1.0)])
def test_reference_matches_brute_force_over_l(ndf, geometry, mu, r):
    a, b = ref.split_sum([mu], [r], ndf, geometry)
    la, lb = ref.split_sum_lspace(mu, r, ndf, geometry, n=300)
    assert abs(a[0] - la) < 1e-6 and abs(b[0] - lb) < 1e-6


def test_reference_lambda_closed_forms():
    # GGX: Lambda(theta) at alpha tan = sqrt(8) is (-1 + 3)/2 = 1; Beckmann at a = 1/(alpha tan) -> inf is 0
    # and matches its small-a series 1/(2 a sqrt(pi)) - 1/2.
    c = 1 / np.sqrt(1 + 8.0)                      # tan = sqrt(8)
    assert ref.smith_lambda(1.0, c, "ggx") == pytest.approx(1.0, abs=1e-12)
    assert ref.smith_lambda(0.01, 0.999, "beckmann") == pytest.approx(0.0, abs=1e-12)
    a = 1e-3
    cos_t = 1 / np.sqrt(1 + (1 / (0.5 * a)) ** 2)  # alpha 0.5, tan = 1/(alpha a)
    assert ref.smith_lambda(0.5, cos_t, "beckmann") == pytest.approx(1 / (2 * a * np.sqrt(np.pi)) - 0.5, rel=1e-5)


# -- the kernel --------------------------------------------------------------------------------

@pytest.mark.parametrize("ndf, geometry", COMBOS)
def test_lut_matches_reference(ndf, geometry):
    table = bake(LutOptions(ndf=ndf, geometry=geometry))
    assert table.shape == (512, 512, 2) and table.dtype == np.float32
    assert np.isfinite(table).all() and (table >= 0).all()
    rows, cols = _check_texels(512)
    expected = ref.lut_grid(512, ndf, geometry, rows=rows, cols=cols)
    error = np.abs(table[np.ix_(rows, cols)] - expected)
    assert error.max() < TOLERANCE, f"max error {error.max():.2e}"


def test_lut_known_value_at_centre():
    # A 1 x 1 table's only texel sits at (n.v, r) = (0.5, 0.5).
    a, b = bake(LutOptions(size=1))[0, 0]
    assert abs(a - 0.8349) < 2e-4 and abs(b - 0.0223) < 2e-4


def test_lut_smooth_row_is_the_mirror_limit():
    table = bake(LutOptions(size=128))
    mu = (np.arange(128) + 0.5) / 128
    keep = mu > 0.05
    la, lb = ref.smooth_limit(mu)
    assert np.abs(table[0, keep, 0] - la[keep]).max() < 5e-4
    assert np.abs(table[0, keep, 1] - lb[keep]).max() < 5e-4


def test_multiscatter_is_filaments_dfg_pair():
    single = bake(LutOptions(size=64))
    multi = bake(LutOptions(size=64, multiscatter=True))
    np.testing.assert_allclose(multi[..., 0], single[..., 1], atol=1e-6)
    np.testing.assert_allclose(multi[..., 1], single[..., 0] + single[..., 1], atol=2e-6)


def test_kernel_matches_its_numpy_twin():
    # The benchmark's numpy version must be the same estimator, not merely a similar one.
    for ndf, geometry in (("ggx", "correlated"), ("beckmann", "schlick")):
        twin = ref.estimator_numpy(48, ndf, geometry)
        np.testing.assert_allclose(bake(LutOptions(size=48, ndf=ndf, geometry=geometry)), twin, atol=2e-6)


def test_bake_is_deterministic():
    options = LutOptions(size=96, ndf="beckmann")
    assert bake(options).tobytes() == bake(options).tobytes()


def test_bad_options_raise_option_error():
    for options in (LutOptions(size=0), LutOptions(samples=1), LutOptions(ndf="phong"),
                    LutOptions(geometry="smith"), LutOptions(format="rgba16f")):
        with pytest.raises(OptionError):
            bake(options)


def test_progress_reaches_total():
    calls = []
    bake(LutOptions(size=200), progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == calls[-1][1] and len(calls) == calls[-1][1]


# -- files -------------------------------------------------------------------------------------

def test_lut_writes_ktx2_with_sidecar(tmp_path):
    out = tmp_path / "brdf_lut.ktx2"
    result = lut(out, LutOptions(size=64))
    data = containers.read(out)
    assert data.kind == "2d" and data.width == 64 and data.height == 64 and data.format == "rg16f"
    assert data.key_values.get("KTXorientation") == "rd"
    level = data.levels[0]
    expected = bake(LutOptions(size=64))
    np.testing.assert_allclose(level, expected.astype(np.float16).astype(np.float32), atol=0)
    assert result.texture.levels[0].shape == (64, 64, 2)
    side = json.loads((tmp_path / "brdf_lut.ktx2.json").read_text())
    for key in ("axes", "orientation", "channels", "ndf", "geometry", "samples", "multiscatter"):
        assert key in side
    assert side["orientation"] == "rd" and side["ndf"] == "ggx" and side["samples"] == LUT_DEFAULTS.samples
    assert side["multiscatter"] is False and side["texture"]["vk_format"] == "VK_FORMAT_R16G16_SFLOAT"


def test_cli_lut_defaults_and_determinism(tmp_path):
    run_cli("lut", "--size", "64", "--quiet", cwd=tmp_path, check=0)
    first = (tmp_path / "brdf_lut.ktx2").read_bytes()
    run_cli("lut", "--size", "64", "--quiet", cwd=tmp_path, check=0)
    assert (tmp_path / "brdf_lut.ktx2").read_bytes() == first
    assert (tmp_path / "brdf_lut.ktx2.json").exists()


@pytest.mark.parametrize("container, ext", [("dds", ".dds"), ("exr", ".exr")])
def test_cli_lut_other_containers(tmp_path, container, ext):
    proc = run_cli("lut", "--size", "32", "--format", "rg32f", "--multiscatter", "--ndf", "beckmann",
                   "--geometry", "schlick", "--container", container, "--quiet", cwd=tmp_path, check=0)
    assert proc.stderr == ""
    out = tmp_path / f"brdf_lut{ext}"
    data = containers.read(out)
    expected = bake(LutOptions(size=32, format="rg32f", multiscatter=True, ndf="beckmann", geometry="schlick"))
    np.testing.assert_allclose(data.levels[0][..., :2], expected, atol=1e-7)
    side = json.loads((tmp_path / f"brdf_lut{ext}.json").read_text())
    assert side["multiscatter"] is True and side["ndf"] == "beckmann" and "Schlick" in side["geometry"]


@pytest.mark.parametrize("args", [["--size", "0"], ["--samples", "1"], ["--ndf", "phong"],
                                  ["--format", "rgba16f"], ["-o", "lut.png"]])
def test_cli_bad_options_exit_2_and_write_nothing(tmp_path, args):
    proc = run_cli("lut", *args, "--quiet", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert list(tmp_path.iterdir()) == []
