"""hdri.pack_rgba (the read's packing kernel) against a numpy reference of the same rules, and
hdri.read_early: the same Environment, and the same errors, as reading without it."""

import numpy as np
import pytest

from envbake import hdri, runtime


def reference(rgb: np.ndarray, inf_value: float):
    x = rgb.astype(np.float32)
    nan, negative, pinf = int(np.isnan(x).sum()), int((x < 0).sum()), int((x == np.inf).sum())
    x = np.where(np.isnan(x) | (x < 0), 0.0, x)
    x = np.where(x == np.inf, inf_value, x).astype(np.float32)
    rgba = np.concatenate([x, np.ones(x.shape[:2] + (1,), np.float32)], axis=-1)
    return rgba, (nan, negative, pinf)


@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("shape", [(3, 5), (7, 64), (5, 1021), (4, 4096)])
def test_pack_matches_numpy_with_every_kind_of_bad_value(dtype, shape):
    rng = np.random.default_rng(shape[1])
    rgb = (rng.random(shape + (3,)) * 100.0).astype(dtype)
    flat = rgb.reshape(-1)
    bad = rng.choice(flat.size, size=min(flat.size, 40), replace=False)
    flat[bad[0::4]] = np.nan
    flat[bad[1::4]] = -rng.random(len(bad[1::4])) * 3.0
    flat[bad[2::4]] = np.inf
    flat[bad[3::4]] = -np.inf
    flat[-1] = np.inf  # the last value of the last row (the scalar tail of a run)
    rgba, counts = hdri.pack_rgba(runtime.get(), rgb, 1e30)
    want, want_counts = reference(rgb, 1e30)
    assert counts == want_counts and counts[0] > 0 and counts[2] > 0
    np.testing.assert_array_equal(rgba, want)


def test_clean_image_counts_nothing():
    rgb = np.linspace(0.0, 65504.0, 6 * 40 * 3, dtype=np.float32).reshape(6, 40, 3).astype(np.float16)
    rgba, counts = hdri.pack_rgba(runtime.get(), rgb, 65504.0)
    assert counts == (0, 0, 0)
    np.testing.assert_array_equal(rgba[..., :3], rgb.astype(np.float32))
    assert (rgba[..., 3] == 1.0).all()


@pytest.mark.parametrize("name, fmt", [("sky.exr", "half"), ("sky.exr", "float"), ("sky.hdr", "float")])
def test_read_early_gives_what_read_hdri_reads(tmp_path, name, fmt, monkeypatch):
    from .test_cubemap import direction_coded, write_image

    img = direction_coded(128)
    img[3, 5, 1] = -2.0  # one value to clean, as the bake's read would
    path = write_image(tmp_path / name, img, fmt)
    plain = hdri.read_hdri(path)
    import OpenImageIO as oiio

    threads = oiio.get_int_attribute("threads"), oiio.get_int_attribute("exr_threads")
    seen = []
    decode = hdri._decode

    def watched(inp):
        seen.append((oiio.get_int_attribute("threads"), oiio.get_int_attribute("exr_threads")))
        return decode(inp)

    monkeypatch.setattr(hdri, "_decode", watched)
    hdri.read_early(path)
    early = hdri.read_hdri(path)
    assert early.sha256 == plain.sha256 and early.layout == plain.layout
    np.testing.assert_array_equal(early.equirect, plain.equirect)
    assert not hdri._early  # taken, nothing left behind
    # the decode ran on a core fewer than there are, and OpenImageIO got its settings back
    assert seen == [(max(1, hdri._cores() - 1),) * 2]
    assert (oiio.get_int_attribute("threads"), oiio.get_int_attribute("exr_threads")) == threads


@pytest.mark.parametrize("case", ["missing", "truncated", "single_channel"])
def test_read_early_leaves_errors_to_read_hdri(tmp_path, case):
    from envbake.errors import InputError

    from .conftest import SAMPLE_HDRI
    from .test_cubemap import write_image

    path = tmp_path / f"{case}.exr"
    if case == "truncated":
        path.write_bytes(SAMPLE_HDRI.read_bytes()[:20000])
    elif case == "single_channel":
        write_image(path, np.ones((64, 128, 1), np.float32))
    with pytest.raises(InputError) as plain:
        hdri.read_hdri(path)
    hdri.read_early(path)
    with pytest.raises(InputError) as early:
        hdri.read_hdri(path)
    assert str(early.value) == str(plain.value)
    assert not hdri._early


def test_pack_decodes_every_half_exactly_at_unaligned_rows():
    # All 65536 half bit patterns, on rows of an odd width so most 8-pixel runs start off a 16-byte
    # boundary (Debian's PoCL 3.1 faulted on vload_half8 there); the kernel decodes the bits itself.
    flat = np.arange(65536, dtype=np.uint16).view(np.float16)
    w = 1021
    rgb = np.resize(flat, (-(-flat.size // (3 * w))) * 3 * w).reshape(-1, w, 3)
    rgba, counts = hdri.pack_rgba(runtime.get(), rgb, 1e30)
    want, want_counts = reference(rgb, 1e30)
    assert counts == want_counts
    np.testing.assert_array_equal(rgba, want)


# -- OpenEXR cube maps as input ------------------------------------------------------------------

def _gl_faces_from_ktx2(path) -> list:
    from envbake import containers

    return containers.read(path).levels


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sunset", "synthetic"])
def test_exrenvmap_cube_is_the_environment_of_its_latlong_source(tmp_path, name):
    """`exrenvmap -li -c` of an equirect, read by envbake (OpenEXR's envmap = cube attribute), bakes
    to the cube map of the equirect itself. Bars: exrenvmap's cube differs from envbake's own by its
    tent filter (0.33 % median on sunset at 64^2, 0.05 % on the smooth synthetic), and the reader adds
    one bilinear resampling (corner-sampled EXR texels to GL texel centres): measured 0.77 % and
    0.06 % at 64^2 -> 64^2; any turned or mirrored face is off by over 15 %."""
    from .conftest import run_cli
    from .test_exr import EXRENVMAP, exrenvmap, median_relative_error, source_hdri

    if EXRENVMAP is None:
        pytest.skip("exrenvmap (Debian package openexr) is not installed")
    source = source_hdri(name, tmp_path)
    cube_exr = tmp_path / "cube.exr"
    exrenvmap("-li", "-c", "-w", 64, source, cube_exr)

    env = hdri.read_hdri(cube_exr)
    assert env.layout == "cube" and env.faces.shape == (6, 64, 64, 4) and env.face_size_hint == 64

    proc = run_cli("info", "--json", cube_exr, check=0)
    import json

    report = json.loads(proc.stdout)
    assert (report["type"], report["width"], report["faces"], report["envmap"]) == ("cube", 64, 6, "cube")

    baked = {}
    for label, path in (("cube", cube_exr), ("equirect", source)):
        out = tmp_path / f"{label}.ktx2"
        run_cli("cubemap", path, "-o", out, "--size", 64, "--format", "rgba32f", "--quiet", check=0)
        baked[label] = _gl_faces_from_ktx2(out)
    bar = 0.02 if name == "sunset" else 0.005
    for level, (a, b) in enumerate(zip(baked["cube"], baked["equirect"])):
        err = median_relative_error(a, b)
        assert err < bar, f"level {level}: median luminance error {err:.2%}"


@pytest.mark.slow
def test_exrenvmap_cube_prefilters_as_its_latlong_source(tmp_path):
    """`envbake prefilter` of the exrenvmap cube: the same specular levels, irradiance and SH9 as
    of the equirect (bars as above; measured: specular levels ≤ 0.4 %, irradiance 0.16 %, SH9 within
    1.1 % of the largest l = 0 coefficient)."""
    import json

    from envbake import containers

    from .conftest import SAMPLE_HDRI, run_cli
    from .test_exr import EXRENVMAP, exrenvmap, median_relative_error

    if EXRENVMAP is None:
        pytest.skip("exrenvmap (Debian package openexr) is not installed")
    cube_exr = tmp_path / "cube.exr"
    exrenvmap("-li", "-c", "-w", 64, SAMPLE_HDRI, cube_exr)
    out = {}
    for label, path in (("cube", cube_exr), ("equirect", SAMPLE_HDRI)):
        run_cli("prefilter", path, "-o", tmp_path / label, "--size", 16, "--format", "rgba32f", "--quiet", check=0)
        out[label] = tmp_path / label
    manifest = json.loads((out["cube"] / "manifest.json").read_text())
    assert manifest["source"]["layout"] == "cube"
    for name in ("specular.ktx2", "irradiance.ktx2"):
        a, b = (containers.read(out[label] / name).levels for label in ("cube", "equirect"))
        for level, (x, y) in enumerate(zip(a, b)):
            err = median_relative_error(x, y)
            assert err < 0.02, f"{name} level {level}: median luminance error {err:.2%}"
    sh = [np.array(json.loads((out[label] / "manifest.json").read_text())["sh9"]["radiance"]) for label in out]
    np.testing.assert_allclose(sh[0], sh[1], atol=0.02 * np.abs(sh[1][0]).max())


def test_layout_cube_reads_what_envbakes_writer_wrote(tmp_path):
    """envbake's own cube EXR read back: the GL faces again (to bilinear accuracy); the same pixels
    without the envmap attribute are a vstrip unless `layout="cube"` says otherwise; a file that is
    not N x 6N is refused as a cube."""
    import OpenImageIO as oiio

    from envbake import cube, exr
    from envbake.errors import InputError
    from envbake.texture import Texture

    from .test_cubemap import direction_coded, write_image

    n = 32
    faces = np.concatenate([1.0 + cube.texel_directions(n), np.ones((6, n, n, 1))], axis=-1).astype(np.float32)
    written = exr.write(tmp_path / "cube.exr", Texture("cube", [faces], "rgba32f"))
    env = hdri.read_hdri(written)
    assert env.layout == "cube"
    # Each GL texel centre is a bilinear lookup between EXR texels: off by the field's curvature only
    # (measured 8e-4 inside; 2.7e-3 next to the cube's edges, where the writer's lookup crosses faces),
    # against differences of up to 2 for a turned or mirrored face.
    np.testing.assert_allclose(env.faces, faces, atol=4e-3)

    inp = oiio.ImageInput.open(str(written))
    pixels = inp.read_image(oiio.FLOAT)
    inp.close()
    plain = write_image(tmp_path / "plain.exr", pixels)  # no envmap attribute
    assert hdri.read_hdri(plain).layout == "vstrip"
    np.testing.assert_array_equal(hdri.read_hdri(plain, layout="cube").faces, env.faces)

    equirect = write_image(tmp_path / "equirect.exr", direction_coded(64))
    with pytest.raises(InputError, match="not an OpenEXR cube map") as exc:
        hdri.read_hdri(equirect, layout="cube")
    assert str(equirect) in str(exc.value)
