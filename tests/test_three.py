"""envbake's cube map in three.js (r187), rendered in headless Chromium (tests/web/browser.py).

three's KTX2Loader (examples/jsm/loaders/KTX2Loader.js, createRawTexture) returns a 2D DataTexture
for every uncompressed vkFormat (RGBA, RGB, RG and Red formats: UNCOMPRESSED_FORMATS), faceCount 6
or not; only block-compressed files become a CompressedCubeTexture. envbake writes no
block-compressed format, so no envbake file becomes a cube texture through three's loader alone.
The closest three path: the loader's levels (three parsed them, and inflated zstd) repacked into a
CompressedCubeTexture face by face, as the loader does itself for compressed cube files. three's
renderer then samples cube textures that are not render targets at (-x, y, z)
(src/renderers/webgl/WebGLBackground.js: backgroundRotation premultiplied by diag(-1, 1, 1) when
isRenderTargetTexture is false), so envbake's cube shows mirrored unless that flag is set.
"""

from __future__ import annotations

import dataclasses
import json
import struct

import numpy as np
import pytest

from envbake import cube, cubemap, hdri, presets
from envbake.options import CubemapOptions
from tests.web.browser import WEB, decode_f32, require_browser, run_page

from .conftest import HDRI_DIR, run_cli
from .reference import cube as ref
from .test_cubemap import write_image

SIZE = 128  # view pixels; the cube is 128² too, so the sampler reads about level 0


@pytest.fixture(scope="module")
def sunset():
    return hdri.read_hdri(HDRI_DIR / "sunset.exr")


def render(path, render_target: bool) -> dict:
    return run_page(WEB / "three.html", {"/sky.ktx2": path, "/params.json": json.dumps(
        {"ktx": "/sky.ktx2", "size": SIZE, "renderTarget": render_target}).encode()})


def view_directions(matrix_world) -> np.ndarray:
    """World direction through each pixel centre of a 90° square view (rows bottom first, as
    readRenderTargetPixels gives them)."""
    m = np.asarray(matrix_world, np.float64).reshape(4, 4).T  # three stores column-major
    c = (np.arange(SIZE) + 0.5) / SIZE * 2 - 1
    y, x = np.meshgrid(c, c, indexing="ij")
    d = np.stack([x, y, -np.ones_like(x)], -1) @ m[:3, :3].T  # tan(45°) = 1; the camera looks down -z
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def frame_errors(env, report, mirror_x: bool = False) -> list[float]:
    """Median relative luminance error of each view against the equirect at the pixel's direction
    (at (-x, y, z) with mirror_x)."""
    out = []
    floor = 0.01 * np.median(ref.luminance(env.equirect[..., :3]))
    for view in report["views"]:
        d = view_directions(view["matrixWorld"])
        if mirror_x:
            d = d * np.array([-1.0, 1.0, 1.0])
        u, v = cube.direction_to_equirect(d)
        expect = cube.sample_equirect_bilinear(env.equirect[..., :3], u, v)
        got = decode_f32(view["pixels"]).reshape(SIZE, SIZE, 4)[..., :3]
        out.append(float(np.median(ref.relative_luminance_error(got, expect, floor))))
    return out


@pytest.mark.browser
@pytest.mark.parametrize("fmt,zstd", [("rgba16f", None), ("rgba16f", 5), ("rgba32f", None)])
def test_three_background_shows_the_hdri(tmp_path, sunset, fmt, zstd):
    """The loader gives a 2D DataTexture (what three does today); repacked as a cube with
    isRenderTargetTexture = true, the views along ±X, ±Y, ±Z show the equirect (median ≤ 2 % per
    view); as a plain cube texture three mirrors it in x, and the same views fail."""
    require_browser()
    path = tmp_path / "sky.ktx2"
    cubemap.cubemap(sunset, path, CubemapOptions(face_size=SIZE, format=fmt, zstd=zstd))
    right = render(path, True)
    assert right["revision"] == "187"
    assert right["loaderResult"] == "DataTexture" and not right["isCubeTexture"]
    assert right["levels"] == 8 and right["width"] == SIZE
    errors = frame_errors(sunset, right)
    assert max(errors) <= 0.02, errors

    mirrored = render(path, False)
    errors = frame_errors(sunset, mirrored)
    assert min(errors) > 0.02, errors  # every view is off
    assert max(frame_errors(sunset, mirrored, mirror_x=True)) <= 0.02


# -- envbake cubemap --preset three: six Radiance faces through three's HDRCubeTextureLoader ---------

SPHERE_FOV = 45.0  # degrees, vertical: the mirror sphere (radius 1, seen from 3) fills most of the view


def render_hdr(folder, sphere: bool = False) -> dict:
    """three's HDRCubeTextureLoader reads the six faces in `folder` as scene.background, or with
    `sphere` as scene.environment of a mirror sphere (tests/web/three_hdr.html)."""
    faces = list(presets.THREE.files("sky").values())
    files = {f"/sky/{name}": folder / name for name in faces}
    files["/params.json"] = json.dumps({"path": "/sky/", "faces": faces, "size": SIZE, "sphere": sphere,
                                        "fov": SPHERE_FOV}).encode()
    return run_page(WEB / "three_hdr.html", files)


def mirror_sphere_error(env, report) -> float:
    """Median relative luminance error of the mirror sphere's inner pixels (n·v > 0.5, where a
    pixel's reflections span little of the sky) against the equirect at each pixel's reflected ray,
    traced here: camera at (0, 0, 3), unit sphere at the origin."""
    view = report["sphere"]
    m = np.asarray(view["matrixWorld"], np.float64).reshape(4, 4).T
    c = (np.arange(SIZE) + 0.5) / SIZE * 2 - 1
    y, x = np.meshgrid(c, c, indexing="ij")
    tan = np.tan(np.radians(SPHERE_FOV / 2))
    d = np.stack([x * tan, y * tan, -np.ones_like(x)], -1) @ m[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    eye = m[:3, 3]
    b = d @ eye
    disc = b * b - (eye @ eye - 1.0)
    hit = disc > 0
    point = eye + d * (-b - np.sqrt(np.where(hit, disc, 0.0)))[..., None]
    cos = -np.sum(point * d, -1)  # the normal is the point
    inner = hit & (cos > 0.5)
    r = d + 2 * cos[..., None] * point
    u, v = cube.direction_to_equirect(r[inner])
    expect = cube.sample_equirect_bilinear(env.equirect[..., :3], u, v)
    got = decode_f32(view["pixels"]).reshape(SIZE, SIZE, 4)[..., :3][inner]
    floor = 0.01 * np.median(ref.luminance(env.equirect[..., :3]))
    return float(np.median(ref.relative_luminance_error(got, expect, floor)))


# Negative controls of a three preset: its frame replaced by envbake's default frame (and that turned
# half a turn about y): every view is off, and so is the mirror sphere.
WRONG_FRAMES = {"default": ((1, 0, 0), (0, 1, 0), (0, 0, 1)), "turned": ((-1, 0, 0), (0, 1, 0), (0, 0, -1))}


def assert_wrong_frames_fail(sunset, monkeypatch, preset, render) -> None:
    """render(name) bakes `preset` (its frame swapped for WRONG_FRAMES[name]) and returns the page's report;
    the mirror sphere is checked on "default"."""
    for name, frame in WRONG_FRAMES.items():
        monkeypatch.setitem(presets.CUBEMAP_PRESETS, preset.name, dataclasses.replace(preset, frame=frame))
        report = render(name)
        errors = frame_errors(sunset, report)
        assert min(errors) > 0.02, (name, errors)  # every view is off
        if name == "default":
            assert mirror_sphere_error(sunset, report) > 0.1


@pytest.mark.browser
def test_three_preset_shows_the_hdri_through_threes_hdr_cube_loader(tmp_path, sunset, monkeypatch):
    """--preset three's faces, loaded by three's own HDRCubeTextureLoader: as scene.background the
    views along ±X, ±Y, ±Z show the equirect (median ≤ 2 % per view), and as scene.environment (three
    prefilters it) a mirror sphere reflects it (median ≤ 3 %, measured 1.8 %: PMREM's cube-UV
    resampling and three's roughness floor of 0.045). The same faces written in envbake's default
    frame fail in every view and on the sphere, and turned 180° about +Y in every view."""
    require_browser()
    result = cubemap.cubemap(sunset, tmp_path / "sky", CubemapOptions(face_size=SIZE, preset="three"))
    assert sorted(p.name for p in (tmp_path / "sky").iterdir()) == sorted(presets.THREE.files("").values())
    assert result.manifest["files"]["px"] == str(tmp_path / "sky" / "px.hdr")
    report = render_hdr(tmp_path / "sky", sphere=True)
    assert report["revision"] == "187"
    assert report["loaderResult"] == "CubeTexture" and report["isCubeTexture"]
    assert report["isRenderTargetTexture"] is False and report["mipmaps"] == 0  # three flips x; takes no mips
    assert report["faceSizes"] == [[SIZE, SIZE]] * 6
    errors = frame_errors(sunset, report)
    assert max(errors) <= 0.02, errors
    assert mirror_sphere_error(sunset, report) <= 0.03

    def render(name):
        cubemap.cubemap(sunset, tmp_path / name, CubemapOptions(face_size=SIZE, preset="three"))
        return render_hdr(tmp_path / name, sphere=name == "default")
    assert_wrong_frames_fail(sunset, monkeypatch, presets.THREE, render)


# The OpenGL cube map table (major axis, then sc, tc with s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2): the
# direction through face f at (s, t) in [-1, 1]², t = -1 on row 0, the row three uploads first (CubeTexture
# has flipY false and HDRLoader reads "-Y N +X N" files top row first).
GL_FACES = (lambda s, t: (1, -t, -s), lambda s, t: (-1, -t, s), lambda s, t: (s, 1, t),
            lambda s, t: (s, -1, -t), lambda s, t: (s, -t, 1), lambda s, t: (-s, -t, -1))


def gl_face_errors(sunset, face, s, t, got, floor) -> list[float]:
    """Median relative luminance errors of `got`, face `face` at (s, t), against the equirect seen in
    three's frame (x mirrored) and, the control, in envbake's own."""
    gl = np.stack(np.broadcast_arrays(*GL_FACES[face](s, t)), -1).astype(np.float64)
    gl /= np.linalg.norm(gl, axis=-1, keepdims=True)
    errors = []
    for world in (gl * [-1.0, 1.0, 1.0], gl):
        u, v = cube.direction_to_equirect(world)
        expect = cube.sample_equirect_bilinear(sunset.equirect[..., :3], u, v)
        errors.append(float(np.median(ref.relative_luminance_error(got, expect, floor))))
    return errors


def test_three_preset_faces_read_back_in_threes_frame(tmp_path, sunset):
    """Without a browser: OpenImageIO reads the six files back as Radiance "-Y N +X N" images, and
    the texel three samples for view direction d (at (-d.x, d.y, d.z), its flip for cube textures
    that are not render targets) shows the equirect at d (median ≤ 2 % per face); read at d itself
    (envbake's default frame) every face is off."""
    import OpenImageIO as oiio

    n = SIZE  # texels of about the source pixel: a point sample of the equirect stands for the texel
    cubemap.cubemap(sunset, tmp_path / "sky", CubemapOptions(face_size=n, preset="three"))
    floor = 0.01 * np.median(ref.luminance(sunset.equirect[..., :3]))
    c = (np.arange(n) + 0.5) / n * 2 - 1
    s, t = np.meshgrid(c, c)
    for face, name in enumerate(presets.THREE.files("sky").values()):
        path = tmp_path / "sky" / name
        assert path.read_bytes().split(b"\n")[3] == f"-Y {n} +X {n}".encode()  # what HDRLoader's regex takes
        image = oiio.ImageInput.open(str(path))
        assert image.format_name() == "hdr"
        got = image.read_image(oiio.FLOAT)
        image.close()
        errors = gl_face_errors(sunset, face, s, t, got, floor)
        assert errors[0] <= 0.02 < errors[1], (name, errors)


def test_three_preset_writes_the_same_bytes_and_nothing_on_failure(tmp_path, sunset, monkeypatch):
    """Same input and options: the same six files, byte for byte. A failure on the fourth face leaves
    the folder as it was (an old face untouched, no new or temporary file)."""
    options = CubemapOptions(face_size=16, preset="three")
    first, second = tmp_path / "a", tmp_path / "b"
    cubemap.cubemap(sunset, first, options)
    cubemap.cubemap(sunset, second, options)
    for name in presets.THREE.files("").values():
        assert (first / name).read_bytes() == (second / name).read_bytes(), name

    old = (first / "px.hdr").read_bytes()
    (first / "nx.hdr").unlink()
    real, calls = cubemap.write_hdr, []

    def failing(target, tmp, rgb):
        calls.append(target)
        if len(calls) == 4:
            raise OSError("disk full")
        real(target, tmp, rgb)

    monkeypatch.setattr(cubemap, "write_hdr", failing)
    with pytest.raises(OSError):
        cubemap.cubemap(sunset, first, CubemapOptions(face_size=32, preset="three"))
    assert len(calls) == 4
    assert (first / "px.hdr").read_bytes() == old
    assert sorted(p.name for p in first.iterdir()) == sorted({"px.hdr", "py.hdr", "ny.hdr", "pz.hdr", "nz.hdr"})


@pytest.mark.parametrize("case", ["ktx2", "hdr", "file", "format", "no-mips", "zstd", "input"])
def test_three_preset_usage_errors(tmp_path, case):
    """A file name with an extension (three's faces go in a folder), an existing file, an option the
    preset decides, or the input among the faces: exit 2, one line, nothing written."""
    source = tmp_path / "in" / "px.hdr"
    source.parent.mkdir()
    (tmp_path / "f").write_bytes(b"keep")
    write_image(source, np.ones((16, 32, 3), np.float32))  # a Radiance equirect
    before = sorted(tmp_path.rglob("*"))
    output = {"ktx2": tmp_path / "sky.ktx2", "hdr": tmp_path / "sky.hdr", "file": tmp_path / "f",
              "input": source.parent}.get(case, tmp_path / "sky")
    extra = {"format": ["--format", "rgba32f"], "no-mips": ["--no-mips"], "zstd": ["--zstd", "3"]}.get(case, [])
    proc = run_cli("cubemap", source, "--preset", "three", "-o", output, *extra, check=2)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("envbake: error: "), proc.stderr
    assert ("--" + case if case in ("format", "no-mips", "zstd") else str(output)) in lines[0]
    assert sorted(tmp_path.rglob("*")) == before
    assert (tmp_path / "f").read_bytes() == b"keep"


def test_cubemap_preset_names_its_choices(tmp_path, sunset):
    """The Python API refuses an unknown cubemap preset (prefilter's filament is not one) by name."""
    from envbake.errors import OptionError

    with pytest.raises(OptionError, match="--preset must be one of three, three-bc6h, not 'filament'"):
        cubemap.cubemap(sunset, tmp_path / "sky", CubemapOptions(preset="filament"))
    assert not (tmp_path / "sky").exists()


# -- envbake cubemap --preset three-bc6h: one BC6H DDS cube through three's DDSLoader ----------------

def render_dds(path, sphere: bool = False) -> dict:
    """three's DDSLoader reads the file; its six face records become a CompressedCubeTexture, shown as
    scene.background, or with `sphere` also as scene.environment of a mirror sphere (tests/web/three_dds.html)."""
    return run_page(WEB / "three_dds.html", {"/sky.dds": path, "/params.json": json.dumps(
        {"dds": "/sky.dds", "size": SIZE, "sphere": sphere, "fov": SPHERE_FOV}).encode()})


@pytest.mark.browser
def test_three_bc6h_preset_shows_the_hdri_through_threes_dds_loader(tmp_path, sunset, monkeypatch):
    """--preset three-bc6h's one file, read by three's own DDSLoader: BPTC unsigned float, six faces with
    the whole chain (128² ... 1², 16-byte blocks below 4²), their records taken as they are into a
    CompressedCubeTexture (not a render target: three flips x). As scene.background the views along ±X,
    ±Y, ±Z show the equirect (median ≤ 2 % per view, the `three` preset's bar: BC6H's error is inside
    it) and as scene.environment a mirror sphere reflects it (median ≤ 3 %). The same file written in
    envbake's default frame fails in every view and on the sphere, and turned 180° about +Y in every view."""
    require_browser()
    result = cubemap.cubemap(sunset, tmp_path / "sky.dds", CubemapOptions(face_size=SIZE, preset="three-bc6h"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sky.dds"]  # no sidecar: the loader reads the file alone
    assert result.manifest["files"] == {"cube": str(tmp_path / "sky.dds")} and result.manifest["format"] == "bc6h"
    report = render_dds(tmp_path / "sky.dds", sphere=True)
    assert report["revision"] == "187" and report["bptcUnsigned"]
    assert report["loaderResult"] == "CompressedTexture" and not report["loaderIsCube"]
    chain = [[SIZE >> i, SIZE >> i, 16 * max(1, (SIZE >> i) // 4) ** 2] for i in range(8)]
    assert report["faces"] == [chain] * 6
    assert report["isCubeTexture"] and report["sameImages"] and report["isRenderTargetTexture"] is False
    assert report["mipmapFilter"]  # the loader keeps trilinear filtering when the file has mips
    errors = frame_errors(sunset, report)
    assert max(errors) <= 0.02, errors
    assert mirror_sphere_error(sunset, report) <= 0.03

    def render(name):
        cubemap.cubemap(sunset, tmp_path / f"{name}.dds", CubemapOptions(face_size=SIZE, preset="three-bc6h"))
        return render_dds(tmp_path / f"{name}.dds", sphere=name == "default")
    assert_wrong_frames_fail(sunset, monkeypatch, presets.THREE_BC6H, render)


def test_three_bc6h_preset_file_reads_back_in_threes_frame(tmp_path, sunset):
    """Without a browser: the file is a DX10 DDS cube (BC6H_UF16, all six faces, 128² down to 1²: 8 levels,
    148 header bytes and nothing after the blocks), OpenImageIO decodes it, and at level 0 the texel three
    samples for view direction d (at (-d.x, d.y, d.z)) shows the equirect at d (median ≤ 2 % per face);
    read at d itself every face is off. The same options write the same bytes."""
    import OpenImageIO as oiio

    n = SIZE
    path = tmp_path / "sky.dds"
    cubemap.cubemap(sunset, path, CubemapOptions(face_size=n, preset="three-bc6h"))
    data = path.read_bytes()
    assert data[:4] == b"DDS " and data[84:88] == b"DX10"
    assert struct.unpack_from("<I", data, 28)[0] == 8 and struct.unpack_from("<I", data, 112)[0] & 0xFE00 == 0xFE00
    assert struct.unpack_from("<2I", data, 128) == (95, 3)  # DXGI_FORMAT_BC6H_UF16, TEXTURE2D (+ TEXTURECUBE)
    assert len(data) == 148 + 6 * sum(16 * max(1, (n >> i) // 4) ** 2 for i in range(8))
    image = oiio.ImageInput.open(str(path))
    spec = image.spec()
    assert spec.get_string_attribute("compression") == "BC6HU" and spec.get_int_attribute("oiio:miplevels") == 8
    got = image.read_image(oiio.FLOAT)[..., :3].reshape(6, n, n, 3)
    image.close()
    floor = 0.01 * np.median(ref.luminance(sunset.equirect[..., :3]))
    c = (np.arange(n) + 0.5) / n * 2 - 1
    s, t = np.meshgrid(c, c)
    for face in range(6):
        errors = gl_face_errors(sunset, face, s, t, got[face], floor)
        assert errors[0] <= 0.02 < errors[1], (face, errors)
    cubemap.cubemap(sunset, tmp_path / "again.dds", CubemapOptions(face_size=n, preset="three-bc6h"))
    assert (tmp_path / "again.dds").read_bytes() == data


@pytest.mark.parametrize("case", ["ktx2", "folder", "format", "no-mips", "zstd", "container"])
def test_three_bc6h_preset_usage_errors(tmp_path, case):
    """An output that is not a .dds file (another extension, an existing folder) or an option the preset
    decides: exit 2, one line, nothing written."""
    source = tmp_path / "in.hdr"
    write_image(source, np.ones((16, 32, 3), np.float32))
    (tmp_path / "dir").mkdir()
    before = sorted(tmp_path.rglob("*"))
    output = {"ktx2": tmp_path / "sky.ktx2", "folder": tmp_path / "dir"}.get(case, tmp_path / "sky.dds")
    extra = {"format": ["--format", "rgba16f"], "no-mips": ["--no-mips"], "zstd": ["--zstd", "3"],
             "container": ["--container", "dds"]}.get(case, [])
    proc = run_cli("cubemap", source, "--preset", "three-bc6h", "-o", output, *extra, check=2)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("envbake: error: "), proc.stderr
    assert (f"--{case}" if extra else str(output)) in lines[0]
    assert sorted(tmp_path.rglob("*")) == before
