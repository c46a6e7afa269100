"""envbake prefilter: specular levels, irradiance and SH9 against brute-force sums (tests/reference/prefilter.py),
the reference itself on closed forms, seams, determinism, the CLI's outputs and errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from envbake import containers, cube, cubemap, hdri
from envbake import prefilter as pf, prefilter_plan

from .conftest import HDRI_DIR, REAL_HDRIS, run_cli
from .reference import prefilter as ref

SOURCE_SIZE = 64      # small inputs: 64-face source, levels 64 .. 2, r = 0, 0.2, 0.4, ..., 1
SUBSET = 512          # texels per level checked against the brute force (all of the smaller levels)
SUN = 3.4e4
IRRADIANCE_BARS = (0.002, 0.01)  # (median, 99th percentile) of the irradiance cube's error (issue 15)


def bars(r: float) -> tuple[float, float]:
    """(median, 99th percentile) bars of the issue for roughness r."""
    return (0.01, 0.05) if r >= 0.25 else (0.02, 0.10)


@pytest.fixture(scope="module")
def sunset():
    return hdri.read_hdri(HDRI_DIR / "sunset.exr")


@pytest.fixture(scope="module")
def chain(sunset):
    return cubemap.bake(sunset, SOURCE_SIZE)


@pytest.fixture(scope="module")
def bright_chain(sunset):
    return cubemap.bake(brightened(sunset), SOURCE_SIZE)


def brightened(env: hdri.Environment, peak: float = SUN) -> hdri.Environment:
    """The same HDRI with its sun pixels scaled so the brightest is `peak`."""
    img = env.equirect.copy()
    lum = img[..., :3] @ pf.LUMINANCE
    sun = lum > 0.1 * lum.max()
    img[sun, :3] *= np.float32(peak / lum.max())
    return hdri.Environment(env.path, env.sha256, env.width, env.height, env.layout, equirect=img)


def check_levels(chain, levels, ndf, count, ks=None):
    floor = 0.01 * np.median(ref.luminance(chain[0]))
    rng = np.random.default_rng(1)
    figures = []
    for k in ks or range(1, count):
        n = SOURCE_SIZE >> k
        r = k / (count - 1)
        dirs = cube.texel_directions(n).reshape(-1, 3)
        idx = np.arange(len(dirs)) if len(dirs) <= SUBSET else rng.choice(len(dirs), SUBSET, replace=False)
        expect = ref.specular(chain[0], ndf, r * r, dirs[idx])
        err = ref.relative_errors(levels[k].reshape(-1, 4)[idx], expect, floor)
        med, p99 = np.median(err), np.percentile(err, 99)
        figures.append((k, r, med, p99))
        bar_med, bar_p99 = bars(r)
        assert med <= bar_med and p99 <= bar_p99, f"level {k} (r = {r:.2f}): median {med:.4f}, p99 {p99:.4f}"
    return figures


@pytest.mark.slow
@pytest.mark.parametrize("ndf", ["ggx", "beckmann"])
def test_specular_matches_brute_force(chain, ndf):
    count = int(math.log2(SOURCE_SIZE))
    levels = pf.bake_specular(chain, ndf, count, pf.PREFILTER_DEFAULTS.samples)
    assert len(levels) == count and levels[0].shape == chain[0].shape
    np.testing.assert_array_equal(levels[0], chain[0])  # level 0 is the mirror: the unfiltered cube
    check_levels(chain, levels, ndf, count)


@pytest.mark.slow
def test_high_contrast_hdri_matches_brute_force():
    """courtyard.exr (a sky of ~20 over dark walls): the noise-free default meets the bars where FIS does not."""
    chain = cubemap.bake(hdri.read_hdri(HDRI_DIR / "courtyard.exr"), SOURCE_SIZE)
    count = int(math.log2(SOURCE_SIZE))
    check_levels(chain, pf.bake_specular(chain, "ggx", count), "ggx", count, ks=(1, 2, 3))


@pytest.mark.slow
def test_bright_sun_no_fireflies(bright_chain):
    """A 3.4e4 sun: the bars still hold on every level (its excess is summed exactly, not sampled)."""
    chain = bright_chain
    assert ref.luminance(chain[0]).max() > 1e3  # the sun survives the bake as a bright source
    count = int(math.log2(SOURCE_SIZE))
    check_levels(chain, pf.bake_specular(chain, "ggx", count, pf.PREFILTER_DEFAULTS.samples), "ggx", count)


@pytest.mark.slow
def test_fis_needs_the_sun_list(bright_chain):
    """With a 3.4e4 sun, FIS (method="fis") meets the bars only because the sun's excess is summed exactly."""
    chain = bright_chain
    count = int(math.log2(SOURCE_SIZE))
    with_sun = pf.bake_specular(chain, "ggx", count, 256, method="fis")
    check_levels(chain, with_sun, "ggx", count, ks=(1, 2))
    plain = pf.split_sun(chain[0], max_texels=0, contrast=1e30)
    assert len(plain.sun_dir) == 0
    levels = pf.bake_specular(chain, "ggx", count, 256, split=plain, method="fis")
    with pytest.raises(AssertionError):
        check_levels(chain, levels, "ggx", count, ks=(1, 2))


def irradiance_errors(chain, irr, count: int | None = None) -> np.ndarray:
    """Relative luminance error of an irradiance cube against the brute-force cosine sum over chain[0],
    at every texel or at `count` random ones (dark texels against 1 % of the median)."""
    dirs = cube.texel_directions(irr.shape[1]).reshape(-1, 3)
    idx = np.arange(len(dirs)) if count is None else np.random.default_rng(0).choice(len(dirs), count, replace=False)
    expect = ref.irradiance(chain[0], dirs[idx])
    return ref.relative_errors(irr.reshape(-1, 4)[idx], expect, 0.01 * np.median(ref.luminance(chain[0])))


def check_irradiance(err: np.ndarray, what: str) -> None:
    med, p99 = np.median(err), np.percentile(err, 99)
    bar_med, bar_p99 = IRRADIANCE_BARS
    assert med <= bar_med and p99 <= bar_p99, f"{what}: irradiance median {med:.2e}, p99 {p99:.2e}"


def low_sun(elevation: float, azimuth: float, peak: float = 1e5, width: int = 512) -> hdri.Environment:
    """A 2:1 equirect: a dim sky (0.5 at the horizon to 1 at the zenith) over a dark ground (0.01), and a
    sun of `peak` within 0.75° of its centre (a few texels) whose aureole falls as peak·(0.75°/θ)²,
    like the glare around a real sun: a few thousand texels above 16x the median, more than the
    sun list holds. Directions in degrees; azimuth from +X toward +Z."""
    h = width // 2
    u, v = np.meshgrid((np.arange(width) + 0.5) / width, (np.arange(h) + 0.5) / h)
    d = cube.equirect_direction(u, v)
    e, a = math.radians(elevation), math.radians(azimuth)
    sun = np.array([math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)])
    theta = np.degrees(np.arccos(np.clip(d @ sun, -1.0, 1.0)))
    above = d[..., 1] > 0
    radiance = np.where(above, 0.5 + 0.5 * d[..., 1] + peak * (0.75 / np.maximum(theta, 0.75)) ** 2, 0.01)
    img = np.ones((h, width, 4), np.float32)
    img[..., :3] = radiance[..., None] * np.array([1.0, 0.9, 0.8])
    return hdri.Environment(f"low_sun_{elevation}.exr", "", width, h, "equirect", equirect=img)


@pytest.mark.slow
def test_irradiance_matches_brute_force(chain, bright_chain):
    for chain in (chain, bright_chain):
        irr = pf.bake_irradiance(chain)
        assert irr.shape == (6, 32, 32, 4)
        check_irradiance(irradiance_errors(chain, irr), "sunset.exr")


@pytest.mark.parametrize("elevation", [1, 3, 10, 45, 90])
def test_irradiance_low_sun(elevation):
    """Issue 15: a 10⁵ sun with its aureole at any elevation over a dim sky, 128² source. The old cube
    (the cosine taken at the texel centres of a 16² rest mip) missed by 1.1-2.5 % at the 99th
    percentile: a mip texel holding the aureole's clamped rest beside the dark ground, seen by
    normals whose terminator crosses it. Its SH9 still matches the exact projection."""
    chain = cubemap.bake(low_sun(elevation, azimuth=37.3 + 23.0 * elevation), 128)  # azimuth: off any texel grid
    assert ref.luminance(chain[0]).max() > 5e4
    check_irradiance(irradiance_errors(chain, pf.bake_irradiance(chain), 1024), f"sun at {elevation}°")
    exact = ref.sh9(chain[0])
    assert np.abs(np.array(pf.project_sh9(chain[0])["radiance"]) - exact).max() <= 0.005 * np.abs(exact[0]).max()


HDRIS = [HDRI_DIR / f"{name}.exr" for name in REAL_HDRIS]  # sample_hdris/sunset.exr is the same file as tests/data's


@pytest.mark.slow
@pytest.mark.parametrize("path", HDRIS, ids=lambda p: p.stem)
def test_irradiance_real_hdris(path):
    """The real HDRIs (tests/data/hdri, and the committed sunset.exr) at the default 256² source: the old
    cube missed studio.exr (lights 2·10⁴ x its median) by 1.4 % at the 99th percentile."""
    chain = cubemap.bake(hdri.read_hdri(path), 256)
    check_irradiance(irradiance_errors(chain, pf.bake_irradiance(chain), 384), path.name)


def test_irradiance_is_the_exact_sum():
    """Up to IRRADIANCE_ROWS across, the cube is the brute-force sum itself to float32 rounding, every
    channel of every texel: random texels over three decades, and 40 of 10⁵ (the sun list)."""
    rng = np.random.default_rng(3)
    faces = np.ones((6, 32, 32, 4), np.float32)
    faces[..., :3] = 10.0 ** rng.uniform(0, 3, (6, 32, 32, 3))
    faces.reshape(-1, 4)[rng.choice(6 * 32 * 32, 40, replace=False), :3] = 1e5
    assert len(pf.split_sun(faces).sun_dir) == 40
    irr = pf.bake_irradiance([faces])
    expect = ref.irradiance(faces, cube.texel_directions(32).reshape(-1, 3))
    np.testing.assert_allclose(irr[..., :3].reshape(-1, 3), expect, rtol=1e-5)


def test_irradiance_from_a_coarser_mip(monkeypatch):
    """A source wider than IRRADIANCE_ROWS has its rest summed on that mip (the sun list stays exact):
    still within the bars."""
    monkeypatch.setattr(pf, "IRRADIANCE_ROWS", 64)
    chain = cubemap.bake(low_sun(3, azimuth=200.0), 128)
    check_irradiance(irradiance_errors(chain, pf.bake_irradiance(chain), 1024), "128² source on its 64² mip")


def test_sh9_matches_exact_projection(bright_chain):
    sh = pf.project_sh9(bright_chain[0])
    exact = ref.sh9(bright_chain[0])
    radiance = np.array(sh["radiance"])
    assert radiance.shape == (9, 3)
    assert np.abs(radiance - exact).max() <= 0.005 * np.abs(exact[0]).max()
    band = np.array([1, 2 / 3, 2 / 3, 2 / 3, 0.25, 0.25, 0.25, 0.25, 0.25])[:, None]
    np.testing.assert_allclose(np.array(sh["irradiance"]), radiance * band, rtol=1e-12)


def test_edges_are_seamless(chain):
    """Across face edges no jump exceeds twice the largest jump between interior neighbours."""
    levels = pf.bake_specular(chain, "ggx", int(math.log2(SOURCE_SIZE)), pf.PREFILTER_DEFAULTS.samples)
    for k, level in enumerate(levels[1:], 1):
        if level.shape[1] < 4:
            continue  # 2 x 2 faces: every texel is an edge texel, there is no interior to compare with
        edge, interior = ref.seam_ratio(level)
        assert edge <= 2 * interior, f"level {k}: edge jump {edge:.4f} vs interior {interior:.4f}"


@pytest.mark.slow
def test_fis_kernel_is_the_numpy_estimator(sunset, monkeypatch):
    """The FIS kernel computes exactly the estimator written out in numpy (same samples, same mips)."""
    chain = cubemap.bake(sunset, 32)
    split = pf.split_sun(chain[0])
    bare = pf.SunSplit(split.rest, split.sun_dir[:0], split.sun_rgb[:0], split.threshold)
    monkeypatch.setattr(prefilter_plan, "FIS_SAMPLE_COST", 0)  # force FIS on every level
    got = pf.bake_specular(chain, "ggx", 5, 64, split=bare, method="fis")[1]  # level 1: 16-face, r = 0.25
    h, mips = pf.fis_samples("ggx", 0.25 ** 2, 64, 32)
    want = ref.fis_numpy(bare.rest_chain().levels, h, mips, 16)
    np.testing.assert_allclose(got[..., :3], want[..., :3], rtol=2e-4, atol=1e-6 * np.abs(want).max())


# -- the reference on closed forms --------------------------------------------------------------


def test_reference_constant_environment():
    faces = np.full((6, 16, 16, 3), 2.5)
    dirs = cube.texel_directions(4).reshape(-1, 3)
    np.testing.assert_allclose(ref.specular(faces, "ggx", 0.3, dirs), 2.5, rtol=1e-12)
    np.testing.assert_allclose(ref.irradiance(faces, dirs), 2.5, rtol=2e-3)  # ∫ cos / π = 1
    sh = ref.sh9(faces)
    np.testing.assert_allclose(sh[0], 2.5 * 0.282095 * 4 * math.pi, rtol=1e-9)
    assert np.abs(sh[1:]).max() < 1e-9


def test_reference_upper_hemisphere_irradiance():
    """L = 1 above the horizon: E/π = 1 looking up, 0 looking down, 1/2 looking sideways."""
    n = 64
    faces = (cube.texel_directions(n)[..., 1:2] > 0).astype(np.float64).repeat(3, -1)
    got = ref.irradiance(faces, np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0]], float))[:, 0]
    np.testing.assert_allclose(got, [1.0, 0.0, 0.5], atol=1e-2)


def test_reference_sh9_of_linear_light():
    """L = y projects onto Y1-1 only, with coefficient 0.488603 · 4π/3."""
    faces = cube.texel_directions(64)[..., 1:2].repeat(3, -1)
    sh = ref.sh9(faces)[:, 0]
    assert abs(sh[1] - 0.488603 * 4 * math.pi / 3) < 1e-3
    assert np.abs(np.delete(sh, 1)).max() < 1e-9


@pytest.mark.parametrize("ndf", ["ggx", "beckmann"])
def test_reference_weights_integrate_to_lobe_integral(ndf):
    """Σ D(h) max(n·l, 0) Ω over a fine cube approaches ∫ D max(n·l, 0) dω (the sun list's divisor)."""
    faces = np.ones((6, 96, 96, 3))
    dirs, omega, _ = ref.source_table(faces)
    n = np.array([[0.3, 0.8, -0.52]])
    n /= np.linalg.norm(n)
    total = (ref._weights(ndf, 0.5, n, dirs) * omega).sum()
    assert abs(total / pf.lobe_integral(ndf, 0.5) - 1) < 2e-3
    # narrow-lobe limit: for small α almost every l is near n, so the integral tends to 4 (dω_l = 4 n·h dω_h)
    assert abs(pf.lobe_integral(ndf, 0.01) - 4) < 1e-2


def test_reference_mirror_limit():
    """α → 0: the reference returns the texel itself."""
    rng = np.random.default_rng(0)
    faces = 0.5 + rng.random((6, 8, 8, 3))
    dirs = cube.texel_directions(8).reshape(-1, 3)
    np.testing.assert_allclose(ref.specular(faces, "ggx", 1e-3, dirs), faces.reshape(-1, 3), rtol=1e-4)


# -- the command --------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_writes_the_set(sunset, tmp_path):
    out = tmp_path / "ibl"
    run_cli("prefilter", sunset.path, "-o", out, "--size", "32", "--skybox", "--quiet", check=0)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "ibl" and manifest["source"]["width"] == 1024
    assert set(manifest["conventions"]) >= {"world", "equirect", "cube"}
    spec = manifest["specular"]
    assert spec["file"] == "specular.ktx2" and spec["ndf"] == "ggx" and spec["face_size"] == 32
    assert [lv["roughness"] for lv in spec["levels"]] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert [lv["alpha"] for lv in spec["levels"]] == [0.0, 0.0625, 0.25, 0.5625, 1.0]
    assert manifest["irradiance"] == {"file": "irradiance.ktx2", "format": "rgba16f", "face_size": 32,
                                      "value": "E/pi"}
    assert len(manifest["sh9"]["radiance"]) == 9 and len(manifest["sh9"]["irradiance"][0]) == 3
    assert "Y00" in manifest["sh9"]["basis"]
    specular = containers.read(out / "specular.ktx2")
    assert specular.kind == "cube" and [lv.shape[1] for lv in specular.levels] == [32, 16, 8, 4, 2]
    assert containers.read(out / "irradiance.ktx2").width == 32
    assert containers.read(out / "skybox.ktx2").extras["level_count"] == 6
    # The file holds what the library computes (to half precision).
    chain = cubemap.bake(sunset, 32)
    levels = pf.bake_specular(chain, "ggx", 5, 64)
    for got, want in zip(specular.levels, levels):
        np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-4)


@pytest.mark.slow
def test_cli_is_deterministic(sunset, tmp_path):
    for name in ("a", "b"):
        run_cli("prefilter", sunset.path, "-o", tmp_path / name, "--size", "16", "--ndf", "beckmann",
                "--container", "dds", "--quiet", check=0)
    for f in ("specular.dds", "irradiance.dds", "manifest.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


@pytest.mark.slow
def test_cli_no_irradiance_and_default_folder(sunset, tmp_path):
    run_cli("prefilter", sunset.path, "--size", "8", "--no-irradiance", "--container", "exr", "-q",
            cwd=tmp_path, check=0)
    out = tmp_path / "sunset_ibl"
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "specular.exr"]
    assert "irradiance" not in json.loads((out / "manifest.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("args, message", [
    (["--size", "12"], "power of two"),
    (["--size", "4"], "power of two"),
    (["--size", "64", "--levels", "7"], "--levels"),
    (["--levels", "1"], "--levels"),
    (["--samples", "0"], "--samples"),
])
def test_cli_bad_options_exit_2(sunset, tmp_path, args, message):
    proc = run_cli("prefilter", sunset.path, "-o", tmp_path / "x", *args, check=2)
    assert message in proc.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_cli_bad_input_exit_1(tmp_path):
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an image at all")
    for path in (bad, tmp_path / "missing.exr"):
        proc = run_cli("prefilter", path, "-o", tmp_path / "x", check=1)
        assert proc.stderr.count("\n") == 1 and str(path) in proc.stderr
    assert not (tmp_path / "x").exists()
