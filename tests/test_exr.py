"""OpenEXR container: files read back with OpenImageIO, cube faces checked with OpenEXR's own formulas
and OpenEXR's own converter.

OIIO's TextureSystem treats every environment as lat-long, so it cannot check cube faces. Instead this
file carries its own transcription of ImfEnvmap.cpp (LatLongMap::direction, CubeMap::direction,
pixelPosition and faceAndPixelPosition), checks that transcription against the corner diagram in
ImfEnvmap.h, derives from LatLongMap::direction how OpenEXR's world sits in envbake's, and then checks
every texel of the written files against it. Where `exrenvmap` (Debian package openexr) is installed,
envbake's cube EXR is also compared with what OpenEXR's converter makes of the same equirect.
"""

from __future__ import annotations

import resource
import shutil
import subprocess
import time

import numpy as np
import OpenImageIO as oiio
import pytest

from envbake import containers, cube, exr
from envbake.errors import InputError, OptionError
from envbake.formats import HALF_MAX
from envbake.texture import Texture

from .conftest import SAMPLE_HDRI, run_cli

POS_X, NEG_X, POS_Y, NEG_Y, POS_Z, NEG_Z = range(6)


# -- OpenEXR's cube-map formulas, transcribed from ImfEnvmap.cpp (CubeMap namespace) ----------------
# sof = sizeOfFace; the data window of a level is (0, 0) - (sof - 1, 6 sof - 1).

def exr_direction(face: int, sof: int, pif):
    """CubeMap::direction: position in face (x, y) -> direction in OpenEXR's world."""
    if sof > 1:
        px, py = pif[0] / (sof - 1) * 2 - 1, pif[1] / (sof - 1) * 2 - 1
    else:
        px, py = 0.0, 0.0
    return np.array({
        POS_X: (1, px, py), NEG_X: (-1, px, py),
        POS_Y: (px, 1, py), NEG_Y: (px, -1, py),
        POS_Z: (px, py, 1), NEG_Z: (px, py, -1),
    }[face], dtype=np.float64)


def exr_pixel_position(face: int, sof: int, pif):
    """CubeMap::pixelPosition: position in face -> pixel (x, y) of the stacked image."""
    min_x, max_x = 0, sof - 1
    min_y, max_y = face * sof, face * sof + sof - 1
    return {
        POS_X: (min_x + pif[1], max_y - pif[0]),
        NEG_X: (max_x - pif[1], max_y - pif[0]),
        POS_Y: (min_x + pif[0], max_y - pif[1]),
        NEG_Y: (min_x + pif[0], min_y + pif[1]),
        POS_Z: (max_x - pif[0], max_y - pif[1]),
        NEG_Z: (min_x + pif[0], max_y - pif[1]),
    }[face]


def exr_face_and_pixel_position(d, sof: int):
    """CubeMap::faceAndPixelPosition: direction (OpenEXR's world) -> (face, position in face)."""
    ax, ay, az = abs(d[0]), abs(d[1]), abs(d[2])
    if ax >= ay and ax >= az:
        pif = ((d[1] / ax + 1) / 2 * (sof - 1), (d[2] / ax + 1) / 2 * (sof - 1))
        return (POS_X if d[0] > 0 else NEG_X), pif
    if ay >= az:
        pif = ((d[0] / ay + 1) / 2 * (sof - 1), (d[2] / ay + 1) / 2 * (sof - 1))
        return (POS_Y if d[1] > 0 else NEG_Y), pif
    pif = ((d[0] / az + 1) / 2 * (sof - 1), (d[1] / az + 1) / 2 * (sof - 1))
    return (POS_Z if d[2] > 0 else NEG_Z), pif


def exr_latlong_direction(width: int, height: int, x, y):
    """LatLongMap::direction of pixel position (x, y) in a data window (0, 0) - (width - 1, height - 1)."""
    latitude = -np.pi * (y / (height - 1) - 0.5)
    longitude = -2.0 * np.pi * (x / (width - 1) - 0.5)
    return np.stack([np.sin(longitude) * np.cos(latitude), np.sin(latitude),
                     np.cos(longitude) * np.cos(latitude)], axis=-1)


def exr_to_envbake(d):
    """OpenEXR's world -> envbake's, as test_latlong_maps_put_openexr_a_quarter_turn_from_envbake finds it."""
    return np.array([d[2], d[1], -d[0]])


def exr_texel_table(sof: int):
    """For every texel of a level: (pixel x, pixel y, unit direction in envbake's world)."""
    rows = []
    for face in range(6):
        for a in range(sof):
            for b in range(sof):
                x, y = exr_pixel_position(face, sof, (a, b))
                d = exr_to_envbake(exr_direction(face, sof, (a, b)))
                rows.append((int(x), int(y), d / np.linalg.norm(d)))
    xs = np.array([r[0] for r in rows])
    ys = np.array([r[1] for r in rows])
    return xs, ys, np.array([r[2] for r in rows])


# -- checks of the transcription on closed forms ----------------------------------------------------

# ImfEnvmap.h's diagram: cube corners 0..7 (bit 0: +x, bit 1: +y, bit 2: +z), and the corner each face
# shows at its top-left, top-right, bottom-left and bottom-right pixel of the stacked image.
CORNER = {i: np.array([1 if i & 1 else -1, 1 if i & 2 else -1, 1 if i & 4 else -1], float) for i in range(8)}
DIAGRAM = {POS_X: (3, 7, 1, 5), NEG_X: (6, 2, 4, 0), POS_Y: (6, 7, 2, 3),
           NEG_Y: (0, 1, 4, 5), POS_Z: (7, 6, 5, 4), NEG_Z: (2, 3, 0, 1)}


@pytest.mark.parametrize("sof", [2, 5])
def test_transcribed_formulas_match_the_header_diagram(sof):
    for face, corners in DIAGRAM.items():
        seen = {}
        for a in range(sof):
            for b in range(sof):
                x, y = exr_pixel_position(face, sof, (a, b))
                seen[(x, y - face * sof)] = exr_direction(face, sof, (a, b))
        assert len(seen) == sof * sof  # pixelPosition is a bijection onto the face's block
        last = sof - 1
        for corner, pixel in zip(corners, [(0, 0), (last, 0), (0, last), (last, last)]):
            np.testing.assert_array_equal(seen[pixel], CORNER[corner], err_msg=f"face {face} pixel {pixel}")


def test_transcribed_formulas_invert_each_other():
    sof = 7
    for face in range(6):
        for a in range(1, sof - 1):  # interior: edge texels belong to two faces
            for b in range(1, sof - 1):
                f, pif = exr_face_and_pixel_position(exr_direction(face, sof, (a, b)), sof)
                assert f == face
                np.testing.assert_allclose(pif, (a, b), atol=1e-12)


def test_latlong_maps_put_openexr_a_quarter_turn_from_envbake():
    """The same lat-long image is the same environment to OpenEXR and to envbake: its pixel at
    fraction (u, v) of the width and height is LatLongMap::direction in OpenEXR's world and
    cube.equirect_direction(u, v) in envbake's. The map between the two is (x, y, z) -> (z, y, -x),
    envbake's rotate_y(+90 degrees); z negated (the old reading) is not it."""
    w, h = 64, 32
    y, x = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    exr_dirs = exr_latlong_direction(w, h, x, y)
    envbake_dirs = cube.equirect_direction(x / (w - 1), y / (h - 1))
    np.testing.assert_allclose(cube.exr_to_envbake(exr_dirs), envbake_dirs, atol=1e-6)
    np.testing.assert_allclose(cube.envbake_to_exr(envbake_dirs), exr_dirs, atol=1e-6)
    np.testing.assert_allclose(np.stack([exr_to_envbake(d) for d in exr_dirs.reshape(-1, 3)]),
                               envbake_dirs.reshape(-1, 3), atol=1e-6)
    np.testing.assert_allclose(cube.rotate_y(exr_dirs, 90.0), envbake_dirs, atol=1e-6)
    assert np.abs(exr_dirs * [1, 1, -1] - envbake_dirs).max() > 1.0


# -- helpers -----------------------------------------------------------------------------------------

def direction_cube(n: int) -> np.ndarray:
    """A GL cube (6, n, n, 4) whose texels hold their own unit direction, alpha 1."""
    d = cube.texel_directions(n).astype(np.float32)
    return np.concatenate([d, np.ones(d.shape[:-1] + (1,), np.float32)], axis=-1)


def gl_mip_chain(level0: np.ndarray) -> list[np.ndarray]:
    levels = [level0]
    while levels[-1].shape[1] > 1:
        a = levels[-1]
        levels.append(0.25 * (a[:, 0::2, 0::2] + a[:, 1::2, 0::2] + a[:, 0::2, 1::2] + a[:, 1::2, 1::2]))
    return levels


def oiio_levels(path):
    """Every MIP level of `path` as OIIO reads it, with the level's spec."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    out = []
    while inp.seek_subimage(0, len(out)):
        spec = oiio.ImageSpec(inp.spec())
        out.append((spec, inp.read_image(oiio.FLOAT)))
    inp.close()
    return out


def exr_header_attributes(path) -> dict:
    """The raw attribute list of the (single-part) EXR header: name -> (type, value bytes)."""
    data = path.read_bytes()
    assert data[:4] == b"\x76\x2f\x31\x01"
    pos, attrs = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        size = int.from_bytes(data[type_end + 1:type_end + 5], "little")
        attrs[data[pos:name_end].decode()] = (data[name_end + 1:type_end].decode(),
                                              data[type_end + 5:type_end + 5 + size])
        pos = type_end + 5 + size
    return attrs


def angle_errors(values: np.ndarray, expected: np.ndarray) -> np.ndarray:
    v = values[..., :3] / np.linalg.norm(values[..., :3], axis=-1, keepdims=True)
    return np.arccos(np.clip(np.sum(v * expected, axis=-1), -1.0, 1.0))


# -- cube maps -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt, pixel_type", [("rgba32f", "float"), ("rgba16f", "half")])
def test_cube_faces_follow_openexr_orientation(tmp_path, fmt, pixel_type):
    n = 16
    path = exr.write(tmp_path / "cube.exr", Texture("cube", [direction_cube(n)], fmt))
    (spec, image), = oiio_levels(path)
    assert (spec.width, spec.height) == (n, 6 * n)
    assert str(spec.format) == pixel_type
    assert spec.tile_width == 0  # one level: scanline file
    assert list(spec.channelnames) == ["R", "G", "B", "A"]
    assert spec.get_string_attribute("textureformat") == "CubeFace Environment"
    assert exr_header_attributes(path)["envmap"] == ("envmap", b"\x01")  # ENVMAP_CUBE

    xs, ys, expected = exr_texel_table(n)
    err = angle_errors(image[ys, xs], expected) / (2.0 / n)  # in texels (at a face centre)
    rows = ys % n
    edge = (xs == 0) | (xs == n - 1) | (rows == 0) | (rows == n - 1)
    # Interior texels: bilinear error only. Edge texels sit on the cube's edges, where the seamless
    # lookup takes its off-face taps from the neighbour face (about 0.12 texel measured).
    assert err[~edge].max() < 0.05, f"interior: max angle error {err[~edge].max():.3f} texel"
    assert err.max() < 0.25, f"max angle error {err.max():.3f} texel"
    np.testing.assert_allclose(image[..., 3], 1.0, atol=1e-3)

    # Spelled out: OpenEXR's +X, -X, +Z, -Z blocks show GL's -Z, +Z, +X, -X, and the corner texel
    # centres sit on cube corners.
    centre = n // 2
    for face, axis in [(POS_X, (0, 0, -1)), (NEG_X, (0, 0, 1)), (POS_Y, (0, 1, 0)), (NEG_Y, (0, -1, 0)),
                       (POS_Z, (1, 0, 0)), (NEG_Z, (-1, 0, 0))]:
        block = image[face * n:(face + 1) * n]
        mid = 0.25 * (block[centre - 1, centre - 1] + block[centre, centre - 1]
                      + block[centre - 1, centre] + block[centre, centre])[:3]
        assert np.dot(mid / np.linalg.norm(mid), axis) > 0.999, (face, mid)
    corner = image[POS_X * n + 0, 0, :3]  # diagram: corner 3 = (+x, +y, -z) in OpenEXR = (-x, +y, -z) in envbake
    np.testing.assert_allclose(corner / np.linalg.norm(corner), np.array([-1, 1, -1]) / np.sqrt(3), atol=0.02)


def test_stacking_gl_faces_would_fail_the_orientation_check(tmp_path):
    """The check above is strong enough: naively stacked GL faces (centre-sampled, GL orientation) fail."""
    n = 16
    gl = direction_cube(n)
    xs, ys, expected = exr_texel_table(n)
    err = angle_errors(gl.reshape(6 * n, n, 4)[ys, xs], expected)
    assert err.max() > 1.0


def test_cube_mip_chain_has_every_openexr_level(tmp_path):
    n = 16
    gl = gl_mip_chain(direction_cube(n))
    path = exr.write(tmp_path / "mips.exr", Texture("cube", gl, "rgba32f"))
    levels = oiio_levels(path)
    sizes = [(s.width, s.height) for s, _ in levels]
    assert sizes == [(16, 96), (8, 48), (4, 24), (2, 12), (1, 6), (1, 3), (1, 1)]
    spec0 = levels[0][0]
    assert spec0.tile_width > 0 and spec0.get_string_attribute("textureformat") == "CubeFace Environment"
    assert exr_header_attributes(path)["envmap"] == ("envmap", b"\x01")
    tiles = exr_header_attributes(path)["tiles"][1]
    assert tiles[8] == 1  # levelMode MIPMAP_LEVELS, roundingMode ROUND_DOWN (bits 4-7 zero)

    for k, sof in enumerate([16, 8, 4]):  # orientation holds on the mip levels too
        xs, ys, expected = exr_texel_table(sof)
        err = angle_errors(levels[k][1][ys, xs], expected) / (2.0 / sof)
        assert err.max() < 0.3, (k, err.max())

    # Face size 1: one texel per face, OpenEXR's face f showing GL's face turned a quarter about +Y.
    exr_face_to_gl = [5, 4, 2, 3, 0, 1]
    one = levels[4][1][:, 0]
    np.testing.assert_allclose(one, gl[4][exr_face_to_gl, 0, 0], atol=1e-6)
    np.testing.assert_allclose(levels[5][1][:, 0], 0.5 * (one[0::2] + one[1::2]), atol=1e-6)
    np.testing.assert_allclose(levels[6][1][0, 0], one.mean(axis=0), atol=1e-6)


def test_cube_partial_chain_is_completed_from_the_finest_level(tmp_path):
    n = 8
    rng = np.random.default_rng(3)
    level0 = rng.uniform(0.5, 2.0, size=(6, n, n, 4)).astype(np.float32)
    full = gl_mip_chain(level0)
    partial = exr.write(tmp_path / "partial.exr", Texture("cube", full[:2], "rgba32f"))
    complete = exr.write(tmp_path / "full.exr", Texture("cube", full, "rgba32f"))
    a, b = oiio_levels(partial), oiio_levels(complete)
    assert [s.height for s, _ in a] == [48, 24, 12, 6, 3, 1]
    for (_, x), (_, y) in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-5)


def test_cube_half_clamps_to_the_largest_half(tmp_path):
    level = np.full((6, 4, 4, 4), 1.0e6, np.float32)
    (_, image), = oiio_levels(exr.write(tmp_path / "hot.exr", Texture("cube", [level], "rgba16f")))
    assert np.all(np.isfinite(image)) and np.all(image == HALF_MAX)


# -- 2D images -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt, names, pixel_type", [
    ("rgba32f", ["R", "G", "B", "A"], "float"), ("rgba16f", ["R", "G", "B", "A"], "half"),
    ("rg32f", ["R", "G"], "float"), ("rg16f", ["R", "G"], "half"),
    ("r32f", ["Y"], "float"), ("r16f", ["Y"], "half")])
def test_2d_single_level_is_a_scanline_file(tmp_path, fmt, names, pixel_type):
    rng = np.random.default_rng(1)
    img = rng.uniform(-4, 4, size=(12, 20, len(names))).astype(np.float32)
    (spec, back), = oiio_levels(exr.write(tmp_path / "img.exr", Texture("2d", [img], fmt)))
    assert spec.tile_width == 0 and (spec.width, spec.height) == (20, 12)
    assert list(spec.channelnames) == names and str(spec.format) == pixel_type
    expected = img if pixel_type == "float" else img.astype(np.float16).astype(np.float32)
    np.testing.assert_array_equal(back.reshape(img.shape), expected)
    assert "envmap" not in exr_header_attributes(tmp_path / "img.exr")


def test_2d_mips_become_a_tiled_mipmap(tmp_path):
    rng = np.random.default_rng(2)
    level0 = rng.uniform(0, 1, size=(16, 32, 2)).astype(np.float32)
    level1 = 0.25 * (level0[0::2, 0::2] + level0[1::2, 0::2] + level0[0::2, 1::2] + level0[1::2, 1::2])
    path = exr.write(tmp_path / "lut.exr", Texture("2d", [level0, level1], "rg32f"))
    levels = oiio_levels(path)
    assert [(s.width, s.height) for s, _ in levels] == [(32, 16), (16, 8), (8, 4), (4, 2), (2, 1), (1, 1)]
    assert levels[0][0].tile_width > 0
    assert levels[0][0].get_string_attribute("textureformat") == "Plain Texture"
    np.testing.assert_array_equal(levels[0][1], level0)
    np.testing.assert_array_equal(levels[1][1], level1)
    for k in range(2, 6):  # missing levels: 2x2 box averages of the level above
        above = levels[k - 1][1]
        h, w = levels[k][1].shape[:2]
        box = above.reshape(h, above.shape[0] // h, w, above.shape[1] // w, 2).mean(axis=(1, 3))
        np.testing.assert_allclose(levels[k][1], box, rtol=1e-6)


def test_2d_odd_sizes_round_down(tmp_path):
    img = np.ones((20, 33, 4), np.float32) * 3.0
    path = exr.write(tmp_path / "odd.exr", Texture("2d", [img, np.ones((10, 16, 4), np.float32) * 3.0], "rgba16f"))
    levels = oiio_levels(path)
    assert [(s.width, s.height) for s, _ in levels] == [(33, 20), (16, 10), (8, 5), (4, 2), (2, 1), (1, 1)]
    for _, px in levels:  # box filtering of a constant image keeps it constant
        np.testing.assert_allclose(px, 3.0, rtol=1e-3)


# -- bad options, determinism, reader -------------------------------------------------------------

@pytest.mark.parametrize("fmt, channels", [("rgb9e5", 3), ("b10g11r11", 3), ("r8", 1)])
def test_packed_and_8bit_formats_are_refused(tmp_path, fmt, channels):
    tex = Texture("2d", [np.zeros((4, 4, channels), np.float32)], fmt)
    with pytest.raises(OptionError, match="half or float"):
        exr.write(tmp_path / "x.exr", tex)
    assert list(tmp_path.iterdir()) == []


def test_3d_is_refused(tmp_path):
    with pytest.raises(OptionError, match="3D"):
        exr.write(tmp_path / "v.exr", Texture("3d", [np.zeros((4, 4, 4, 1), np.float32)], "r16f"))
    assert list(tmp_path.iterdir()) == []


def test_same_texture_same_bytes(tmp_path):
    tex = Texture("cube", gl_mip_chain(direction_cube(8)), "rgba16f")
    a = exr.write(tmp_path / "a.exr", tex).read_bytes()
    b = exr.write(tmp_path / "b.exr", tex).read_bytes()
    assert a == b
    assert "capDate" not in exr_header_attributes(tmp_path / "a.exr")  # no wall-clock stamp
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exr", "b.exr"]  # no temp files left


def test_read_cube_round_trip(tmp_path):
    n = 16
    gl = gl_mip_chain(direction_cube(n))
    path = containers.write(tmp_path / "sky.exr", Texture("cube", gl, "rgba32f"))
    info = containers.read(path)
    assert info.container == "exr" and info.kind == "cube" and info.extras["envmap"] == "cube"
    assert (info.width, info.height, info.faces, info.format) == (n, n, 6, "rgba32f")
    assert [lvl.shape for lvl in info.levels][:2] == [(96, 16, 4), (48, 8, 4)]
    assert len(info.levels) == 7
    tex = info.texture
    assert tex.kind == "cube" and len(tex.levels) == 5
    # Back in GL layout: each texel holds (close to) its own direction again.
    err = angle_errors(tex.levels[0], cube.texel_directions(n)) / (2.0 / n)
    assert err.max() < 0.25


def test_read_2d_and_foreign_layouts(tmp_path):
    img = np.arange(24 * 2, dtype=np.float32).reshape(4, 6, 2)
    info = exr.read(exr.write(tmp_path / "rg.exr", Texture("2d", [img], "rg32f")))
    assert (info.kind, info.format, info.width, info.height) == ("2d", "rg32f", 6, 4)
    np.testing.assert_array_equal(info.levels[0], img)
    np.testing.assert_array_equal(info.texture.levels[0], img)

    # An RGB half file written by OIIO itself: not one of envbake's formats, so no Texture.
    path = tmp_path / "rgb.exr"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(8, 4, 3, oiio.HALF))
    assert out.write_image(np.ones((4, 8, 3), np.float32))
    out.close()
    del out
    info = exr.read(path)
    assert info.format == "rgb16f" and info.texture is None and info.extras["channel_names"] == ["R", "G", "B"]


def test_unreadable_files_are_invalid_exr(tmp_path):
    good = exr.write(tmp_path / "good.exr", Texture("2d", [np.ones((64, 64, 4), np.float32)], "rgba32f"))
    truncated = tmp_path / "truncated.exr"
    truncated.write_bytes(good.read_bytes()[:400])
    garbage = tmp_path / "garbage.exr"
    garbage.write_bytes(b"\x76\x2f\x31\x01" + b"\xff" * 64)
    for path in (truncated, garbage):
        with pytest.raises(InputError, match="invalid EXR") as exc:
            exr.read(path)
        assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_cube_envmap_with_wrong_shape_is_invalid(tmp_path):
    path = tmp_path / "bad_cube.exr"
    spec = oiio.ImageSpec(8, 40, 4, oiio.HALF)
    spec.attribute("textureformat", "CubeFace Environment")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ones((40, 8, 4), np.float32))
    out.close()
    del out
    with pytest.raises(InputError, match="N x 6N"):
        exr.read(path)


def test_a_failed_write_leaves_no_file(tmp_path, monkeypatch):
    target = tmp_path / "sky.exr"
    target.write_bytes(b"previous")

    def fail_half_way(target_path, tmp, images, *args):
        tmp.write_bytes(b"\x76\x2f\x31\x01 half an EXR")
        raise RuntimeError("disk full")

    monkeypatch.setattr(exr.imageio, "write_exr", fail_half_way)
    with pytest.raises(RuntimeError):
        exr.write(target, Texture("cube", [direction_cube(4)], "rgba16f"))
    assert target.read_bytes() == b"previous"  # the old file is untouched, no temp file is left
    assert [p.name for p in tmp_path.iterdir()] == ["sky.exr"]


def test_real_hdri_as_2d_mipmap(tmp_path):
    inp = oiio.ImageInput.open(str(SAMPLE_HDRI))
    rgb = inp.read_image(oiio.FLOAT)[..., :3]
    inp.close()
    rgba = np.concatenate([rgb, np.ones(rgb.shape[:-1] + (1,), np.float32)], axis=-1)
    path = exr.write(tmp_path / "sunset_mips.exr", Texture("2d", [rgba], "rgba16f"))
    (spec, back), = oiio_levels(path)
    assert spec.tile_width == 0
    np.testing.assert_array_equal(back, np.clip(rgba, -HALF_MAX, HALF_MAX).astype(np.float16).astype(np.float32))

    path = exr.write(tmp_path / "sunset_mips.exr", Texture("2d", [rgba, _box2(rgba)], "rgba32f"))
    levels = oiio_levels(path)
    h, w = rgba.shape[:2]
    assert [(s.width, s.height) for s, _ in levels] == [(max(1, w >> k), max(1, h >> k)) for k in range(len(levels))]
    assert (levels[-1][0].width, levels[-1][0].height) == (1, 1)
    np.testing.assert_array_equal(levels[0][1], rgba)
    # the 1 x 1 level is the image's mean (every level is an exact 2 x 2 average of the one above)
    np.testing.assert_allclose(levels[-1][1][0, 0], rgba.astype(np.float64).mean(axis=(0, 1)), rtol=1e-4)


def _box2(a):
    return 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])


# -- against OpenEXR's own converter ---------------------------------------------------------------

EXRENVMAP = shutil.which("exrenvmap")
needs_exrenvmap = pytest.mark.skipif(EXRENVMAP is None, reason="exrenvmap (Debian package openexr) is not installed")


def exrenvmap(*args):
    """Run OpenEXR's exrenvmap with its defaults unless told (-f 1 5: a tent filter 1.5 texels wide,
    5 x 5 lookups, on a bilinear source; no -b blur)."""
    proc = subprocess.run([EXRENVMAP, *map(str, args)], capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"exrenvmap {' '.join(map(str, args))}: {proc.stderr}"


def read_rgb(path) -> np.ndarray:
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    rgb = inp.read_image(0, 0, 0, 3, oiio.FLOAT)
    inp.close()
    return rgb


def luminance(rgb: np.ndarray) -> np.ndarray:
    return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]


def median_relative_error(values: np.ndarray, reference: np.ndarray) -> float:
    """Median over texels of |Y - Y_ref| / Y_ref (Rec. 709 luminance)."""
    ref = luminance(reference)
    return float(np.median(np.abs(luminance(values) - ref) / np.maximum(ref, 1e-6)))


def source_hdri(name: str, tmp_path):
    """sunset: the committed sample; synthetic: 1 + direction in RGB, so a turned or mirrored face fails."""
    if name == "sunset":
        return SAMPLE_HDRI
    from .test_cubemap import direction_coded, write_image

    return write_image(tmp_path / "synthetic.exr", direction_coded(512))


# The bar, 3 % median. Measured at 64^2 faces: sunset 0.33 % (against exrenvmap's cube) and
# 1.2 % (round trip), synthetic 0.05 % and 0.05 %; with z negated (the old mapping) 41 % / 28 % and
# 20 % / 17 %, and the identity or the other quarter turn 17-45 %.
@pytest.mark.slow
@needs_exrenvmap
@pytest.mark.parametrize("name", ["sunset", "synthetic"])
def test_cube_exr_agrees_with_exrenvmap_both_ways(tmp_path, name):
    source = source_hdri(name, tmp_path)
    ours, theirs, back = tmp_path / "cube.exr", tmp_path / "exrenvmap_cube.exr", tmp_path / "back.exr"
    run_cli("cubemap", source, "-o", ours, "--size", 64, "--quiet", check=0)
    exrenvmap("-li", "-c", "-w", 64, source, theirs)
    mine, ref = read_rgb(ours), read_rgb(theirs)
    assert mine.shape == ref.shape == (6 * 64, 64, 3)
    err = median_relative_error(mine, ref)
    assert err < 0.03, f"cube EXR vs exrenvmap -li -c: median luminance error {err:.2%}"

    # and OpenEXR, reading envbake's cube back into a lat-long map, gets the source again
    src = read_rgb(source)
    exrenvmap("-ci", "-l", "-w", src.shape[1], ours, back)
    round_trip = read_rgb(back)
    assert round_trip.shape == src.shape
    err = median_relative_error(round_trip, src)
    assert err < 0.03, f"exrenvmap -ci -l of the cube EXR vs the source: median luminance error {err:.2%}"


# -- fuzzing the cube reader -----------------------------------------------------------------------

def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    """One mutation of a file: flipped bits, a run of random bytes, a truncation, a 32-bit value
    of the header set to an extreme, or a span dropped or repeated."""
    b = bytearray(data)
    kind = rng.integers(5)
    if kind == 0:
        for _ in range(rng.integers(1, 4)):
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
    elif kind == 1:
        i, k = rng.integers(len(b)), int(rng.integers(1, 9))
        b[i:i + k] = rng.integers(0, 256, k, dtype=np.uint8).tobytes()
    elif kind == 2:
        del b[rng.integers(len(b)):]
    elif kind == 3:
        i = rng.integers(min(len(b) - 4, 400))
        value = int(rng.choice([0, 1, 65536, 1 << 24, 0x7fffffff, 0x80000000, 0xffffffff]))
        b[i:i + 4] = value.to_bytes(4, "little")
    else:
        i, j = sorted(int(v) for v in rng.integers(len(b), size=2))
        b = b[:i] + b[j:] if rng.integers(2) else b[:j] + b[i:j] + b[j:]
    return bytes(b)


def _set_data_window(data: bytes, x_max: int, y_max: int) -> bytes:
    key = b"dataWindow\x00box2i\x00"
    at = data.index(key) + len(key) + 4 + 8  # past the size and (x_min, y_min)
    return data[:at] + x_max.to_bytes(4, "little") + y_max.to_bytes(4, "little") + data[at + 8:]


@pytest.mark.slow
def test_fuzzed_cube_exr_is_refused_or_read(tmp_path):
    """Mutations of small valid cube EXRs (fixed seed): each one read by exr.read (envbake info) and
    hdri.read_hdri (cubemap, prefilter) either raises InputError, one line naming the file, or gives
    a well-formed result; no other exception, no case over a second, no large allocation. A few go
    through the CLI too: exit 1 with one line on stderr, or 0."""
    from envbake import hdri

    n = 8
    faces = direction_cube(n) + np.array([1.5, 1.5, 1.5, 0.0], np.float32)
    seeds = [exr.write(tmp_path / "zip.exr", Texture("cube", [faces], "rgba16f")).read_bytes(),
             exr.write(tmp_path / "none.exr", Texture("cube", [faces], "rgba32f"),
                       exr.ExrOptions(compression="none")).read_bytes(),
             exr.write(tmp_path / "mips.exr", Texture("cube", gl_mip_chain(faces), "rgba16f")).read_bytes()]
    rng = np.random.default_rng(20240615)
    cases = [_mutate(rng, seeds[k % 3]) for k in range(450)]
    # data windows far past what the files hold: refused before anything that size is allocated
    cases += [_set_data_window(seed, x, y) for seed in seeds
              for x, y in [(7, 1 << 20), (1 << 14, 1 << 14), (1 << 15, 1 << 16), (7, 0x7ffffff0)]]
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    outcomes = {"refused": 0, "read": 0}
    both_refused, both_read = [], []  # cases for the CLI
    path = tmp_path / "mutated.exr"
    for k, data in enumerate(cases):
        path.write_bytes(data)
        read_by = []
        for read in (exr.read, hdri.read_hdri):
            start = time.perf_counter()
            try:
                result = read(path)
            except InputError as exc:
                message = str(exc)
                assert message.startswith(str(path)) and "\n" not in message and message.isprintable(), message
                outcomes["refused"] += 1
            else:
                outcomes["read"] += 1
                read_by.append(read)
                if read is exr.read:
                    assert len(result.levels) == len(result.extras["level_sizes"]) >= 1
                    for (w, h), level in zip(result.extras["level_sizes"], result.levels):
                        assert level.shape[:2] == (h, w)
                else:
                    pixels = result.faces if result.faces is not None else result.equirect
                    assert pixels.dtype == np.float32 and np.isfinite(pixels).all()
                    if result.layout == "cube":
                        assert pixels.shape == (6, result.width, result.width, 4)
            seconds = time.perf_counter() - start
            assert seconds < 1.0, f"case {k}: {read.__module__} took {seconds:.1f} s"
        if not read_by and len(both_refused) < 2:
            both_refused.append(data)
        elif len(read_by) == 2 and not both_read:
            both_read.append(data)
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak_before) / 1024
    assert grown_mib < 256, f"reading the mutated files raised the peak memory by {grown_mib:.0f} MiB"
    assert outcomes["refused"] > 200 and outcomes["read"] > 50, outcomes  # both paths exercised
    print(f"{len(cases)} mutated cube EXRs, {sum(outcomes.values())} reads: {outcomes}")

    for data, code in [(d, 1) for d in both_refused] + [(d, 0) for d in both_read]:
        path.write_bytes(data)
        for command in (["info", path], ["cubemap", path, "-o", tmp_path / "out.ktx2", "--quiet"]):
            proc = run_cli(*command)
            assert proc.returncode == code, (command, proc.returncode, proc.stderr)
            if code:
                lines = proc.stderr.strip().splitlines()
                assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in proc.stderr, proc.stderr
