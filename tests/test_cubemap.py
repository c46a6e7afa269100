"""envbake cubemap: conventions pinned by synthetic HDRIs, accuracy against the float64 footprint reference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envbake import containers, cube, cubemap, hdri
from envbake.cubemap import CubemapOptions

from .conftest import DATA, HDRI_DIR, REAL_HDRIS
from .reference import cube as ref


def write_image(path, pixels: np.ndarray, fmt: str = "float"):
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    spec = oiio.ImageSpec(w, h, c, fmt)
    # OpenImageIO stamps the time of writing otherwise: the same pixels written a second apart would
    # be other bytes, another sha256 and so another build key (two projects' inputs must be alike)
    spec.attribute("DateTime", "")  # as envbake.exr writes its own
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(pixels))
    out.close()
    return path


def direction_coded(width: int) -> np.ndarray:
    """Equirect whose RGB is 1 + direction: every face orientation and mirror shows in the output."""
    h = width // 2
    v, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(width) + 0.5) / width, indexing="ij")
    return (1.0 + cube.equirect_direction(u, v)).astype(np.float32)


def bake_levels(src, size, tmp_path, fmt="rgba32f", **kw):
    out = tmp_path / f"cube_{size}.ktx2"
    cubemap.cubemap(src, out, CubemapOptions(face_size=size, format=fmt, **kw))
    return containers.read(out).levels, out


def test_direction_coded_faces(tmp_path):
    """Each texel holds (about) 1 + its own GL-table direction: no face is swapped, turned or mirrored."""
    src = write_image(tmp_path / "dirs.exr", direction_coded(512))
    levels, _ = bake_levels(src, 32, tmp_path)
    expect = 1.0 + cube.texel_directions(32)
    np.testing.assert_allclose(levels[0][..., :3], expect, atol=3e-3)
    assert np.all(levels[0][..., 3] == 1.0)


def test_marks_at_convention_test_vectors(tmp_path):
    """A bright, uniquely coloured mark at each conventions.json direction lands on the texel the vector names."""
    vectors = json.loads((DATA / "conventions.json").read_text())["vectors"]
    w, n = 1024, 64
    h = w // 2
    v, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
    dirs = cube.equirect_direction(u, v)
    img = np.zeros((h, w, 3), np.float32)  # black, so a partly covered texel keeps the mark's hue
    colours = []
    for idx, vec in enumerate(vectors):
        d = np.array(vec["direction"]) / np.linalg.norm(vec["direction"])
        colour = np.array([100.0 + idx, 50.0 + 7 * idx, 10.0 + 3 * idx], np.float32)
        img[(dirs @ d) > np.cos(np.radians(1.2))] = colour
        colours.append(colour)
    src = write_image(tmp_path / "marks.exr", img)
    faces = bake_levels(src, n, tmp_path)[0][0]
    for vec, colour in zip(vectors, colours):
        i = min(int(vec["s"] * n), n - 1)
        j = min(int(vec["t"] * n), n - 1)
        got = faces[vec["face"], j, i, :3]
        np.testing.assert_allclose(got / got[0], colour / colour[0], rtol=1e-3, err_msg=str(vec))
        assert got[0] > 20.0, vec  # the mark is there, not a blurred neighbour


def test_rotate_turns_about_plus_y(tmp_path):
    """--rotate 90 carries the +X mark to R_y(90°)·(+X) = -Z (right-handed)."""
    w, h = 512, 256
    v, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
    dirs = cube.equirect_direction(u, v)
    img = np.full((h, w, 3), 0.01, np.float32)
    img[dirs[..., 0] > np.cos(np.radians(10))] = 100.0
    src = write_image(tmp_path / "x.exr", img)
    faces = bake_levels(src, 16, tmp_path, rotate=90.0)[0][0]
    centre = faces[:, 7:9, 7:9, 0].mean(axis=(1, 2))
    assert np.argmax(centre) == 5 and centre[5] > 50.0
    np.testing.assert_allclose(cube.rotate_y(np.array([1.0, 0, 0]), 90.0), [0, 0, -1], atol=1e-12)


# 32: every level takes exact solid angles; 256: the large levels take the centre's solid-angle density
@pytest.mark.parametrize("n", [32, 256])
def test_mip_chain_preserves_energy(tmp_path, n):
    src = write_image(tmp_path / "dirs.exr", direction_coded(8 * n) ** 4)
    levels, _ = bake_levels(src, n, tmp_path)
    assert [lv.shape[1] for lv in levels] == [n >> i for i in range(n.bit_length())]
    energy = [np.einsum("fjic,ji->c", lv[..., :3].astype(np.float64), cube.texel_solid_angles(lv.shape[1]))
              for lv in levels]
    for e in energy[1:]:
        np.testing.assert_allclose(e, energy[0], rtol=2e-4)
    # each texel is the solid-angle weighted mean of its 2 x 2 children (exact solid angles here)
    fine, coarse, h = levels[0][..., :3].astype(np.float64), levels[1][..., :3], n // 2
    omega = cube.texel_solid_angles(n)
    wsum = omega.reshape(h, 2, h, 2).sum(axis=(1, 3))
    expect = np.einsum("fjaibc,jaib->fjic", fine.reshape(6, h, 2, h, 2, 3), omega.reshape(h, 2, h, 2))
    np.testing.assert_allclose(coarse, expect / wsum[None, :, :, None], rtol=1e-4)


def test_no_mips_and_default_size(tmp_path):
    src = write_image(tmp_path / "dirs.exr", direction_coded(256))
    out = tmp_path / "c.ktx2"
    result = cubemap.cubemap(src, out, CubemapOptions(mips=False))
    assert result.texture.width == 64 and len(result.texture.levels) == 1
    meta = json.loads(containers.sidecar_path(out).read_text())
    assert meta["face_size"] == 64 and meta["source"]["sha256"] and meta["conventions"]["cube"].startswith("faces +X")


@pytest.mark.parametrize("layout", ["hcross", "vcross", "hstrip", "vstrip"])
def test_cross_and_strip_inputs(tmp_path, layout):
    n = 32
    faces = (1.0 + cube.texel_directions(n)).astype(np.float32)
    src = write_image(tmp_path / f"{layout}.exr", hdri.fold(faces, layout))
    env = hdri.read_hdri(src)
    assert env.layout == layout
    np.testing.assert_array_equal(env.faces[..., :3], faces)
    levels, _ = bake_levels(src, n, tmp_path)
    np.testing.assert_allclose(levels[0][..., :3], faces, atol=2e-3)


def _accuracy(env, n=256, samples=20000, seed=1):
    levels = cubemap.bake(env, n, mips=False)
    rng = np.random.default_rng(seed)
    f, i, j = rng.integers(0, 6, samples), rng.integers(0, n, samples), rng.integers(0, n, samples)
    expect = ref.footprint_average(env.equirect[..., :3], n, f, i, j, k=16)
    floor = 0.01 * np.median(ref.luminance(env.equirect[..., :3]))
    err = ref.relative_luminance_error(levels[0][f, j, i, :3], expect, floor)
    return float(np.median(err)), float(np.percentile(err, 99))


@pytest.mark.slow
@pytest.mark.parametrize("name", REAL_HDRIS)
def test_accuracy_against_footprint_reference(name):
    """Issue 2's bar at 256² faces from 1024 × 512: median ≤ 0.5 %, 99th percentile ≤ 2 %."""
    median, p99 = _accuracy(hdri.read_hdri(HDRI_DIR / f"{name}.exr"))
    assert median <= 0.005 and p99 <= 0.02, (median, p99)


@pytest.mark.slow
def test_accuracy_with_large_footprints():
    """A 2048 x 1024 source (forest.exr, pixels doubled: hard edges kept) at 256² faces: each texel
    spans 2.5 source pixels, so k follows the large-footprint rule (7 x 7, not 4 x 5 x 5 at 512²);
    the bar still holds against a 24 x 24 footprint reference."""
    base = hdri.read_hdri(HDRI_DIR / "forest.exr")
    img = np.ascontiguousarray(np.repeat(np.repeat(base.equirect, 2, 0), 2, 1))
    env = hdri.Environment(base.path, base.sha256, img.shape[1], img.shape[0], base.layout, equirect=img)
    assert cubemap._supersampling(env, 256) == (7, 256)
    levels = cubemap.bake(env, 256, mips=False)
    rng = np.random.default_rng(2)
    f, i, j = rng.integers(0, 6, 4000), rng.integers(0, 256, 4000), rng.integers(0, 256, 4000)
    expect = ref.footprint_average(img[..., :3], 256, f, i, j, k=24)
    err = ref.relative_luminance_error(levels[0][f, j, i, :3], expect, 0.01 * np.median(ref.luminance(img[..., :3])))
    assert np.median(err) <= 0.005 and np.percentile(err, 99) <= 0.02, (np.median(err), np.percentile(err, 99))


def test_accuracy_on_radiance_hdr(tmp_path):
    import OpenImageIO as oiio

    pixels = oiio.ImageBuf(str(HDRI_DIR / "forest.exr")).get_pixels(oiio.FLOAT)[..., :3]
    src = write_image(tmp_path / "env.hdr", np.ascontiguousarray(pixels))
    env = hdri.read_hdri(src)
    median, p99 = _accuracy(env, samples=10000)
    assert median <= 0.005 and p99 <= 0.02, (median, p99)


def test_reference_is_converged_and_exact_on_constants():
    const = np.full((64, 128, 3), 2.5)
    got = ref.footprint_average(const, 8, np.array([0, 3, 5]), np.array([0, 4, 7]), np.array([7, 2, 0]), k=4)
    np.testing.assert_allclose(got, 2.5, rtol=1e-12)
    img = direction_coded(256).astype(np.float64) ** 3
    f, i, j = np.array([0, 2, 4]), np.array([1, 8, 15]), np.array([3, 9, 14])
    a = ref.footprint_average(img, 16, f, i, j, k=16)
    b = ref.footprint_average(img, 16, f, i, j, k=32)
    np.testing.assert_allclose(a, b, rtol=5e-4)


def test_deterministic_output(tmp_path):
    src = write_image(tmp_path / "dirs.exr", direction_coded(256) * 10)
    for ext in (".ktx2", ".dds", ".exr"):
        a, b = tmp_path / f"a{ext}", tmp_path / f"b{ext}"
        cubemap.cubemap(src, a, CubemapOptions(face_size=16))
        cubemap.cubemap(src, b, CubemapOptions(face_size=16))
        assert a.read_bytes() == b.read_bytes(), ext


def _textured_sky(w: int, seed: int = 4) -> np.ndarray:
    """A w x w/2 RGBA sky with texture down to the pixel and a 500x sun on the u = 0/1 seam."""
    h = w // 2
    rng = np.random.default_rng(seed)
    img = np.ones((h, w, 4), np.float32)
    img[..., :3] = (1.0 + cube.equirect_direction(*np.meshgrid((np.arange(w) + 0.5) / w,
                                                               (np.arange(h) + 0.5) / h))) ** 2
    img[..., :3] *= rng.uniform(0.5, 2.0, (h, w, 1)).astype(np.float32)
    img[int(0.39 * h):int(0.39 * h) + 3, 0:2, :3] = 500.0
    return img


# 256 wide: 1.3 pixels a texel, so the side faces take the strips; 512: 2.5, all lookups
@pytest.mark.slow
@pytest.mark.parametrize("width", [256, 512])
@pytest.mark.parametrize("rotate", [0.0, 37.0])
def test_float8_kernel_and_the_scalar_kernel_meet_the_bar(rotate, width):
    """From LANES_MIN_FACE on, equirect sources take resample_equirect8 (eight texels a work-item:
    side faces integrated in strips where the footprint is under 2 pixels tall, the rest by
    lookups), below it resample_to_cube. Both must meet the bar against the float64 footprint
    reference on every face, with texture down to the pixel and a sun at the u = 0/1 seam."""
    from envbake import runtime

    img = _textured_sky(width)
    env = hdri.Environment("synthetic", "", width, width // 2, "equirect", equirect=img)
    n = cubemap.LANES_MIN_FACE
    k, size = cubemap._supersampling(env, n)
    assert size == n
    fast = cubemap.bake(env, n, mips=False, rotate=rotate)[0]
    rt = runtime.get()
    c, s = np.cos(np.radians(rotate)), np.sin(np.radians(rotate))
    out = rt.empty(6 * n * n * 16)
    rt.run("resample_to_cube", (n, n, 6), rt.to_device(img), np.int32(width), np.int32(width // 2),
           np.int32(0), np.int32(n), np.int32(k), np.float32(c), np.float32(s), out,
           local_size=runtime.face_tile(n))
    scalar = rt.to_host(out, (6, n, n, 4))
    rng = np.random.default_rng(5)
    f, i, j = rng.integers(0, 6, 3000), rng.integers(0, n, 3000), rng.integers(0, n, 3000)
    expect = ref.luminance(ref.footprint_average(img[..., :3], n, f, i, j, k=32, rotate=rotate))
    for got in (fast, scalar):
        err = np.abs(ref.luminance(got[f, j, i, :3]) - expect) / expect
        assert np.median(err) <= 0.005 and np.percentile(err, 99) <= 0.02, (np.median(err), err.max())
    np.testing.assert_array_equal(fast[..., 3], 1.0)


def test_float8_kernel_has_no_seam():
    """The sky turned half a turn in its pixels (the seam and its sun now mid-image) and back by
    --rotate 180 bakes the same cube: the strips and lookups wrap in u as they read the middle."""
    img = _textured_sky(256)
    turned = np.ascontiguousarray(np.roll(img, 128, axis=1))
    a = cubemap.bake(hdri.Environment("a", "", 256, 128, "equirect", equirect=img), 64, mips=False)[0]
    b = cubemap.bake(hdri.Environment("b", "", 256, 128, "equirect", equirect=turned), 64, mips=False,
                     rotate=180.0)[0]
    np.testing.assert_allclose(b, a, rtol=2e-3)


def test_float8_kernel_polar_faces_sum_the_lookups_of_the_scalar_kernel():
    """On the polar faces away from the poles, resample_equirect8 makes the same k x k lookups as
    resample_to_cube's exact ones, summed by pixel (WINDOW_TAPS) or by lookup: at 256² the two
    agree to 8.6e-5 at most (the affine map's bend); a window a column off is 34 % out at p99."""
    from envbake import runtime

    n, width = 256, 1024
    img = _textured_sky(width)
    env = hdri.Environment("synthetic", "", width, width // 2, "equirect", equirect=img)
    k, _ = cubemap._supersampling(env, n)
    fast = cubemap.bake(env, n, mips=False)[0]
    rt = runtime.get()
    out = rt.empty(6 * n * n * 16)
    rt.run("resample_to_cube", (n, n, 6), rt.to_device(img), np.int32(width), np.int32(width // 2),
           np.int32(0), np.int32(n), np.int32(k), np.float32(1), np.float32(0), out,
           local_size=runtime.face_tile(n))
    exact = rt.to_host(out, (6, n, n, 4))
    s = ((np.arange(n) + 0.5) * 2 / n - 1) ** 2
    r2 = s[None, :] + s[:, None]
    away = r2 / (1 + r2) >= 0.09  # beyond resample_to_cube's own POLAR_RHO2
    for face in (2, 3):
        np.testing.assert_allclose(fast[face][away, :3], exact[face][away, :3], rtol=5e-4)


@pytest.mark.parametrize("n", [64, 128])
def test_float8_kernel_level0_half_and_level1(n):
    """resample_equirect8 writes level 0 as the bits formats.to_half gives its float32 texels (over
    65504 clamped, never Inf) and makes level 1 itself: each texel the solid-angle weighted mean
    of its four children, which cube_downsample from the float32 level 0 must reproduce, and for a
    streamed file its half bits too."""
    from envbake import formats, runtime

    img = _textured_sky(4 * n)
    img[:40, :, :3] *= 1e4  # a sky over the half range near the +Y pole
    env = hdri.Environment("synthetic", "", 4 * n, 2 * n, "equirect", equirect=img)
    floats = cubemap.bake(env, n)
    halves = cubemap.bake(env, n, half=True)
    assert halves[0].dtype == np.float16 and floats[0].dtype == np.float32
    assert floats[0].max() > formats.HALF_MAX and np.isfinite(halves[0]).all()
    np.testing.assert_array_equal(halves[0].view(np.uint16), formats.to_half(floats[0]).view(np.uint16))
    assert len(halves) == len(floats) == int(np.log2(n)) + 1
    for a, b in zip(halves[1:], floats[1:]):
        np.testing.assert_array_equal(a, b)
    rt = runtime.get()
    level1 = rt.empty(6 * (n // 2) ** 2 * 16)
    rt.run("cube_downsample", (n // 2, n // 2, 1), rt.to_device(floats[0]), np.int32(n), level1)
    np.testing.assert_allclose(floats[1], rt.to_host(level1, (6, n // 2, n // 2, 4)), rtol=1e-6)
    # handed out a face at a time (a streamed file), level 1 comes as the half bits of its float32
    baking = cubemap.CubeBake(env, n, half=True)
    faces = {(level, face): texels.copy() for level, face, texels in baking.faces()}
    streamed = baking.result
    assert sorted(faces) == [(level, face) for level in (0, 1) for face in range(6)]
    for face in range(6):
        np.testing.assert_array_equal(faces[0, face].view(np.uint16), halves[0][face].view(np.uint16))
        np.testing.assert_array_equal(faces[1, face].view(np.uint16), formats.to_half(floats[1][face]).view(np.uint16))
    for a, b in zip(streamed[1:], floats[1:]):
        np.testing.assert_array_equal(a, b)
    # and a bake at twice the size, filtered down, also goes through the kernel's level 1
    assert len(cubemap.bake(env, n // 2, mips=False)) == 1


@pytest.mark.parametrize("width, n", [(256, 64), (1024, 16)])  # 16 from 1024: baked at 128, filtered down
def test_streamed_ktx2_is_the_plain_write(tmp_path, width, n):
    """cubemap() hands level 0's faces to the KTX2 file as the device finishes them; the file is
    byte for byte what baking first and writing after gives."""
    img = _textured_sky(width)
    src = write_image(tmp_path / "sky.exr", img[..., :3], "half")
    streamed = cubemap.cubemap(src, tmp_path / "streamed.ktx2", CubemapOptions(face_size=n)).path
    env = hdri.read_hdri(src)
    plain = cubemap.write(env, cubemap.bake(env, n, half=True), tmp_path / "plain.ktx2").path
    assert streamed.read_bytes() == plain.read_bytes()


def test_streamed_ktx2_failing_midway_leaves_the_old_file(tmp_path, monkeypatch):
    src = write_image(tmp_path / "sky.exr", direction_coded(256))
    out = tmp_path / "sky.ktx2"
    out.write_bytes(b"the previous bake")
    real_faces = cubemap.CubeBake.faces

    def failing_faces(self):
        for level, face, texels in real_faces(self):
            if face == 2:
                raise RuntimeError("device lost")
            yield level, face, texels

    monkeypatch.setattr(cubemap.CubeBake, "faces", failing_faces)
    with pytest.raises(RuntimeError, match="device lost"):
        cubemap.cubemap(src, out, CubemapOptions(face_size=64))
    assert out.read_bytes() == b"the previous bake"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sky.exr", "sky.ktx2"]
