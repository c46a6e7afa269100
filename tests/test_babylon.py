"""--preset babylon: Babylon.js's .env, read back by a reader of ours written from Babylon's loader
(GetEnvInfo, RGBD decode, invertY) and PNGs decoded by OpenImageIO; its irradiance polynomial
evaluated the way Babylon's renderer does against the brute-force irradiance; and inside Babylon.js itself
(npm @babylonjs/core in headless Chromium, skipped naming what is missing): its .env loader's orientation,
and PBR spheres against envbake's Monte Carlo reference beside Babylon's own prefiltering of the same HDR."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envbake import cube, cubemap, hdri
from envbake import prefilter as pf
from envbake.presets import BABYLON

from .conftest import HDRI_DIR, run_cli
from .reference import preview as preview_ref
from .reference import prefilter as ref
from .test_cubemap import direction_coded, write_image

# Babylon's frame as its own .env files show it: cube direction c shows envbake's (c.z, c.y, c.x).
BABYLON_FRAME = lambda c: np.stack([c[..., 2], c[..., 1], c[..., 0]], -1)  # noqa: E731


def read_env(path, tmp_path):
    """(manifest, levels): each level (6, n, n, 3) decoded as Babylon does: (rgb)^2.2 / d, rows flipped back."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # D is a divisor, not coverage: OIIO must not premultiply
    data = path.read_bytes()
    assert data[:8] == bytes([0x86, 0x16, 0x87, 0x96, 0xF6, 0xD6, 0x96, 0x36])
    end = data.index(b"\0", 8)
    manifest = json.loads(data[8:end])
    images = data[end + 1:]
    mips = manifest["specular"]["mipmaps"]
    levels = []
    for k in range(len(mips) // 6):
        faces = []
        for f in range(6):
            m = mips[6 * k + f]
            png = tmp_path / "face.png"
            png.write_bytes(images[m["position"]:m["position"] + m["length"]])
            rgbd = oiio.ImageBuf(str(png), 0, 0, config).get_pixels(oiio.UINT8).astype(np.float64) / 255
            faces.append((rgbd[..., :3] ** 2.2 / rgbd[..., 3:])[::-1])
        levels.append(np.stack(faces))
    return manifest, levels


def babylon_irradiance(poly: dict, n: np.ndarray) -> np.ndarray:
    """Babylon's diffuse term: SphericalHarmonics.FromPolynomial, preScaleForRendering (basis constants
    with Condon-Shortley signs), then Σ H_i · basis_i(n) (computeEnvironmentIrradiance)."""
    p = {k: np.array(v) for k, v in poly.items()}
    h = [0.376127 * (p["xx"] + p["yy"]) + 0.376126 * p["zz"], -0.977204 * p["y"], 0.977204 * p["z"],
         -0.977204 * p["x"], 1.16538 * p["xy"], -1.16538 * p["yz"],
         1.34567 * p["zz"] - 0.672834 * (p["xx"] + p["yy"]), -1.16538 * p["zx"], 1.16538 * (p["xx"] - p["yy"])]
    h = [np.pi * c for c in h]
    k = [np.sqrt(1 / (4 * np.pi)), -np.sqrt(3 / (4 * np.pi)), np.sqrt(3 / (4 * np.pi)), -np.sqrt(3 / (4 * np.pi)),
         np.sqrt(15 / (4 * np.pi)), -np.sqrt(15 / (4 * np.pi)), np.sqrt(5 / (16 * np.pi)), -np.sqrt(15 / (4 * np.pi)),
         np.sqrt(15 / (16 * np.pi))]
    x, y, z = n[:, 0:1], n[:, 1:2], n[:, 2:3]
    basis = [1 + 0 * x, y, z, x, y * x, y * z, 3 * z * z - 1, z * x, x * x - y * y]
    return sum(kk * hh * b for kk, hh, b in zip(k, h, basis))


@pytest.mark.slow
def test_env_layout_levels_and_frame(tmp_path):
    """Magic, manifest (version 2, width, png, lodGenerationScale 0.8), 6 PNGs per level 32 -> 1, and
    level 0 shows the direction-coded HDRI in Babylon's frame (8-bit RGBD)."""
    src = write_image(tmp_path / "dirs.exr", direction_coded(256))
    run_cli("prefilter", src, "--preset", "babylon", "--size", "32", "-o", tmp_path / "sky.env", "-q", check=0)
    manifest, levels = read_env(tmp_path / "sky.env", tmp_path)
    assert (manifest["version"], manifest["width"], manifest["imageType"]) == (2, 32, "image/png")
    assert manifest["specular"]["lodGenerationScale"] == 0.8
    assert [lv.shape[1] for lv in levels] == [32, 16, 8, 4, 2, 1]
    expect = 1.0 + BABYLON_FRAME(cube.texel_directions(32))
    np.testing.assert_allclose(levels[0], expect, rtol=0.02, atol=0.01)
    first = (tmp_path / "sky.env").read_bytes()
    run_cli("prefilter", src, "--preset", "babylon", "--size", "32", "-o", tmp_path / "again.env", "-q", check=0)
    assert (tmp_path / "again.env").read_bytes() == first


@pytest.fixture(scope="module")
def sunset_chain():
    return cubemap.bake(hdri.read_hdri(HDRI_DIR / "sunset.exr"), 32, mips=True)


@pytest.mark.slow
def test_env_levels_and_irradiance_match_brute_force(tmp_path, sunset_chain):
    """Level k at Babylon direction c is the brute-force GGX sum at envbake's frame·c with α = 2^(k/0.8)/32;
    Babylon's evaluation of the irradiance polynomial is the brute-force E/π within 3 % (mean)."""
    out = tmp_path / "sun.env"
    pf.prefilter(HDRI_DIR / "sunset.exr", out, pf.PrefilterOptions(preset="babylon", face_size=32))
    manifest, levels = read_env(out, tmp_path)
    source = sunset_chain[0]
    r = BABYLON.roughness(32)
    for k in (1, 3):
        n = 32 >> k
        dirs = cube.texel_directions(n).reshape(-1, 3)
        expect = ref.specular(source, "ggx", r[k] ** 2, BABYLON_FRAME(dirs))[:, :3]
        err = ref.relative_errors(levels[k].reshape(-1, 3), expect, 0.01 * np.median(ref.luminance(source)))
        assert np.median(err) <= 0.02 and np.percentile(err, 95) <= 0.06, (k, np.median(err), np.percentile(err, 95))
    dirs = cube.texel_directions(8).reshape(-1, 3)
    got = ref.luminance(babylon_irradiance(manifest["irradiance"], dirs))
    expect = ref.luminance(ref.irradiance(source, BABYLON_FRAME(dirs))[:, :3])
    assert (np.abs(got - expect) / expect).mean() <= 0.03
    wrong = ref.luminance(ref.irradiance(source, dirs)[:, :3])
    assert (np.abs(got - wrong) / wrong).mean() > 0.1


# -- inside Babylon.js: headless Chromium (tests/web/browser.py), @babylonjs/core's own loaders -------------
# tests/web/babylon_spheres.html renders unit spheres with PBRMaterial into an RGBA32F target (linear: image
# processing "by post-process" with none attached, skipFinalColorClamp), camera at Babylon (3, 0, 0) looking
# at the origin. Babylon's world is left-handed and its cube lookups use the world direction b as is, so b
# is envbake's (b.z, b.y, b.x) (BABYLON_FRAME): the camera is the preview's sphere-cell camera, at envbake
# (0, 0, 3) looking toward -Z with +X to the right.

CELL = 64
ROUGHNESS = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]  # the preview's columns for 6 spheres


def babylon_params(sources, materials, skybox=False, roughness=ROUGHNESS) -> bytes:
    from envbake.preview import CAMERA_DIST, SPHERE_TAN_HALF

    return json.dumps({"size": CELL, "fov": 2 * np.arctan(SPHERE_TAN_HALF), "distance": CAMERA_DIST,
                       "skybox": skybox, "roughness": roughness, "materials": materials,
                       "sources": sources}).encode()


def frame(got, key) -> np.ndarray:
    """One rendered frame (CELL, CELL, 4), flipped to row 0 on top like envbake's reference strips."""
    from tests.web.browser import decode_f32

    return decode_f32(got["frames"][key]).reshape(CELL, CELL, 4)[::-1]


def angle_degrees(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))


@pytest.mark.browser
def test_babylon_loads_the_env_and_a_mirror_sphere_and_skybox_show_the_hdri_unmirrored(tmp_path):
    """Babylon's .env loader (CubeTexture.CreateFromPrefilteredData) with the direction-coded HDRI (1 + d):
    a mirror sphere (metal, roughness 0) shows 1 + the mirror direction, the skybox behind it 1 + the ray
    (measured: median 0.2°, 0.1°); what envbake's unturned cube would show is tens of degrees off."""
    from tests.web.browser import WEB, require_browser, run_page

    require_browser("@babylonjs/core")
    src = write_image(tmp_path / "dirs.exr", direction_coded(256))
    run_cli("prefilter", src, "--preset", "babylon", "--size", "32", "-o", tmp_path / "dirs.env", "-q", check=0)
    params = babylon_params([{"name": "env", "kind": "env", "url": "/dirs.env"}],
                            [{"name": "metal", "metallic": 1, "albedo": 1}], skybox=True, roughness=[0.0])
    got = run_page(WEB / "babylon_spheres.html", {"/params.json": params, "/dirs.env": tmp_path / "dirs.env"})
    shown = frame(got, "env/metal/0")[..., :3] - 1.0
    ray, hit, n, _ = preview_ref.cell_geometry(CELL)
    mirror = ray - 2 * (ray * n).sum(-1, keepdims=True) * n
    expect = np.where(hit[..., None], mirror, ray)
    err = angle_degrees(shown, expect)
    assert np.median(err[hit]) < 1.0 and np.percentile(err[hit], 95) < 3.0, (np.median(err[hit]), np.percentile(err[hit], 95))
    assert np.median(err[~hit]) < 1.0 and np.percentile(err[~hit], 95) < 2.0, np.median(err[~hit])
    unturned = BABYLON_FRAME(expect)  # a cube left in envbake's frame: Babylon direction b shows envbake's b
    assert np.median(angle_degrees(shown, unturned)) > 30


@pytest.fixture(scope="module")
def courtyard_hdr(tmp_path_factory):
    """The courtyard HDRI as a Radiance .hdr (OpenImageIO): the one source of both Babylon paths and the
    reference."""
    import OpenImageIO as oiio

    path = tmp_path_factory.mktemp("babylon") / "courtyard.hdr"
    rgb = np.ascontiguousarray(hdri.read_hdri(HDRI_DIR / "courtyard.exr", warn=False).equirect[..., :3])
    assert oiio.ImageBuf(rgb).write(str(path)), oiio.geterror()
    return path


def sphere_figures(test: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> tuple[float, float, float]:
    """(mean luminance, its relative error, per-pixel sum |dY| / sum Y) over the mask."""
    y, y_ref = ref.luminance(test[..., :3]), ref.luminance(reference[..., :3])
    mean, mean_ref = y[mask].mean(), y_ref[mask].mean()
    return float(mean), float(mean / mean_ref - 1), float(np.abs(y - y_ref)[mask].sum() / y_ref[mask].sum())


@pytest.mark.browser
def test_babylon_spheres_match_the_reference_and_beat_babylons_own_prefiltering(tmp_path, courtyard_hdr):
    """Metal and dielectric spheres over roughness 0 … 1, PBRMaterial lit by envbake's .env (128²) and by
    Babylon's own prefiltering of the same .hdr (HDRCubeTexture, 128², prefilterOnLoad), against envbake's
    Monte Carlo reference of the same camera and BRDF (preview's preview_reference).

    Babylon's BRDF set to the reference's: GGX, height-correlated Smith (its default), Schlick; no
    multiscatter energy compensation (brdf.useEnergyConservation), no irradiance mixed into rough radiance
    (brdf.mixIblRadianceWithIrradiance), Lambert diffuse (its default is E-Oren-Nayar), SH per pixel; its
    legacy metallic workflow scales the diffuse albedo by 1 - F0, so the page asks for 0.5 / 0.96.
    Specular AA is off (its default); horizon and radiance occlusion need a bump / AO map, which there are not.

    Babylon reads the prefiltered cube along the mirror direction R; the split sum does that with an error of
    its own that grows with roughness on a metal (measured here +8 … +19 % for r 0.6 … 1), which envbake's
    split sum with the same R lookup (preview, --mirror-lookup) shows too. So: every sphere within 5 % of the
    reference where that split sum is within 3 % of it, and everywhere within 2 points of that split sum's
    own error. Side by side: envbake's .env has the smaller per-pixel error (sum |dY| / sum Y) in total and
    on the mirror (Babylon's panorama-to-cube resampling), and nowhere more than 0.5 points above Babylon's:
    the mean luminance hardly moves with the blur, the per-pixel error catches a level prefiltered at the
    wrong roughness (envbake's default r = k / (L - 1) in the .env: 26.9 % against 11.1 % at r = 0.2)."""
    from envbake import preview as pv
    from tests.web.browser import WEB, require_browser, run_page

    require_browser("@babylonjs/core")
    env = tmp_path / "sky.env"
    run_cli("prefilter", courtyard_hdr, "--preset", "babylon", "--size", "128", "-o", env, "-q", check=0)
    run_cli("prefilter", courtyard_hdr, "--size", "128", "-o", tmp_path / "ibl", "-q", check=0)
    sheet = pv.preview(tmp_path / "ibl", tmp_path / "sheet.png",
                       pv.PreviewOptions(width=6 * CELL, height=6 * CELL, columns=6, samples=512,
                                         dominant_direction=False))
    materials = [{"name": "metal", "metallic": 1, "albedo": 1.0},
                 {"name": "dielectric", "metallic": 0, "albedo": pv.PREVIEW_DEFAULTS.albedo / (1 - pv.DIELECTRIC_F0)}]
    sources = [{"name": "env", "kind": "env", "url": "/sky.env"},
               {"name": "hdr", "kind": "hdr", "url": "/sky.hdr", "size": 128}]
    got = run_page(WEB / "babylon_spheres.html", {"/params.json": babylon_params(sources, materials),
                                                  "/sky.env": env, "/sky.hdr": courtyard_hdr}, timeout=240)
    report, pixel_errors = [], {"env": [], "hdr": []}
    for m in ("metal", "dielectric"):
        mc, split = sheet.layers[f"{m}_reference"], sheet.layers[f"{m}_split"]
        for i, r in enumerate(ROUGHNESS):
            cell = slice(i * CELL, (i + 1) * CELL)
            figures = {}
            for name in ("env", "hdr"):
                shot = frame(got, f"{name}/{m}/{i}")
                mask = (mc[:, cell, 3] >= 0) & (shot[..., 3] > 0)
                figures[name] = sphere_figures(shot, mc[:, cell], mask)
                pixel_errors[name].append(figures[name][2])
            split_error = sphere_figures(split[:, cell], mc[:, cell], mc[:, cell, 3] >= 0)[1]
            report.append((m, r, figures, split_error))
    lines = "\n".join(f"{m} r={r:.1f}: env {f['env'][1]:+.2%} (pixels {f['env'][2]:.1%}), hdr {f['hdr'][1]:+.2%} "
                      f"(pixels {f['hdr'][2]:.1%}), split sum's own {s:+.2%}" for m, r, f, s in report)
    for m, r, f, split_error in report:
        assert abs(f["env"][1] - split_error) <= 0.02, lines
        if abs(split_error) <= 0.03:
            assert abs(f["env"][1]) <= 0.05, lines
    # the mean hardly moves with the blur: a level prefiltered at the wrong roughness shows per pixel
    for env_error, hdr_error in zip(pixel_errors["env"], pixel_errors["hdr"]):
        assert env_error <= hdr_error + 0.005, lines
    assert sum(pixel_errors["env"]) < sum(pixel_errors["hdr"]), lines
    assert pixel_errors["env"][0] < 0.6 * pixel_errors["hdr"][0], lines  # metal, roughness 0: the mirror
    print(lines, got["timings"], sep="\n")


def test_reference_spheres_is_the_previews_reference(tmp_path):
    """envbake.preview.reference_spheres renders exactly the preview sheet's Monte Carlo strip."""
    from envbake import preview as pv

    run_cli("prefilter", HDRI_DIR / "studio.exr", "--size", "16", "-o", tmp_path / "ibl", "-q", check=0)
    sheet = pv.preview(tmp_path / "ibl", tmp_path / "sheet.png",
                       pv.PreviewOptions(width=6 * 16, height=6 * 16, columns=6, samples=16))
    equirect = hdri.read_hdri(HDRI_DIR / "studio.exr", warn=False).equirect
    for m, f0, albedo in (("metal", pv.METAL_F0, 0.0), ("dielectric", pv.DIELECTRIC_F0, 0.5)):
        got = pv.reference_spheres(equirect, [i / 5 for i in range(6)], f0, albedo, cell=16, samples=16)
        np.testing.assert_array_equal(got, sheet.layers[f"{m}_reference"])
