"""envbake preview: the split-sum sheet against its Monte Carlo reference and a brute-force texel sum,
distance-field soft shadows against the hard-shadow panel, the LUT sheet, HTML pages and bad input."""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import envbake.preview as pv
from envbake.hdri import read_hdri
from tests.conftest import SAMPLE_HDRI, ROOT, run_cli
from tests.reference import lut as lut_ref
from tests.reference import preview as ref

TORUS = ROOT / "sample_meshes" / "torus.obj"
SHEET = dict(width=576, height=192, columns=9)   # 64 x 32 cells: spheres of ~29 px


def _write_exr(path, rgb):
    import OpenImageIO as oiio
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, "float"))
    out.write_image(np.ascontiguousarray(rgb, np.float32))
    out.close()


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("preview")
    run_cli("prefilter", SAMPLE_HDRI, "-o", tmp / "sunset_ibl", "--size", "64", "-q", check=0)
    run_cli("lut", "-o", tmp / "lut.ktx2", "--size", "64", "-q", check=0)
    run_cli("sdf", TORUS, "-o", tmp / "torus.ktx2", "--resolution", "64", "-q", check=0)
    return tmp


@pytest.fixture(scope="module")
def sunset_sheet(bakes):
    opts = pv.PreviewOptions(**SHEET, samples=256, convergence=True, lut=str(bakes / "lut.ktx2"))
    return pv.preview(bakes / "sunset_ibl", bakes / "sheet.png", opts)


# -- the reference itself, on closed forms --------------------------------------------------------

def test_reference_white_furnace():
    """Constant radiance 1: albedo + F0 A + B (A, B from the independent LUT quadrature)."""
    env = np.ones((128, 256, 3))
    table = ref.texel_directions(128, 256)
    assert table[1].sum() == pytest.approx(4 * np.pi, rel=1e-12)
    n = np.array([0.0, 0.0, 1.0])
    for nv in (0.3, 0.7, 0.95):
        v = np.array([np.sqrt(1 - nv * nv), 0.0, nv])
        for r in (0.5, 1.0):
            a, b = (float(x[0]) for x in lut_ref.split_sum([nv], [r]))
            assert ref.shade(env, n, v, r, "ggx", 0.0, 0.8, table)[0] == pytest.approx(0.8 + b, abs=3e-3)
            assert ref.shade(env, n, v, r, "ggx", 1.0, 0.0, table)[0] == pytest.approx(a + b, rel=1e-2)
            assert ref.shade(env, n, v, r, "beckmann", 0.04, 0.0, table)[0] == pytest.approx(
                float(sum(x[0] * w for x, w in zip(lut_ref.split_sum([nv], [r], "beckmann"), (0.04, 1.0)))), rel=1e-2)


@pytest.mark.slow
def test_kernel_reference_matches_brute_force(sunset_sheet):
    """The Monte Carlo reference (kernel) against the exact texel sum at sampled sphere pixels, r >= 0.25."""
    env = read_hdri(SAMPLE_HDRI).equirect
    table = ref.texel_directions(*env.shape[:2])
    height = 32
    n, v, col, hit = ref.sphere_pixels(SHEET["width"], height, SHEET["columns"])
    rng = np.random.default_rng(7)
    for name, f0, albedo in (("metal", 1.0, 0.0), ("dielectric", 0.04, 0.5)):
        mc = sunset_sheet.layers[f"{name}_reference"]
        assert np.array_equal(mc[..., 3] >= 0, hit)
        errors = []
        for c in (2, 4, 6, 8):
            ys, xs = np.nonzero(hit & (col[None, :] == c))
            for k in rng.choice(len(ys), 3, replace=False):
                y, x = ys[k], xs[k]
                exact = ref.shade(env, n[y, x], v[y, x], c / 8, "ggx", f0, albedo, table)
                errors.append(abs(mc[y, x, :3] @ pv.LUMINANCE - exact @ pv.LUMINANCE) / (exact @ pv.LUMINANCE))
        assert np.mean(errors) < 0.02, (name, np.round(errors, 4))
        assert np.max(errors) < 0.08, (name, np.round(errors, 4))


@pytest.mark.slow
def test_constant_environment_split_sum_equals_reference(tmp_path):
    """Radiance 1 everywhere: both rows are A + B (metal) and albedo + F0 A + B (dielectric)."""
    _write_exr(tmp_path / "white.exr", np.ones((64, 128, 3)))
    run_cli("prefilter", tmp_path / "white.exr", "-o", tmp_path / "ibl", "--size", "16", "-q", check=0)
    result = pv.preview(tmp_path / "ibl", tmp_path / "w.png", pv.PreviewOptions(width=384, height=192, columns=6, samples=64))
    for name in ("metal", "dielectric"):
        for entry in result.figures[name]:
            assert entry["pixel_error"] < 0.02, (name, entry)
    n, v, col, hit = ref.sphere_pixels(384, 32, 6)
    nv = np.sum(n * v, axis=-1)[hit]
    r = (col[None, :] / 5.0 * np.ones_like(hit))[hit]
    a, b = lut_ref.split_sum(np.maximum(nv, 1e-3), r)
    metal = result.layers["metal_reference"][..., 1][hit]
    assert np.median(np.abs(metal - (a + b)) / (a + b)) < 0.01


# -- what the sheet must show ----------------------------------------------------------------------

def test_split_sum_matches_reference(sunset_sheet):
    """Mean relative luminance error per sphere <= 3 % for r >= 0.25 (sunset.exr, both materials)."""
    for name in ("metal", "dielectric"):
        stats = sunset_sheet.figures[name]
        assert [e["roughness"] for e in stats] == pytest.approx(np.linspace(0, 1, 9))
        for entry in stats:
            if entry["roughness"] >= 0.25:
                assert entry["relative_error"] <= 0.03, (name, entry)
    # The split sum loses accuracy at grazing angles: the metal's grazing pixels are worse than its interior.
    rough = [e for e in sunset_sheet.figures["metal"] if e["roughness"] >= 0.25]
    assert all(e["grazing_pixel_error"] > e["interior_pixel_error"] for e in rough)


def test_reference_converges(sunset_sheet):
    """Doubling the reference's samples changes it less than the split sum differs from it."""
    sheet = sunset_sheet.figures["sheet"]
    assert sheet["all"]["reference_pixel_change_2x"] < 0.5 * sheet["all"]["split_sum_pixel_error"]
    for entry in sunset_sheet.figures["metal"]:
        if entry["roughness"] >= 0.25:
            assert entry["reference_pixel_change_2x"] < entry["pixel_error"], entry
            assert entry["reference_change_2x"] < 0.005


def test_sheet_files(sunset_sheet, bakes):
    import OpenImageIO as oiio
    png = bakes / "sheet.png"
    figures = json.loads(png.with_suffix(".json").read_text())
    assert figures["kind"] == "ibl" and figures["ndf"] == "ggx" and len(figures["metal"]) == 9
    buf = oiio.ImageBuf(str(png))
    assert (buf.spec().width, buf.spec().height) == (576, 192)
    assert np.array_equal(buf.get_pixels(oiio.UINT8), sunset_sheet.image)
    # six strips: split, reference, heat map per material; the skybox behind the spheres
    sky = sunset_sheet.layers["metal_split"][..., 3] < 0
    assert sky.mean() > 0.3


@pytest.mark.slow
def test_beckmann_ibl_needs_beckmann_lut(bakes, tmp_path):
    run_cli("prefilter", SAMPLE_HDRI, "-o", tmp_path / "b_ibl", "--size", "16", "--ndf", "beckmann", "-q", check=0)
    proc = run_cli("preview", tmp_path / "b_ibl", "--lut", bakes / "lut.ktx2", "-o", tmp_path / "b.png", check=1)
    assert "beckmann" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    result = pv.preview(tmp_path / "b_ibl", tmp_path / "b.png", pv.PreviewOptions(width=384, height=96, columns=6, samples=64))
    assert result.figures["ndf"] == "beckmann"
    assert all(e["relative_error"] < 0.05 for e in result.figures["dielectric"])


# -- shadows ---------------------------------------------------------------------------------------

def test_soft_shadows_harden_with_k(bakes):
    result = pv.preview(bakes / "torus.ktx2", bakes / "shadows.png", pv.PreviewOptions(width=512, height=256))
    panels = result.figures["panels"]
    partial = [panels[f"k{k}"]["penumbra_fraction"] for k in (2, 8, 32)]
    assert partial[0] > partial[1] > partial[2], partial
    assert panels["k32"]["differs_from_hard"] < panels["k2"]["differs_from_hard"]
    assert panels["hard"]["penumbra_fraction"] == 0.0 and panels["hard"]["shadow_fraction"] > 0.002
    # the estimate only darkens: hard-shadowed ground stays dark, lit ground gets an outer penumbra
    hard = result.layers["hard"][..., 3]
    ground = hard >= 0
    for k in (2, 8, 32):
        vis = result.layers[f"k{k}"][..., 3]
        assert np.all(vis[ground] <= hard[ground] + 1e-6)
    assert json.loads((bakes / "shadows.json").read_text())["panels"]["k8"] == panels["k8"]


def test_ground_plane_under_the_object(bakes):
    """The ground sits at the torus's lowest point (its mesh's min y), within half a voxel."""
    from envbake.mesh import load_mesh
    record = json.loads((bakes / "torus.ktx2.json").read_text())
    volume = pv._read_sdf_volume(bakes / "torus.ktx2", record)
    ground, centre, radius = pv.object_placement(volume, np.asarray(record["origin"]), record["voxel_size"])
    vertices = np.asarray(load_mesh(TORUS).vertices)
    assert ground == pytest.approx(vertices[:, 1].min(), abs=0.5 * record["voxel_size"])
    assert radius == pytest.approx(0.5 * np.linalg.norm(np.ptp(vertices, axis=0)), rel=0.1)


def test_ground_checker_is_filtered_not_aliased(bakes):
    """The ground's checker against a 16 x 16 supersampled one (tests/reference): in every band of
    rows out to the horizon the mean difference stays under a fifth of the checker's contrast (a
    point-sampled checker is off by about half of it there: moire). The shadows shade the ground as
    before: its colour is the fog's mix of (ambient + (1 - ambient) l.y visibility) x a checker value
    in [0.7, 0.8], with the visibility in .w."""
    from envbake.preview import sdf as sdf_panel
    result = pv.preview(bakes / "torus.ktx2", bakes / "checker.png", pv.PreviewOptions(width=512, height=256))
    record = json.loads((bakes / "torus.ktx2.json").read_text())
    volume = pv._read_sdf_volume(bakes / "torus.ktx2", record)
    h = record["voxel_size"]
    lo = np.asarray(record["origin"], np.float64)
    hi = lo + np.array(volume.shape[::-1]) * h
    ground, centre, radius = pv.object_placement(volume, lo, h)
    ph, pw = result.layers["hard"].shape[:2]
    eye, axes, tan_half = sdf_panel.camera(centre, radius, ground, pw / ph)
    checker, t = ref.ground_checker(eye, axes, tan_half, pw, ph, ground, 4 * h)
    t_far = np.linalg.norm(eye - 0.5 * (lo + hi)) + 2 * np.linalg.norm(hi - lo)
    fade = np.exp(-np.maximum(t - 0.5 * t_far, 0.0) / t_far)
    light = np.asarray(pv.PREVIEW_DEFAULTS.light) / np.linalg.norm(pv.PREVIEW_DEFAULTS.light)
    sky = np.array([0.6, 0.7, 0.85])
    for name, layer in result.layers.items():
        vis = layer[..., 3]
        seen = (vis >= 0) & np.isfinite(checker) & (fade > 0.01)
        shade = 0.15 + 0.85 * light[1] * vis
        got = (layer[..., :3] - (1 - fade[..., None]) * sky) / (fade * shade)[..., None]
        assert np.abs(got[seen] - got[seen][:, :1]).max() < 1e-3, name      # grey, as shaded
        assert got[seen].min() > 0.7 - 1e-3 and got[seen].max() < 0.8 + 1e-3, name
        err = np.abs(got[..., 1] - checker) / 0.1
        rows = np.nonzero(seen.any(axis=1))[0]
        assert rows[-1] == ph - 1 and rows[0] < ph // 4, (name, rows[0])
        bands = [err[r:r + 8][seen[r:r + 8]].mean() for r in range(rows[0], ph, 8)]
        assert max(bands) < 0.2, (name, np.round(bands, 3))
        assert err[seen].mean() < 0.1, name


@pytest.mark.slow
def test_raw_and_r8_volumes_decode_like_ktx2(bakes, tmp_path):
    """A raw r32f volume decodes to the KTX2 r16f one (to half precision), an r8 one within its band."""
    record = json.loads((bakes / "torus.ktx2.json").read_text())
    base = pv._read_sdf_volume(bakes / "torus.ktx2", record)
    h = record["voxel_size"]
    for fmt, tol in (("r32f", 2e-3), ("r8", None)):
        out = tmp_path / f"t_{fmt}.raw"
        run_cli("sdf", TORUS, "-o", out, "--resolution", "64", "--container", "raw", "--format", fmt, "-q", check=0)
        got = pv._read_sdf_volume(out, json.loads(out.with_name(out.name + ".json").read_text()))
        if tol is not None:
            assert np.allclose(got, base, atol=tol * max(1.0, np.abs(base).max()))
        else:
            band = np.abs(base) < 3.5 * h
            assert np.abs(got[band] - base[band]).max() <= 8 * h / 255 + 1e-3 * h


# -- LUT, HTML, determinism, errors ----------------------------------------------------------------

def test_lut_sheet_shows_both_channels(bakes):
    from envbake import containers
    table = containers.read(bakes / "lut.ktx2").levels[0]
    result = pv.preview(bakes / "lut.ktx2", bakes / "lut.png", pv.PreviewOptions(width=512, height=256))
    ch = result.figures["channels"]
    assert ch["R"]["max"] == pytest.approx(float(table[..., 0].max())) and "A" in ch["R"]["meaning"]
    assert ch["G"]["min"] == pytest.approx(float(table[..., 1].min())) and "B" in ch["G"]["meaning"]
    # the panels hold the table: the A panel's top-right (smooth, n.v = 1) is bright, B's is dark
    size = min(256 - 24 - 36, 512 // 2 - 56 - 8)
    a_panel = result.image[24:24 + size, 56:56 + size, 0]
    b_panel = result.image[24:24 + size, 256 + 56:256 + 56 + size, 0]
    i = np.array([3, size // 2, size - 4])
    t = ((i + 0.5) * 64 / size).astype(int)
    expect_a = np.round(np.clip(table[np.ix_(t, t)][..., 0], 0, 1) * 255)
    got_a = a_panel[np.ix_(i, i)].astype(int)
    assert np.abs(got_a[1:, 1:] - expect_a[1:, 1:]).max() <= 1
    assert a_panel[5, -5] > 200 and b_panel[5, -5] < 30


def test_html_page_is_self_contained(bakes, tmp_path):
    import OpenImageIO as oiio
    out = tmp_path / "shadows.html"
    proc = run_cli("preview", bakes / "torus.ktx2", "-o", out, "--size", "256x128", "--k", "2,8,32", check=0)
    assert "shadows.html" in proc.stdout
    page = out.read_text()
    assert not re.search(r"(src|href)=\"(https?:|//)", page)
    data = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page).group(1)
    (tmp_path / "x.png").write_bytes(base64.b64decode(data))
    assert oiio.ImageBuf(str(tmp_path / "x.png")).spec().width == 256
    assert "penumbra_fraction" in page and not (tmp_path / "shadows.png").exists()


def test_same_input_same_bytes(bakes, tmp_path):
    opts = pv.PreviewOptions(width=384, height=96, columns=6, samples=32)
    for name in ("a", "b"):
        pv.preview(bakes / "sunset_ibl", tmp_path / f"{name}.png", opts)
        pv.preview(bakes / "torus.ktx2", tmp_path / f"{name}_s.png", pv.PreviewOptions(width=256, height=128))
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert (tmp_path / "a_s.png").read_bytes() == (tmp_path / "b_s.png").read_bytes()


@pytest.mark.slow
def test_bad_input(bakes, tmp_path):
    proc = run_cli("preview", tmp_path / "nothing", check=1)
    assert "nothing" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    (tmp_path / "empty").mkdir()
    assert "manifest.json" in run_cli("preview", tmp_path / "empty", check=1).stderr
    (tmp_path / "loose.ktx2").write_bytes((bakes / "lut.ktx2").read_bytes())
    assert "sidecar" in run_cli("preview", tmp_path / "loose.ktx2", check=1).stderr
    run_cli("preview", bakes / "torus.ktx2", "--k", "2,x", check=2)
    run_cli("preview", bakes / "torus.ktx2", "--light", "0,-1,0", "-o", tmp_path / "s.png", check=2)
    run_cli("preview", bakes / "lut.ktx2", "-o", tmp_path / "lut.jpg", check=2)
    assert not (tmp_path / "s.png").exists() and not (tmp_path / "lut.jpg").exists()


# -- defects the fuzzers (test_fuzz.py) found, each on a file made by hand, failing before its fix ----

PREVIEW = dict(width=160, height=96, columns=6, samples=4)   # the smallest a LUT sheet takes


def tiny_bakes(tmp: Path) -> None:
    """Real outputs of tiny bakes in `tmp`: an IBL folder (sky_ibl), a LUT (lut.ktx2), an SDF volume
    as KTX2 and as raw (tet.ktx2, tet.raw) and as a brick volume (tetb.ktx2, tetb.mip0/1.ktx2), each
    with its sidecar."""
    import envbake

    from .test_cubemap import write_image

    rng = np.random.default_rng(0)
    write_image(tmp / "sky.exr", rng.uniform(0, 2, (16, 32, 3)).astype(np.float32))
    envbake.prefilter(str(tmp / "sky.exr"), str(tmp / "sky_ibl"), envbake.PrefilterOptions(face_size=8))
    envbake.lut(str(tmp / "lut.ktx2"), envbake.LutOptions(size=16))
    (tmp / "tet.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    envbake.sdf(str(tmp / "tet.obj"), str(tmp / "tet.ktx2"), envbake.SdfOptions(resolution=8, padding=1))
    envbake.sdf(str(tmp / "tet.obj"), str(tmp / "tet.raw"), envbake.SdfOptions(resolution=8, padding=1, container="raw"))
    envbake.sdf(str(tmp / "tet.obj"), str(tmp / "tetb.ktx2"), envbake.SdfOptions(resolution=16, sparse=True, mips=2))


@pytest.fixture(scope="module")
def preview_bakes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("preview-bakes")
    tiny_bakes(tmp)
    return tmp


def _edit_json(path: Path, edit):
    record = json.loads(path.read_text())
    edit(record)
    path.write_text(json.dumps(record))


@pytest.mark.parametrize("target,sidecar,edit,problem", [
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r["specular"].pop("file"), "specular.file must name a file"),
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r["irradiance"].update(file="."), "irradiance.file must name a file"),
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r["specular"].update(ndf=["ggx"]), "specular.ndf must be one of"),
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r.update(rotate_degrees="90"), "rotate_degrees must be a finite"),
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r["source"].update(path="gone.exr"), "names the source HDRI"),
    ("tet.ktx2", "tet.ktx2.json", lambda r: r["origin"].pop(), "origin must be three numbers"),
    ("tet.ktx2", "tet.ktx2.json", lambda r: r.update(kind=["sdf"]), "kind"),
    ("tet.ktx2", "tet.ktx2.json", lambda r: r.update(voxel_size=1e39), "voxel_size must be a positive number"),
    ("tet.ktx2", "tet.ktx2.json", lambda r: r["encoding"].update(bias=1e30), "has no surface"),
    ("tet.raw", "tet.raw.json", lambda r: r["encoding"].update(bias=[]), "encoding must be a table"),
    ("tet.raw", "tet.raw.json", lambda r: r.update(dims=[-8, -8, 8]), "dims must be three voxel counts"),
    ("tet.raw", "tet.raw.json", lambda r: r.update(format=["r16f"]), "unknown raw format"),
    ("tet.raw", "tet.raw.json", lambda r: r.update(format="r8"), "holds 1024 bytes"),
    ("lut.ktx2", "lut.ktx2.json", lambda r: r.update(channels=None, axes=math.nan), "not valid JSON"),
    ("lut.ktx2", "lut.ktx2.json", lambda r: r.update(channels=[1, 2]), "channels must be a list of two names"),
    ("tetb.ktx2", "tetb.ktx2.json", lambda r: r["mips"][1].update(file="../tet.ktx2"), "mips.1..file must be a file"),
    ("tetb.ktx2", "tetb.ktx2.json", lambda r: r["mips"][0].update(first=1), "first must be 0"),
    ("tetb.ktx2", "tetb.ktx2.json", lambda r: r.update(dims=[9, 9, 90]), "dims must be three voxel counts within"),
    ("tetb.ktx2", "tetb.ktx2.json", lambda r: r["mips"][0].update(bricks=[1, 1, 2]), "is .* cells, the sidecar says"),
    ("sky_ibl", "sky_ibl/manifest.json", lambda r: r["irradiance"].update(file="a" * 300), "no such file"),
    ("tetb.ktx2", "tetb.ktx2.json", lambda r: r["mips"][0].update(file="a" * 300), "which is missing"),
], ids=["no specular file", "irradiance file .", "ndf a list", "rotate a string", "source missing", "origin of 2",
        "kind a list", "voxel size beyond float32", "no surface", "bias a list", "negative dims", "format a list",
        "raw size", "NaN in JSON", "channels numbers", "brick mip file elsewhere", "brick mip first",
        "brick dims beyond mip 0", "brick cells", "irradiance name too long", "brick mip name too long"])
def test_preview_refuses_a_damaged_sidecar_naming_it(preview_bakes, tmp_path, target, sidecar, edit, problem):
    """Each of these crashed (KeyError, TypeError, a broadcast or reshape error), wrote NaN into the
    figures, or named no file ('volume: has no surface')."""
    import envbake.preview as pv
    from envbake.errors import InputError

    bake = tmp_path / "bake"
    shutil.copytree(preview_bakes, bake)
    _edit_json(bake / sidecar, edit)
    options = pv.PreviewOptions(**PREVIEW, lut=str(bake / "lut.ktx2"))
    with pytest.raises(InputError, match=problem) as err:
        pv.preview(bake / target, tmp_path / "p.png", options)
    assert str(err.value).startswith(str(bake)) and "\n" not in str(err.value)
    assert not (tmp_path / "p.png").exists()


def test_preview_reads_an_exr_ibl_in_envbake_cube_layout(preview_bakes, tmp_path):
    """An EXR cube's levels come as OpenEXR's N x 6N strips, the whole mip chain: the sheet read them
    as (6, N, N) texels (out of bounds: NaN, then a crash). Now it reads the cube resampled into
    envbake's layout, and only the roughness levels manifest.json lists (one more level would shift
    every lod), so the EXR and KTX2 bakes of a smooth sky shade the spheres alike: they differ by
    OpenEXR's corner-sampled resampling alone (measured 0.6 % on average, 3.3 % at most; with the
    extra level 1.8 % and 13 %)."""
    import envbake
    import envbake.preview as pv

    from .test_cubemap import write_image

    v, u = np.meshgrid((np.arange(32) + 0.5) / 32, (np.arange(64) + 0.5) / 64, indexing="ij")
    sun = 3 * np.exp(-((u - 0.5) ** 2 + (v - 0.3) ** 2) / 0.02)
    write_image(tmp_path / "smooth.exr", np.stack([1 + sun, 1 + 0 * u, 1 + v], -1).astype(np.float32))
    split = {}
    for container in ("ktx2", "exr"):
        folder = tmp_path / f"ibl_{container}"
        envbake.prefilter(str(tmp_path / "smooth.exr"), str(folder),
                          envbake.PrefilterOptions(face_size=16, container=container))
        options = pv.PreviewOptions(**PREVIEW, lut=str(preview_bakes / "lut.ktx2"))
        split[container] = pv.preview(folder, tmp_path / f"{container}.png", options).layers["metal_split"]
    sphere = split["ktx2"][..., 3] >= 0
    ktx2_rgb, exr_rgb = split["ktx2"][..., :3][sphere], split["exr"][..., :3][sphere]
    difference = np.abs(exr_rgb - ktx2_rgb)
    assert difference.mean() < 0.01 * ktx2_rgb.mean() and difference.max() < 0.06 * ktx2_rgb.max()


# -- block-compressed IBL folders ------------------------------------------------------------------

def test_compressed_folder_shows_the_compression_error_beside_the_split_sums(bakes, tmp_path):
    """A bc6h folder: the preview bakes the uncompressed cubes again, which must be the rgba16f
    folder's (the same bake) to half precision; its figures are the metrics of the decoded cubes
    against those, and the compressed split sum's error against the uncompressed one."""
    from envbake import containers, metrics

    run_cli("prefilter", SAMPLE_HDRI, "-o", tmp_path / "bc6h_ibl", "--size", "64", "--format", "bc6h", "-q", check=0)
    opts = pv.PreviewOptions(width=384, height=256, columns=6, samples=64, lut=str(bakes / "lut.ktx2"))
    plain = pv.preview(bakes / "sunset_ibl", tmp_path / "plain.png", dataclasses.replace(opts, height=192))
    packed = pv.preview(tmp_path / "bc6h_ibl", tmp_path / "packed.png", opts)   # 8 strips of 32 rows, not 6
    assert "compression" not in plain.figures
    figures = packed.figures["compression"]
    assert (figures["format"], figures["quality"]) == ("bc6h", "normal")
    half = containers.read(bakes / "sunset_ibl" / "specular.ktx2").levels
    decoded = containers.read(tmp_path / "bc6h_ibl" / "specular.ktx2").levels
    for record, h, d in zip(figures["specular"], half, decoded):
        assert record["rmsle"] == pytest.approx(metrics.rmsle(h[..., :3], d), rel=0.05, abs=2e-4)
        assert record["energy_error"] == pytest.approx(metrics.energy_error(h[..., :3], d, "cube"), abs=1e-3)
        assert abs(record["energy_error"]) < 0.01
    for name in ("metal", "dielectric"):
        rebaked = packed.layers[f"{name}_split_uncompressed"][..., :3]
        baked = plain.layers[f"{name}_split"][..., :3]
        assert np.abs(rebaked - baked).max() <= 2e-3 * max(1.0, float(baked.max()))
        for sphere in figures["spheres"][name]:
            assert sphere["pixel_error"] < 0.05   # far below the split sum's own error
    assert packed.image.shape == (256, 384, 3)
