"""DDS writer/reader: header fields against DirectXTex's DDS.h, data layout, OpenImageIO read-back, round trips.

The constants below are copied by name from DirectXTex/DDS.h (and DXGI_FORMAT from dxgiformat.h), not
imported from envbake.dds, so a wrong constant in the module cannot agree with its own test.

OpenImageIO's DDS reader (3.x) reads no float DXGI format (it says "Unsupported DXGI format" for
2/10/16/34/41/54/61: it reads BCn, R8G8B8A8/B8G8R8A8/R10G10B10A2 and R16_UNORM, the last as 8 bits),
and for a cube map it gives mip levels above 0 the size of the level before (reads hit EOF). So it checks
our headers and layout through files whose dxgiFormat we patch to B8G8R8A8_UNORM, a format of the same
4 bytes per texel as r32f / rg16f: OIIO then locates every level, face and slice from our header alone,
and must hand back our exact bytes.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import OpenImageIO as oiio
import pytest

from envbake import containers, dds
from envbake.errors import InputError
from envbake.formats import FORMATS
from envbake.texture import Texture

# -- DirectXTex DDS.h ----------------------------------------------------------------------------
DDS_MAGIC = 0x20534444                      # "DDS "
DDS_FOURCC = 0x00000004                     # DDPF_FOURCC
DDS_HEADER_FLAGS_TEXTURE = 0x00001007       # DDSD_CAPS | DDSD_HEIGHT | DDSD_WIDTH | DDSD_PIXELFORMAT
DDS_HEADER_FLAGS_MIPMAP = 0x00020000        # DDSD_MIPMAPCOUNT
DDS_HEADER_FLAGS_VOLUME = 0x00800000        # DDSD_DEPTH
DDS_HEADER_FLAGS_PITCH = 0x00000008         # DDSD_PITCH
DDS_SURFACE_FLAGS_TEXTURE = 0x00001000      # DDSCAPS_TEXTURE
DDS_SURFACE_FLAGS_MIPMAP = 0x00400008       # DDSCAPS_COMPLEX | DDSCAPS_MIPMAP
DDS_SURFACE_FLAGS_CUBEMAP = 0x00000008      # DDSCAPS_COMPLEX
DDS_CUBEMAP_POSITIVEX = 0x00000600
DDS_CUBEMAP_NEGATIVEX = 0x00000a00
DDS_CUBEMAP_POSITIVEY = 0x00001200
DDS_CUBEMAP_NEGATIVEY = 0x00002200
DDS_CUBEMAP_POSITIVEZ = 0x00004200
DDS_CUBEMAP_NEGATIVEZ = 0x00008200
DDS_CUBEMAP_ALLFACES = (DDS_CUBEMAP_POSITIVEX | DDS_CUBEMAP_NEGATIVEX | DDS_CUBEMAP_POSITIVEY
                        | DDS_CUBEMAP_NEGATIVEY | DDS_CUBEMAP_POSITIVEZ | DDS_CUBEMAP_NEGATIVEZ)
DDS_FLAGS_VOLUME = 0x00200000               # DDSCAPS2_VOLUME
DDS_DIMENSION_TEXTURE2D = 3
DDS_DIMENSION_TEXTURE3D = 4
DDS_RESOURCE_MISC_TEXTURECUBE = 0x4


def MAKEFOURCC(a, b, c, d):
    return ord(a) | ord(b) << 8 | ord(c) << 16 | ord(d) << 24


DDSPF_DX10 = (32, DDS_FOURCC, MAKEFOURCC("D", "X", "1", "0"), 0, 0, 0, 0, 0)
DXGI_FORMAT = {"rgba32f": 2, "rgba16f": 10, "rg32f": 16, "b10g11r11": 26, "rg16f": 34, "r32f": 41,
               "r16f": 54, "r8": 61, "rgb9e5": 67}
DXGI_FORMAT_R8G8B8A8_UNORM = 28
DXGI_FORMAT_B8G8R8A8_UNORM = 87
DDS_DX10_HEADER_SIZE = 4 + 124 + 20

# struct DDS_HEADER { size, flags, height, width, pitchOrLinearSize, depth, mipMapCount, reserved1[11],
#   DDS_PIXELFORMAT ddspf { size, flags, fourCC, RGBBitCount, R, G, B, A masks }, caps, caps2, caps3,
#   caps4, reserved2 };  struct DDS_HEADER_DXT10 { dxgiFormat, resourceDimension, miscFlag, arraySize,
#   miscFlags2 };  -- all uint32, little-endian, pack(1), after a uint32 magic.
HEADER_FIELDS = (["magic", "size", "flags", "height", "width", "pitchOrLinearSize", "depth", "mipMapCount"]
                 + [f"reserved1_{i}" for i in range(11)]
                 + ["pf_size", "pf_flags", "pf_fourCC", "pf_RGBBitCount", "pf_R", "pf_G", "pf_B", "pf_A"]
                 + ["caps", "caps2", "caps3", "caps4", "reserved2"]
                 + ["dxgiFormat", "resourceDimension", "miscFlag", "arraySize", "miscFlags2"])


def parse_header(data: bytes) -> dict:
    return dict(zip(HEADER_FIELDS, struct.unpack_from(f"<{len(HEADER_FIELDS)}I", data)))


def make_levels(kind, channels, count, size=(8, 16, 4), seed=0):
    """Random float32 levels of a full or partial chain; size = (height, width, depth)."""
    rng = np.random.default_rng(seed)
    h, w, d = size
    levels = []
    for i in range(count):
        hi, wi, di = max(1, h >> i), max(1, w >> i), max(1, d >> i)
        shape = {"2d": (hi, wi), "cube": (6, wi, wi), "3d": (di, hi, wi)}[kind]
        levels.append(rng.uniform(0.0, 4.0, shape + (channels,)).astype(np.float32))
    return levels


def make_texture(kind, fmt, count, size=(8, 16, 4), seed=0):
    if kind == "cube":
        size = (size[1], size[1], 1)
    return Texture(kind, make_levels(kind, FORMATS[fmt].channels, count, size, seed), fmt)


# -- header fields ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind,count", [("2d", 1), ("2d", 5), ("2d", 2), ("cube", 1), ("cube", 5), ("3d", 1), ("3d", 5)])
def test_header_fields_match_directxtex(kind, count):
    tex = make_texture(kind, "rgba16f", count)
    data = dds.encode(tex)
    h = parse_header(data)
    flags = DDS_HEADER_FLAGS_TEXTURE | DDS_HEADER_FLAGS_PITCH
    caps = DDS_SURFACE_FLAGS_TEXTURE
    if count > 1:
        flags |= DDS_HEADER_FLAGS_MIPMAP
        caps |= DDS_SURFACE_FLAGS_MIPMAP
    if kind == "cube":
        caps |= DDS_SURFACE_FLAGS_CUBEMAP
    if kind == "3d":
        flags |= DDS_HEADER_FLAGS_VOLUME
        caps |= DDS_SURFACE_FLAGS_CUBEMAP   # DDSCAPS_COMPLEX
    assert h["magic"] == DDS_MAGIC and h["size"] == 124
    assert h["flags"] == flags
    assert (h["width"], h["height"]) == (tex.width, tex.height)
    assert h["pitchOrLinearSize"] == tex.width * 8   # row bytes of R16G16B16A16_FLOAT
    assert h["depth"] == (tex.depth if kind == "3d" else 1)
    assert h["mipMapCount"] == count
    assert all(h[f"reserved1_{i}"] == 0 for i in range(11)) and h["reserved2"] == 0
    assert tuple(h[k] for k in HEADER_FIELDS[19:27]) == DDSPF_DX10
    assert h["caps"] == caps
    assert h["caps2"] == {"2d": 0, "cube": DDS_CUBEMAP_ALLFACES, "3d": DDS_FLAGS_VOLUME}[kind]
    assert h["caps3"] == h["caps4"] == 0
    assert h["dxgiFormat"] == DXGI_FORMAT["rgba16f"]
    assert h["resourceDimension"] == (DDS_DIMENSION_TEXTURE3D if kind == "3d" else DDS_DIMENSION_TEXTURE2D)
    assert h["miscFlag"] == (DDS_RESOURCE_MISC_TEXTURECUBE if kind == "cube" else 0)
    assert h["arraySize"] == 1 and h["miscFlags2"] == 0
    texels = sum(level.size // tex.channels for level in tex.levels)
    assert len(data) == DDS_DX10_HEADER_SIZE + texels * 8


@pytest.mark.parametrize("fmt", list(DXGI_FORMAT))
def test_dxgi_format_and_pitch_per_format(fmt):
    tex = make_texture("2d", fmt, 1, size=(3, 5, 1))
    h = parse_header(dds.encode(tex))
    bytes_per_texel = {"rgba32f": 16, "rgba16f": 8, "rg32f": 8, "b10g11r11": 4, "rg16f": 4, "r32f": 4,
                       "r16f": 2, "r8": 1, "rgb9e5": 4}[fmt]
    assert h["dxgiFormat"] == DXGI_FORMAT[fmt]
    assert h["pitchOrLinearSize"] == 5 * bytes_per_texel


# -- data layout -----------------------------------------------------------------------------------

def test_cube_data_is_face_major():
    tex = make_texture("cube", "r32f", 4)          # 16, 8, 4, 2
    data = dds.encode(tex)
    texels = np.frombuffer(data, "<f4", offset=DDS_DX10_HEADER_SIZE)
    expected = np.concatenate([level[face].ravel() for face in range(6) for level in tex.levels])
    np.testing.assert_array_equal(texels, expected)
    # The mip-major order would differ: guard that the test data can tell them apart.
    mip_major = np.concatenate([level.ravel() for level in tex.levels])
    assert not np.array_equal(texels, mip_major)


def test_volume_data_is_mip_major_slices_first():
    tex = make_texture("3d", "rgba16f", 5)         # 16x8x4 down to 1x1x1
    data = dds.encode(tex)
    texels = np.frombuffer(data, "<f2", offset=DDS_DX10_HEADER_SIZE)
    offset = 0
    for level in tex.levels:
        d, h, w, c = level.shape
        got = texels[offset:offset + level.size].reshape(d, h, w, c)  # z slowest, x fastest
        np.testing.assert_array_equal(got, level.astype(np.float16))
        offset += level.size
    assert offset == texels.size


def test_2d_mips_follow_level_zero():
    tex = make_texture("2d", "rg32f", 5)
    texels = np.frombuffer(dds.encode(tex), "<f4", offset=DDS_DX10_HEADER_SIZE)
    np.testing.assert_array_equal(texels, np.concatenate([level.ravel() for level in tex.levels]))


# -- OpenImageIO read-back -------------------------------------------------------------------------

def as_bgra8(data: bytes) -> bytes:
    """The same file with dxgiFormat set to B8G8R8A8_UNORM (4 bytes per texel, which OIIO reads).

    Not R8G8B8A8: for that OIIO takes a direct-copy path that reads only slice 0 of a volume.
    """
    patched = bytearray(data)
    struct.pack_into("<I", patched, 128, DXGI_FORMAT_B8G8R8A8_UNORM)
    return bytes(patched)


def oiio_levels(path, expect_levels):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        out = []
        for m in range(expect_levels):
            assert inp.seek_subimage(0, m), f"OIIO cannot seek to mip {m}"
            spec = inp.spec()
            pixels = inp.read_image(format="uint8")
            assert pixels is not None, inp.geterror()
            out.append((spec, np.ascontiguousarray(pixels)))
        assert not inp.seek_subimage(0, expect_levels), "OIIO sees more levels than we wrote"
        return out
    finally:
        inp.close()


def raw(level, fmt):
    """Our texels' 4 bytes as OIIO returns them from B8G8R8A8: (..., 4) uint8 in R, G, B, A order."""
    dtype = "<f4" if fmt == "r32f" else "<f2"
    quads = np.frombuffer(level.astype(dtype).tobytes(), np.uint8).reshape(level.shape[:-1] + (4,))
    return quads[..., [2, 1, 0, 3]]


@pytest.mark.parametrize("fmt", ["r32f", "rg16f"])
def test_oiio_reads_2d_mip_chain(tmp_path, fmt):
    tex = make_texture("2d", fmt, 5, size=(8, 16, 1))
    path = tmp_path / "t.dds"
    path.write_bytes(as_bgra8(dds.encode(tex)))
    for (spec, pixels), level in zip(oiio_levels(path, 5), tex.levels):
        assert (spec.width, spec.height, spec.depth) == (level.shape[1], level.shape[0], 1)
        assert spec.get_string_attribute("textureformat") == "Plain Texture"
        np.testing.assert_array_equal(pixels.reshape(raw(level, fmt).shape), raw(level, fmt))


def test_oiio_reads_every_cube_face(tmp_path):
    tex = make_texture("cube", "r32f", 5)          # 16 .. 1, so face k starts after k whole chains
    path = tmp_path / "c.dds"
    path.write_bytes(as_bgra8(dds.encode(tex)))
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        assert spec.get_string_attribute("textureformat") == "CubeFace Environment"
        assert spec.get_string_attribute("dds:CubeMapSides") == "+x -x +y -y +z -z"
        pixels = inp.read_image(format="uint8")    # OIIO stacks the faces: N x 6N, +X first
    finally:
        inp.close()
    n = tex.width
    assert pixels.shape == (6 * n, n, 4)
    np.testing.assert_array_equal(pixels.reshape(6, n, n, 4), raw(tex.levels[0], "r32f"))
    # OIIO 3.x sizes cube mips > 0 one level too large (its seek loop starts at 1), so only level 0 is
    # compared here; the face-major offsets of the later levels are pinned by test_cube_data_is_face_major.


def test_oiio_reads_volume_mip_chain(tmp_path):
    tex = make_texture("3d", "r32f", 5, size=(8, 16, 4))
    path = tmp_path / "v.dds"
    path.write_bytes(as_bgra8(dds.encode(tex)))
    for (spec, pixels), level in zip(oiio_levels(path, 5), tex.levels):
        d, h, w, _ = level.shape
        assert (spec.width, spec.height, spec.depth) == (w, h, d)
        assert spec.get_string_attribute("textureformat") == "Volume Texture"
        np.testing.assert_array_equal(pixels.reshape(d, h, w, 4), raw(level, "r32f"))


@pytest.mark.parametrize("fmt", ["rgba16f", "rgba32f", "r32f"])
def test_oiio_float_formats_when_it_supports_them(tmp_path, fmt):
    """Unpatched float files: OIIO 3.x refuses them; if a later OIIO reads them, the values must match."""
    tex = make_texture("2d", fmt, 1)
    path = tmp_path / "f.dds"
    dds.write(path, tex)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        message = oiio.geterror()
        assert "Unsupported DXGI format" in message, message
        pytest.skip(f"OpenImageIO {oiio.__version__} cannot read {fmt} DDS: {message}")
    try:
        pixels = inp.read_image(format="float")
    finally:
        inp.close()
    want = tex.levels[0].astype(np.float16).astype(np.float32) if fmt.endswith("16f") else tex.levels[0]
    np.testing.assert_array_equal(pixels.reshape(want.shape), want)


# -- our reader ------------------------------------------------------------------------------------

def stored(level, fmt):
    """What the format keeps of float32 texels (independent of envbake.formats for the plain ones)."""
    if fmt.endswith("16f"):
        return np.clip(level, -65504, 65504).astype(np.float16).astype(np.float32)
    if fmt == "r8":
        return np.round(np.clip(level, 0, 1) * 255) / np.float32(255)
    return level


@pytest.mark.parametrize("fmt", list(DXGI_FORMAT))
@pytest.mark.parametrize("kind", ["2d", "cube", "3d"])
def test_read_round_trip(tmp_path, kind, fmt):
    tex = make_texture(kind, fmt, 3, seed=zlib.crc32(f"{kind}/{fmt}".encode()))
    path = tmp_path / "r.dds"
    dds.encode(tex)
    dds.write(path, tex)
    info = containers.read(path)
    assert info.container == "dds" and info.kind == kind and info.format == fmt
    assert info.extras["dxgi_format"] == DXGI_FORMAT[fmt] and info.extras["mip_count"] == 3
    assert (info.width, info.height) == (tex.width, tex.height)
    assert info.depth == tex.depth and info.faces == tex.faces and info.key_values == {}
    assert len(info.levels) == 3
    for got, level in zip(info.levels, tex.levels):
        assert got.dtype == np.float32 and got.shape == level.shape
        if fmt == "rgb9e5":      # shared exponent: 9-bit mantissas scaled to the largest channel
            assert np.all(np.abs(got - level) <= level.max(axis=-1, keepdims=True) / 256)
        elif fmt == "b10g11r11":  # 5 (blue) or 6 mantissa bits: rounding within 2^-6 relative
            np.testing.assert_allclose(got, level, rtol=2 ** -6, atol=1e-6)
        else:
            np.testing.assert_array_equal(got, stored(level, fmt))
    assert info.texture.kind == kind and info.texture.format == fmt


def test_output_is_deterministic_and_atomic(tmp_path):
    tex = make_texture("cube", "rgba16f", 5)
    a, b = tmp_path / "a.dds", tmp_path / "b.dds"
    dds.write(a, tex)
    dds.write(b, make_texture("cube", "rgba16f", 5))
    assert a.read_bytes() == b.read_bytes() == dds.encode(tex)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.dds", "b.dds"]


def test_containers_write_picks_dds_and_writes_the_sidecar(tmp_path):
    tex = make_texture("cube", "rgba16f", 5)
    path = containers.write(tmp_path / "sky.dds", tex, manifest={"command": "test"})
    assert path.read_bytes() == dds.encode(tex)
    sidecar = containers.sidecar_path(path).read_text()
    assert '"container": "dds"' in sidecar and '"dxgi_format": 10' in sidecar


def test_writer_rejects_a_chain_dds_cannot_describe(tmp_path):
    levels = make_levels("2d", 4, 2, size=(8, 16, 1))
    levels[1] = levels[1][:, :3]                   # 4x3 instead of 4x8
    with pytest.raises(ValueError, match="level 1"):
        dds.write(tmp_path / "bad.dds", Texture("2d", levels, "rgba16f"))
    assert not any(tmp_path.iterdir())


def test_non_power_of_two_chain_round_trips(tmp_path):
    tex = make_texture("2d", "r32f", 3, size=(5, 7, 1))   # 7x5, 3x2, 1x1 (floor, at least 1)
    path = dds.write(tmp_path / "npot.dds", tex)
    got = dds.read(path).levels
    assert [g.shape for g in got] == [(5, 7, 1), (2, 3, 1), (1, 1, 1)]
    for g, level in zip(got, tex.levels):
        np.testing.assert_array_equal(g, level)


# -- broken files ----------------------------------------------------------------------------------

def patched(data: bytes, field: str, value: int) -> bytes:
    out = bytearray(data)
    struct.pack_into("<I", out, 4 * HEADER_FIELDS.index(field), value)
    return bytes(out)


GOOD = dds.encode(make_texture("2d", "rgba16f", 3))
BROKEN = {
    "bad magic": (b"XDS " + GOOD[4:], "bad magic"),
    "header size": (patched(GOOD, "size", 123), "header size"),
    "pixel format size": (patched(GOOD, "pf_size", 24), "header size"),
    "truncated header": (GOOD[:100], "truncated header"),
    "truncated data": (GOOD[:-1], "truncated data"),
    "trailing bytes": (GOOD + b"\0" * 8, "beyond"),
    "width disagrees": (patched(GOOD, "width", 32), "pitch"),
    "height disagrees": (patched(GOOD, "height", 4), "truncated data|beyond"),
    "unknown dxgi": (patched(GOOD, "dxgiFormat", 999), "unknown DXGI format 999"),
    "unsupported dxgi": (patched(GOOD, "dxgiFormat", DXGI_FORMAT_R8G8B8A8_UNORM), "unknown DXGI format 28"),
    "no DX10": (patched(GOOD, "pf_fourCC", MAKEFOURCC("D", "X", "T", "1")), "DX10"),
    "zero width": (patched(patched(GOOD, "width", 0), "pitchOrLinearSize", 0), "zero size"),
    "too many mips": (patched(GOOD, "mipMapCount", 9), "mip levels"),
    "array": (patched(GOOD, "arraySize", 2), "arraySize"),
    "1d": (patched(GOOD, "resourceDimension", 2), "resource dimension"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_files_are_rejected(tmp_path, case):
    data, problem = BROKEN[case]
    path = tmp_path / "broken.dds"
    path.write_bytes(data)
    with pytest.raises(InputError, match=problem) as err:
        dds.read(path)
    message = str(err.value)
    assert message.startswith(f"{path}: invalid DDS: ") and "\n" not in message


def test_good_file_is_accepted(tmp_path):
    """The BROKEN cases start from a file the reader accepts (else they would prove nothing)."""
    path = tmp_path / "good.dds"
    path.write_bytes(GOOD)
    assert dds.read(path).extras["mip_count"] == 3


# -- defects the fuzzers (test_fuzz.py) found, each on a file made by hand, failing before its fix ----

def test_dds_and_ktx1_sizes_beyond_int64_are_rejected(tmp_path):
    """4194304^3 texels is 2^66: np.prod wrapped it to 0, so a bare header passed the size check
    and the reshape crashed."""
    from envbake import dds
    from envbake.errors import InputError

    from .test_ktx2 import GL_FLOAT, GL_RGBA, GL_RGBA32F, ktx1_file, make_texture

    header = bytearray(dds.encode(make_texture("r8", "3d"))[:dds.HEADER_BYTES])
    struct.pack_into("<5I", header, 12, 1 << 22, 1 << 22, 0, 1 << 22, 1)   # height width pitch depth mips
    struct.pack_into("<I", header, 8, struct.unpack_from("<I", header, 8)[0] & ~0x8)  # no pitch flag
    (tmp_path / "huge.dds").write_bytes(bytes(header))
    with pytest.raises(InputError, match="truncated data"):
        dds.read(tmp_path / "huge.dds")
    ktx1 = bytearray(ktx1_file(GL_FLOAT, 4, GL_RGBA, GL_RGBA32F, 4, 4, 1, [[b""]], kv=()))
    struct.pack_into("<3I", ktx1, 36, 1 << 22, 1 << 22, 1 << 20)  # width height depth: 2^64 texels
    (tmp_path / "huge.ktx").write_bytes(bytes(ktx1))
    with pytest.raises(InputError, match="imageSize 0"):
        from envbake import ktx1 as ktx1_container
        ktx1_container.read(tmp_path / "huge.ktx")
