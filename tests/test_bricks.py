"""envbake sdf --sparse (envbake.bricks): the brick volume's files, read back with the KTX2 reader and
the sidecar's numbers alone, against dense bakes of the same grids and exact brute-force distances.

The lookup here is written from the sidecar's GLSL (not envbake.bricks'), with trilinear filtering as
OpenGL's LINEAR filter computes it, so a packing, indirection or encoding mistake shows as a distance
that differs from the dense volume's.
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess

import numpy as np
import pytest

from envbake import bricks, ktx2, sdf
from envbake.options import PREVIEW_DEFAULTS, SdfOptions

from . import meshes
from .conftest import run_cli
from .reference import sdf as sdf_ref

OUTSIDE, INSIDE = 0xFFFFFFFF, 0xFFFFFFFE


@pytest.fixture(scope="module", params=["r8", "r16f"])
def baked(request, tmp_path_factory):
    """scan-with-holes (the bunny's stand-in) at N = 40, 3 mips, band 3: its files, sidecar, the
    files' textures and a dense bake of every mip's grid."""
    fmt = request.param
    folder = tmp_path_factory.mktemp(f"bricks_{fmt}")
    mesh = meshes.load("scan-with-holes")
    options = SdfOptions(resolution=40, format=fmt, sparse=True, band=3.0, mips=3)
    result = sdf.sdf(mesh, folder / "scan.ktx2", options)
    record = json.loads((folder / "scan.ktx2.json").read_text())
    atlas = ktx2.read(folder / record["atlas"]["file"]).levels[0][..., 0]
    codes = [ktx2.read(folder / m["file"]).levels[0][..., 0] for m in record["mips"]]
    dense = []
    for m in record["mips"]:
        grid = sdf.Grid(tuple(m["dims"]), tuple(record["origin"]), m["voxel_size"], tuple(record["bounds_min"]),
                        tuple(record["bounds_max"]))
        dense.append(sdf.bake(mesh, SdfOptions(format="r32f"), grid=grid)[0])
    return dict(fmt=fmt, folder=folder, mesh=mesh, result=result, record=record, atlas=atlas, codes=codes,
                dense=dense)


def decode(b, level, stored):
    m = b["record"]["mips"][level]
    return stored.astype(np.float64) * m["scale"] + m["bias"]


def tolerance(b, level, reference):
    """The encoding's step at `reference`: half an r8 quantisation step, or a half float's rounding."""
    m = b["record"]["mips"][level]
    if b["fmt"] == "r8":
        return 0.5 * m["scale"] / 255 + 1e-6 * m["voxel_size"]
    return np.maximum(np.abs(reference), 2.0 ** -14) * 2.0 ** -11 + 1e-7


def expected(b, level, d):
    """What the file should hold for the dense distances d: r8 clamps to the band."""
    limit = b["record"]["mips"][level]["band_limit"]
    return np.clip(d, -limit, limit) if b["fmt"] == "r8" else d


def atlas_brick(b, code):
    x, y, z = code & 1023, (code >> 10) & 1023, code >> 20
    return b["atlas"][8 * z:8 * z + 8, 8 * y:8 * y + 8, 8 * x:8 * x + 8]


def test_every_brick_sample_equals_the_dense_bake(baked):
    """Every mip: each brick's 8^3 samples are the dense bake's voxels 7b .. 7b + 7 within the
    encoding's step; a brick exists exactly where a sample lies inside the band; an empty cell's
    code is the dense volume's sign there; mip m's voxels are h * 2^m on the same origin."""
    b = baked
    h0 = b["record"]["mips"][0]["voxel_size"]
    seen = set()
    for level, (m, codes, d) in enumerate(zip(b["record"]["mips"], b["codes"], b["dense"])):
        assert m["voxel_size"] == pytest.approx(h0 * 2 ** level, rel=1e-12)
        assert m["band_limit"] == pytest.approx(3.0 * m["voxel_size"])
        bz, by, bx = codes.shape
        assert (7 * bx + 1, 7 * by + 1, 7 * bz + 1) == tuple(m["dims"])
        kept = 0
        for z, y, x in np.ndindex(codes.shape):
            samples = d[7 * z:7 * z + 8, 7 * y:7 * y + 8, 7 * x:7 * x + 8].astype(np.float64)
            code = int(codes[z, y, x])
            near = bool((np.abs(samples) < m["band_limit"]).any())
            assert (code < INSIDE) == near, (level, x, y, z)
            if code >= INSIDE:
                assert (code == INSIDE) == (samples[0, 0, 0] < 0), (level, x, y, z)
                continue
            kept += 1
            assert code not in seen  # every brick its own atlas slot
            seen.add(code)
            index = (code & 1023) + b["record"]["atlas"]["size_bricks"][0] * (
                ((code >> 10) & 1023) + b["record"]["atlas"]["size_bricks"][1] * (code >> 20))
            assert m["first"] <= index < m["first"] + m["count"]
            got = decode(b, level, atlas_brick(b, code))
            want = expected(b, level, samples)
            assert np.all(np.abs(got - want) <= tolerance(b, level, want)), (level, np.max(np.abs(got - want)))
        assert kept == m["count"] > 0


def test_brick_samples_are_the_exact_distances(baked):
    """An independent check of mip 0: 400 brick samples against brute-force point-triangle
    distances and the winding number's sign (the dense bake's own accuracy: float32)."""
    b = baked
    m = b["record"]["mips"][0]
    codes = b["codes"][0]
    cells = np.argwhere(codes < INSIDE)
    rng = np.random.default_rng(5)
    pick = cells[rng.integers(0, len(cells), 400)]
    local = rng.integers(0, 8, (400, 3))
    got = np.array([decode(b, 0, atlas_brick(b, int(codes[tuple(c)])))[tuple(s)] for c, s in zip(pick, local)])
    ijk = 7 * pick[:, ::-1] + local[:, ::-1]  # (z, y, x) cells -> (i, j, k) voxels
    points = np.asarray(b["record"]["origin"]) + (ijk + 0.5) * m["voxel_size"]
    triangles = b["mesh"].vertices[b["mesh"].faces].astype(np.float64)
    exact = sdf_ref.distance(points, triangles) * np.where(sdf_ref.winding_number(points, triangles) > 0.5, -1, 1)
    want = expected(b, 0, exact)
    assert np.all(np.abs(got - want) <= tolerance(b, 0, want) + 1e-5 * m["voxel_size"])


def gpu_lookup(b, level, points):
    """The sidecar's GLSL in numpy: world points -> (code, distance); LINEAR filtering in the atlas."""
    m, rec = b["record"]["mips"][level], b["record"]
    v = (points - np.asarray(rec["origin"])) / m["voxel_size"] - 0.5
    cell = np.clip(np.floor(v / 7.0).astype(np.int64), 0, np.asarray(m["bricks"]) - 1)
    code = b["codes"][level][cell[:, 2], cell[:, 1], cell[:, 0]].astype(np.int64)
    corner = np.stack([code & 1023, (code >> 10) & 1023, code >> 20], axis=1)
    t = corner * 8 + np.clip(v - 7.0 * cell, 0.0, 7.0)  # texel space: uvw * size - 0.5
    stored = trilinear(b["atlas"], t)
    return code, stored * m["scale"] + m["bias"]


def trilinear(volume, t):
    """volume (z, y, x) at texel-space points t (n, 3) (x, y, z), clamped to its edge."""
    i0 = np.floor(t).astype(np.int64)
    f = t - i0
    hi = np.array(volume.shape[::-1]) - 1
    out = np.zeros(len(t))
    for corner in np.ndindex(2, 2, 2):
        c = np.array(corner)
        i = np.clip(i0 + c, 0, hi)
        out += np.prod(np.where(c, f, 1 - f), axis=1) * volume[i[:, 2], i[:, 1], i[:, 0]]
    return out


def test_trilinear_lookups_are_seamless_across_brick_borders(baked):
    """World points in the band (half of them on or next to a plane between two bricks): the lookup
    through indirection and atlas equals trilinear filtering of the dense volume, within the step."""
    b = baked
    rng = np.random.default_rng(11)
    for level, (m, d) in enumerate(zip(b["record"]["mips"], b["dense"])):
        h = m["voxel_size"]
        v = rng.uniform(0, np.asarray(m["dims"]) - 1, (20000, 3))
        border = rng.integers(0, 2, len(v)).astype(bool)
        axis = rng.integers(0, 3, len(v))
        snapped = 7.0 * np.round(v[np.arange(len(v)), axis] / 7.0) + rng.choice([-1e-4, 0.0, 1e-4], len(v))
        v[border, axis[border]] = np.clip(snapped[border], 0, np.asarray(m["dims"])[axis[border]] - 1)
        corners = np.stack([d[np.clip(np.floor(v[:, 2]).astype(int) + dz, 0, d.shape[0] - 1),
                              np.clip(np.floor(v[:, 1]).astype(int) + dy, 0, d.shape[1] - 1),
                              np.clip(np.floor(v[:, 0]).astype(int) + dx, 0, d.shape[2] - 1)]
                            for dz, dy, dx in np.ndindex(2, 2, 2)], axis=1)
        band = (np.abs(corners) < m["band_limit"]).all(axis=1)  # every corner in the band: a brick holds the cell
        points = np.asarray(b["record"]["origin"]) + (v[band] + 0.5) * h
        code, got = gpu_lookup(b, level, points)
        assert np.all(code < INSIDE)
        want = trilinear(expected(b, level, d.astype(np.float64)), v[band])
        spread = np.max(np.abs(corners[band]), axis=1)
        assert np.all(np.abs(got - want) <= tolerance(b, level, spread)), (level, np.max(np.abs(got - want)) / h)
        assert band.sum() > 2000 and (border[band]).sum() > 1000
        # envbake.bricks.sample (the preview's lookup) agrees, at mip 0 where mip 0 has the brick
        if level == 0:
            mine = bricks.sample(bricks.read(b["folder"] / "scan.ktx2"), points)
            assert np.allclose(mine, got, atol=1e-5 * h)


def test_a_wrong_brick_offset_is_caught(baked):
    """The negative control of the lookup test: the atlas read one brick along x off misses."""
    b = baked
    m, d = b["record"]["mips"][0], b["dense"][0]
    codes = b["codes"][0]
    cells = np.argwhere(codes < INSIDE)
    v = 7.0 * cells[:, ::-1] + 3.5
    points = np.asarray(b["record"]["origin"]) + (v + 0.5) * m["voxel_size"]
    shifted = dict(b, codes=[np.where(c < INSIDE, c ^ 1, c) for c in b["codes"]])
    _, got = gpu_lookup(shifted, 0, points)
    want = trilinear(expected(b, 0, d.astype(np.float64)), v)
    assert np.mean(np.abs(got - want) > tolerance(b, 0, want)) > 0.5


def test_files_pass_ktx_validate_and_bake_the_same_bytes(baked, tmp_path):
    """KTX-Software's `ktx validate` (warnings as errors) on the atlas and every indirection; a
    second bake writes the same bytes."""
    b = baked
    files = [b["record"]["atlas"]["file"]] + [m["file"] for m in b["record"]["mips"]]
    again = sdf.sdf(b["mesh"], tmp_path / "scan.ktx2", SdfOptions(resolution=40, format=b["fmt"], sparse=True,
                                                                  band=3.0, mips=3))
    assert sorted(p.name for p in again.paths) == sorted(files + ["scan.ktx2.json"])
    for name in files + ["scan.ktx2.json"]:
        assert (tmp_path / name).read_bytes() == (b["folder"] / name).read_bytes(), name
    ktx = shutil.which("ktx")
    if ktx is None:
        pytest.skip("ktx (KTX-Software's ktx validate) is not installed")
    for name in files:
        proc = subprocess.run([ktx, "validate", "-e", "-f", "json", str(b["folder"] / name)], capture_output=True,
                              text=True)
        report = json.loads(proc.stdout)
        assert proc.returncode == 0 and report["valid"], (name, report["messages"])


def test_cli_sparse_files_and_refusals(tmp_path):
    mesh = meshes.obj_path("bumpy-torus", tmp_path)
    proc = run_cli("sdf", mesh, "--sparse", "--resolution", 24, "--mips", 2, "--format", "r8", "-o",
                   tmp_path / "t.ktx2", check=0)
    names = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("t."))
    assert names == ["t.ktx2", "t.ktx2.json", "t.mip0.ktx2", "t.mip1.ktx2"], proc.stdout
    record = json.loads((tmp_path / "t.ktx2.json").read_text())
    assert record["band_voxels"] == 4.0 and len(record["mips"]) == 2  # UE5's band by default
    for args, problem in ((("--format", "r32f"), "--sparse stores --format r8 or r16f"),
                          (("--band", "0.5"), "--band must be between"), (("--mips", "0"), "--mips must be"),
                          (("--band", "12"), "must exceed twice the padding, which --sparse raises to the band (12)"),
                          (("-o", tmp_path / "x.dds"), "--sparse writes KTX2 files"),
                          (("--sign", "parity"), "--sparse bakes the band alone: --sign winding or none")):
        out = tmp_path / "bad"
        out.mkdir(exist_ok=True)
        proc = run_cli("sdf", mesh, "--sparse", "--resolution", 24, "-o", out / "x.ktx2", *args)
        assert proc.returncode == 2 and problem in proc.stderr, proc.stderr
        assert not any(out.iterdir()) and not (tmp_path / "x.dds").exists()


@pytest.mark.parametrize("fmt", ["r16f", "r8"])
def test_preview_draws_the_dense_volumes_shadows(tmp_path, fmt):
    """envbake preview of a brick volume (looked up through its bricks) against the same mesh's dense
    r16f volume: the same ground, the same hard shadow, and soft shadows within 0.05 of visibility
    (r16f); r8 clamps every mip to its band, so a small k's wide penumbra, which reads distances
    beyond the coarsest band, may differ more, and k >= 8 stays close."""
    import envbake.preview as pv

    mesh = meshes.load("spot")
    sdf.sdf(mesh, tmp_path / "dense.ktx2", SdfOptions(resolution=48, padding=4))  # --sparse's padding: the band
    sdf.sdf(mesh, tmp_path / "bricks.ktx2", SdfOptions(resolution=48, sparse=True, format=fmt))
    options = pv.PreviewOptions(width=320, height=192)
    dense = pv.preview(tmp_path / "dense.ktx2", tmp_path / "dense.png", options)
    sparse = pv.preview(tmp_path / "bricks.ktx2", tmp_path / "bricks.png", options)
    assert sparse.figures["ground_pixels"] == dense.figures["ground_pixels"] > 10000
    for name, layer in dense.layers.items():
        a, b = layer[..., 3], sparse.layers[name][..., 3]
        assert np.array_equal(a >= 0, b >= 0)
        diff = np.abs(a - b)[a >= 0]
        close = fmt == "r16f" or name != "k2"
        assert diff.max() <= (0.1 if fmt == "r16f" else 0.2 if close else 0.5), (name, diff.max())
        assert np.mean(diff > 0.05) <= (1e-3 if close else 5e-2), (name, np.mean(diff > 0.05))
        assert diff.mean() <= (1e-3 if close else 1e-2), (name, diff.mean())
    assert sparse.figures["panels"]["hard"] == dense.figures["panels"]["hard"]
    pixels = np.abs(sparse.image.astype(int) - dense.image.astype(int)).max(axis=-1)
    assert np.mean(pixels > 8) <= (1e-3 if fmt == "r16f" else 2e-2)


def test_build_manifest_bakes_a_brick_volume(tmp_path):
    """`envbake build` takes sparse, band and mips like every SdfOptions field: the same files, byte
    for byte, as the command line writes; a second build has nothing to do."""
    import hashlib

    (tmp_path / "m").mkdir()
    meshes.obj_path("bumpy-torus", tmp_path / "m")
    (tmp_path / "envbake.toml").write_text('[[bake]]\nkind = "sdf"\ninputs = "m/*.obj"\noutput = "out/{stem}.ktx2"\n'
                                           'resolution = 24\nsparse = true\nband = 3\nmips = 2\nformat = "r8"\n')
    proc = run_cli("build", "--json", cwd=tmp_path, check=0)
    doc = json.loads(proc.stdout)
    assert doc["jobs"][0]["outputs"] == ["out/bumpy-torus.ktx2", "out/bumpy-torus.ktx2.json",
                                         "out/bumpy-torus.mip0.ktx2", "out/bumpy-torus.mip1.ktx2"]
    run_cli("sdf", "m/bumpy-torus.obj", "--sparse", "--resolution", 24, "--band", 3, "--mips", 2, "--format", "r8",
            "-o", "ref/bumpy-torus.ktx2", "-q", cwd=tmp_path, check=0)
    digest = lambda folder: {p.name: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
                             for p in sorted((tmp_path / folder).iterdir())}
    assert digest("out") == digest("ref") and len(digest("out")) == 4
    doc = json.loads(run_cli("build", "--json", cwd=tmp_path, check=0).stdout)
    assert [j["status"] for j in doc["jobs"]] == ["skipped"]


# --- WebGL2: the files where a shader reads them ---------------------------------------------------

def _webgl_run(tmp_path, fmt, corrupt=False):
    """Spot as a brick volume and as a dense r16f volume (N = 40); the page's distances at points
    (in the band, and anywhere in the grid) and its shadow pictures (k = 4) from both."""
    from envbake.preview.sdf import camera, object_placement

    from .web.browser import WEB, decode_f32, run_page

    mesh = meshes.load("spot")
    dense = sdf.sdf(mesh, tmp_path / "dense.ktx2", SdfOptions(resolution=40, padding=4))  # --sparse's padding
    sdf.sdf(mesh, tmp_path / "b.ktx2", SdfOptions(resolution=40, sparse=True, format=fmt))
    record = json.loads((tmp_path / "b.ktx2.json").read_text())
    volume, grid = dense.volume, dense.grid
    h = grid.voxel_size
    lo = np.asarray(grid.origin)
    hi = lo + np.asarray(grid.dims) * h
    ground, centre, radius = object_placement(volume, lo, h)
    width, height = 96, 64
    eye, (right, up, fwd), tan_half = camera(centre, radius, ground, width / height)
    rng = np.random.default_rng(2)
    v = rng.uniform(0, np.asarray(grid.dims) - 1, (6000, 3))
    corners = np.stack([volume[np.floor(v[:, 2]).astype(int) + dz, np.floor(v[:, 1]).astype(int) + dy,
                               np.floor(v[:, 0]).astype(int) + dx] for dz, dy, dx in np.ndindex(2, 2, 2)], axis=1)
    band = (np.abs(corners) < 0.9 * record["mips"][0]["band_limit"]).all(axis=1)
    points = lo + (v + 0.5) * h
    files = {"/b.ktx2": tmp_path / "b.ktx2", "/dense.ktx2": dense.path}
    files.update({f"/{m['file']}": tmp_path / m["file"] for m in record["mips"]})
    scene = dict(eye=list(eye), right=list(right), up=list(up), fwd=list(fwd), tan_half=tan_half, ground=ground,
                 light=list(PREVIEW_DEFAULTS.light), k=4.0, lo=list(lo), hi=list(hi), width=width, height=height)
    page_params = dict(atlas="/b.ktx2", mips=[dict(m, file="/" + m["file"]) for m in record["mips"]],
                       origin=record["origin"], glsl=record["glsl"], glsl_distance=record["glsl_distance"],
                       r8=fmt == "r8", dense="/dense.ktx2", voxel_size=h, corrupt=corrupt, scene=scene,
                       points=base64.b64encode(np.column_stack([points, np.zeros(len(points))]).astype("<f4")
                                               .tobytes()).decode())
    files["/params.json"] = json.dumps(page_params).encode()
    got = run_page(WEB / "bricks.html", files)
    values = decode_f32(got["values"]).reshape(-1, 4)
    pictures = [decode_f32(got[k]).reshape(height, width, 4) for k in ("bricks", "dense")]
    return dict(record=record, volume=volume, v=v, band=band, points=points, values=values, pictures=pictures,
                bricks=bricks.read(tmp_path / "b.ktx2"), h=h)


@pytest.mark.browser
@pytest.mark.parametrize("fmt", ["r8", "r16f"])
def test_webgl_sphere_tracer_reads_the_bricks_through_the_sidecars_glsl(tmp_path, fmt):
    """Headless Chromium: the atlas (R8 / R16F, LINEAR) and the indirections (R32UI) uploaded as
    TEXTURE_3D, looked up with the sidecar's GLSL. In the band its distances are trilinear filtering
    of the dense bake within the encoding's step (and 1/256 of the corners' spread: a GPU's filter
    weights); everywhere they are envbake.bricks.sample's; its soft-shadow picture is the dense
    volume's. With every brick offset by one along x (the negative control) both break."""
    from .web.browser import require_browser

    require_browser()
    r = _webgl_run(tmp_path, fmt)
    m = r["record"]["mips"][0]
    step = 0.5 * m["scale"] / 255 if fmt == "r8" else 0.0
    limit = m["band_limit"]
    want = trilinear(np.clip(r["volume"], -limit, limit).astype(np.float64) if fmt == "r8" else r["volume"], r["v"])
    corners_spread = 2 * limit
    bar = step + 2.0 ** -10 * np.abs(want) + corners_spread / 256 + 1e-6
    got = r["values"][:, 0]
    assert r["band"].sum() > 500
    assert np.all(np.abs(got - want)[r["band"]] <= bar[r["band"]]), np.max(np.abs(got - want)[r["band"]]) / r["h"]
    mine = bricks.sample(r["bricks"], r["points"])
    assert np.mean(np.abs(got - mine) <= 2 * step + 1e-3 * r["h"] + corners_spread / 256) > 0.99
    bricks_vis, dense_vis = (p[..., 0] for p in r["pictures"])
    ground = (bricks_vis >= 0) & (dense_vis >= 0)
    assert ground.sum() > 0.3 * bricks_vis.size and np.mean((bricks_vis >= 0) != (dense_vis >= 0)) < 0.01
    diff = np.abs(bricks_vis - dense_vis)[ground]
    assert np.mean(diff) < 0.01 and np.mean(diff > 0.1) < 0.01, (np.mean(diff), np.mean(diff > 0.1))
    assert np.mean(dense_vis[ground] < 0.95) > 0.02  # the picture has a shadow to compare

    bad = _webgl_run(tmp_path / "bad" if (tmp_path / "bad").mkdir() is None else tmp_path, fmt, corrupt=True)
    off = np.abs(bad["values"][:, 0] - want)[bad["band"]] > bar[bad["band"]]
    assert np.mean(off) > 0.3
    bad_vis, bad_dense = (p[..., 0] for p in bad["pictures"])
    assert np.array_equal(bad_dense, dense_vis)
    assert np.mean(np.abs(bad_vis - dense_vis) > 0.1) > 0.01


def test_readme_states_the_sidecars_glsl():
    """The README's shader code is the sidecar's, character for character."""
    from .conftest import ROOT

    text = (ROOT / "README.md").read_text()
    assert bricks.GLSL in text and bricks.GLSL_DISTANCE in text


def test_a_failed_write_takes_back_every_file_of_the_volume(tmp_path):
    """The indirections are in place when the atlas passes a 100 kB file-size limit: one line
    naming the atlas, and nothing of the volume left."""
    from .test_limits import _one_error_line, _run_limited

    mesh = meshes.obj_path("bumpy-torus", tmp_path)
    (tmp_path / "out").mkdir()
    proc = _run_limited(100_000, "sdf", mesh, "--sparse", "--resolution", 40, "-o", tmp_path / "out" / "t.ktx2",
                        cwd=tmp_path)
    _one_error_line(proc, f"{tmp_path / 'out' / 't.ktx2'}: cannot write: File too large")
    assert list((tmp_path / "out").iterdir()) == []


def test_r32ui_texels_round_trip_exactly(tmp_path):
    """Indirection codes are integers beyond float32's 24 bits: stored and read back as uint32."""
    from envbake import formats
    from envbake.texture import Texture

    codes = np.array([0, 1, 1023 | 1023 << 10 | 1023 << 20, (1 << 24) + 1, INSIDE, OUTSIDE], np.uint32)
    data = bytes(formats.encode("r32ui", codes[:, None]))
    assert data == codes.astype("<u4").tobytes()
    assert np.array_equal(formats.decode("r32ui", data, (6, 1))[:, 0], codes)
    with pytest.raises(ValueError, match="unsigned integers"):
        formats.encode("r32ui", codes[:, None].astype(np.float32))
    texture = Texture("3d", [codes.reshape(1, 2, 3, 1)], "r32ui")
    back = ktx2.read(ktx2.write(tmp_path / "c.ktx2", texture))
    assert back.format == "r32ui" and back.levels[0].dtype == np.uint32
    assert np.array_equal(back.levels[0], texture.levels[0])


def test_r16f_beyond_half_floats_range_stores_a_power_of_two_scale(tmp_path):
    """A mesh a millionth of a unit across: voxels below half's smallest normal (2^-14), so r16f
    stores multiples of a power of two near the voxel size, and the samples still decode to the
    dense bake's within half a float's rounding of that unit."""
    from envbake.mesh import from_arrays

    vertices, faces = meshes.arrays("bumpy-torus")
    mesh = from_arrays(vertices * 1e-6, faces)
    result = sdf.sdf(mesh, tmp_path / "tiny.ktx2", SdfOptions(resolution=24, sparse=True, mips=2))
    volume = bricks.read(tmp_path / "tiny.ktx2")
    for mip in volume.mips:
        assert mip.scale == 2.0 ** np.floor(np.log2(mip.grid.voxel_size)) and mip.bias == 0.0
        d, _ = sdf.bake(mesh, SdfOptions(format="r32f"), grid=replace_grid(mip.grid, result))
        cells = np.argwhere(mip.codes < INSIDE)
        for z, y, x in cells[:20]:
            code = int(mip.codes[z, y, x])
            cx, cy, cz = code & 1023, (code >> 10) & 1023, code >> 20
            got = volume.atlas[8 * cz:8 * cz + 8, 8 * cy:8 * cy + 8, 8 * cx:8 * cx + 8].astype(np.float64) * mip.scale
            want = d[7 * z:7 * z + 8, 7 * y:7 * y + 8, 7 * x:7 * x + 8]
            assert np.all(np.abs(got - want) <= np.abs(want) * 2.0 ** -11 + mip.scale * 2.0 ** -24)


def replace_grid(grid, result):
    """A mip's grid with the bake's bounds (the kernels' frame is centred on them)."""
    import dataclasses

    return dataclasses.replace(grid, bounds_min=result.grid.bounds_min, bounds_max=result.grid.bounds_max)


def test_the_padding_is_raised_to_the_band(tmp_path):
    """As for a .vdb: the grid reaches at least the band beyond the mesh's bounds (here 6 voxels)."""
    result = sdf.sdf(meshes.load("spot"), tmp_path / "s.ktx2", SdfOptions(resolution=40, sparse=True, band=5.5))
    want = sdf.grid_for(meshes.load("spot"), SdfOptions(resolution=40, padding=6))
    assert result.manifest["dims"] == list(want.dims) and result.grid.voxel_size == want.voxel_size
    assert tuple(result.bricks.origin) == want.origin
