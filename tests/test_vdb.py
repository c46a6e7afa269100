"""OpenVDB output (envbake.vdb) judged by the real OpenVDB: Debian's python3-openvdb (pyopenvdb, for
the system /usr/bin/python3, run in a subprocess by tests/openvdb_probe.py) and vdb_print
(libopenvdb-tools). Every active voxel's value against envbake's dense bake of the same grid, the
active set against |d| < band, the sign of every inactive voxel and tile, the transform against
envbake's voxel centres; the reader behind `envbake info` against OpenVDB's own counts, on
OpenVDB's own files too."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from envbake import band as bands, vdb, vdb_read
from envbake.sdf import Grid, SdfOptions, bake

from . import meshes
from .conftest import ROOT, run_cli

SYSTEM_PYTHON = Path("/usr/bin/python3")
PROBE = ROOT / "tests" / "openvdb_probe.py"


def _has_pyopenvdb() -> bool:
    if not SYSTEM_PYTHON.exists():
        return False
    return subprocess.run([SYSTEM_PYTHON, "-c", "import pyopenvdb"], capture_output=True).returncode == 0


HAS_PYOPENVDB = _has_pyopenvdb()
needs_pyopenvdb = pytest.mark.skipif(not HAS_PYOPENVDB, reason="python3-openvdb (pyopenvdb for /usr/bin/python3) "
                                     "not installed (apt-get install python3-openvdb)")
VDB_PRINT = shutil.which("vdb_print")
needs_vdb_print = pytest.mark.skipif(VDB_PRINT is None, reason="vdb_print not installed (apt-get install "
                                     "libopenvdb-tools)")


def probe(tmp_path: Path, file: Path, grid: str, **request) -> tuple[dict, dict]:
    """What pyopenvdb reads: (info, arrays)."""
    req, out = tmp_path / "probe.json", tmp_path / "probe.npz"
    req.write_text(json.dumps({"file": str(file), "grid": grid, **request}))
    proc = subprocess.run([SYSTEM_PYTHON, PROBE, req, out], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as data:
        arrays = {k: data[k] for k in data.files}
    return json.loads(str(arrays.pop("info"))), arrays


def _sidecar_grid(path: Path) -> Grid:
    m = json.loads(Path(f"{path}.json").read_text())
    return Grid(tuple(m["dims"]), tuple(m["origin"]), m["voxel_size"], tuple(m["bounds_min"]), tuple(m["bounds_max"]))


@pytest.fixture(scope="module", params=["scan-with-holes", "spot"])
def baked(request, tmp_path_factory):
    """`envbake sdf MESH -o MESH.vdb` and envbake's dense bake of the same grid, (z, y, x)."""
    folder = tmp_path_factory.mktemp(request.param)
    obj = meshes.obj_path(request.param, folder)
    out = folder / f"{request.param}.vdb"
    run_cli("sdf", obj, "-o", out, "--resolution", "40", "-q", check=0)
    grid = _sidecar_grid(out)
    volume, _ = bake(meshes.load(request.param), SdfOptions(resolution=40, padding=3), grid=grid)
    return out, grid, volume, request.param


@needs_pyopenvdb
def test_openvdb_reads_the_band(baked, tmp_path):
    out, grid, volume, name = baked
    h, (nx, ny, nz) = grid.voxel_size, grid.dims
    limit = np.float32(3.0 * h)
    far = [[-200, 5, 5], [nx + 300, ny // 2, nz // 2], [nx // 2, -1000, nz // 2]]
    corners = [[1, 2, 3], [nx - 1, 0, 7]]
    info, got = probe(tmp_path, out, name, dense=[nx, ny, nz], active=True, points=far + corners)
    assert info["class"] == "level set" and info["value_type"] == "float" and not info["half"]
    assert info["background"] == float(limit)
    assert info["voxel_size"] == pytest.approx([h] * 3, rel=1e-12)
    band = np.abs(volume) < limit
    assert info["active_voxels"] == int(band.sum()) and info["active_tiles"] == 0
    coords = got["active_coords"]
    assert len(coords) == int(band.sum())
    assert np.array_equal(got["active_values"], volume[coords[:, 2], coords[:, 1], coords[:, 0]])  # float32 exact
    dense = got["dense"].transpose(2, 1, 0)  # pyopenvdb's [x][y][z] -> (z, y, x)
    assert np.array_equal(dense[band], volume[band])
    inactive = np.where(volume[~band] < 0, -limit, limit)
    assert np.array_equal(dense[~band], inactive), "an inactive voxel or tile with the wrong sign"
    assert (volume < -limit).any() and (dense == -limit).any()  # inside voxels beyond the band occur
    assert np.all(got["point_values"][:3] == limit) and not got["point_active"][:3].any()
    world = np.array(info["world"])
    assert np.allclose(world[3:], grid.centres(corners), rtol=0, atol=1e-12 * np.abs(world).max())
    assert info["metadata"]["file_voxel_count"] == int(band.sum())


def _box_band(boxes, dims, h=0.5):
    """The band (half-width 3) of the union of axis-aligned boxes (index units lo, hi), exact
    distances from numpy, computed only for blocks near a face; every other block's sign."""
    blocks = bands.blocks_for(dims, 8, 8)
    grid = Grid(tuple(dims), (-1.0, 2.0, 0.25), h, (0.0,) * 3, (1.0,) * 3)

    def sdf(p):  # p (..., 3) voxel-centre index coordinates -> signed distance in mesh units
        d = np.full(p.shape[:-1], np.inf)
        for lo, hi in boxes:
            q = np.abs(p - (np.add(lo, hi) / 2)) - (np.subtract(hi, lo) / 2)
            d = np.minimum(d, np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0))
        return (d * h).astype(np.float32)

    b = np.stack(np.meshgrid(*[np.arange(n) for n in blocks], indexing="ij"), axis=-1).reshape(-1, 3)  # x, y, z
    centre = sdf(b * 8 + 4.0)
    near = np.abs(centre) < (3.0 + 8 * np.sqrt(3) / 2 + 1) * h
    local = np.stack(np.meshgrid(np.arange(8), np.arange(8), np.arange(8), indexing="ij"), -1)[..., ::-1]  # z,y,x
    values = sdf(b[near][:, None, None, None, :] * 8 + local[None] + 0.5)  # (K, z, y, x)
    keep = (np.abs(values) < np.float32(3 * h)).any(axis=(1, 2, 3))
    coords = b[near][keep]
    order = np.lexsort((coords[:, 0], coords[:, 1], coords[:, 2]))
    inside = (centre < 0).reshape(blocks).transpose(2, 1, 0)
    return bands.Band(grid, 3.0, 8, 8, coords[order].astype(np.int32), values[keep][order], inside), sdf


@needs_pyopenvdb
def test_whole_nodes_inside_are_tiles(tmp_path):
    """A box holding a whole lower internal node (128^3 voxels) inside, and a second box past the
    first upper node (4096 voxels along x): tiles at each internal level, two root children."""
    dims = (4200, 296, 296)
    boxes = [((110, 110, 110), (270, 270, 270)), ((4120, 20, 20), (4160, 60, 60))]
    band, sdf = _box_band(boxes, dims)
    path = vdb.write(tmp_path / "boxes.vdb", band, name="boxes")
    rng = np.random.default_rng(1)
    points = np.concatenate([rng.integers(100, 280, (3000, 3)), rng.integers([4110, 10, 10], [4170, 70, 70], (1000, 3)),
                             [[192, 192, 192], [124, 200, 200], [4140, 40, 40], [2000, 150, 150], [-5, 0, 0]]])
    info, got = probe(tmp_path, path, "boxes", points=points.tolist())
    limit = np.float32(3 * band.grid.voxel_size)
    d = sdf(points + 0.5)
    want = np.where(np.abs(d) < limit, d, np.where(d < 0, -limit, limit))
    assert np.array_equal(got["point_values"], want)
    assert np.array_equal(got["point_active"], np.abs(d) < limit)
    depth = dict(zip(map(tuple, points[-5:].tolist()), got["point_depth"][-5:].tolist()))
    assert depth[(192, 192, 192)] == 1      # a tile of the upper node: the lower node's 128^3, inside
    assert depth[(124, 200, 200)] == 2      # a tile of a lower node: a leaf's 8^3, inside
    assert depth[(2000, 150, 150)] == 1 and depth[(-5, 0, 0)] == -1  # outside: a tile; the root's background
    active = int((np.abs(band.values) < limit).sum())
    assert info["active_voxels"] == active and info["leaf_count"] == len(band.coords)
    report = vdb_read.describe(path)["grids"][0]
    assert report["active_voxels"] == active and report["upper_internal_nodes"] == 2
    assert report["leaf_nodes"] == len(band.coords) and report["value_range"] == pytest.approx(info["min_max"])


@needs_pyopenvdb
def test_half_floats(baked, tmp_path):
    out, grid, volume, name = baked
    band = bands.from_dense(volume, grid, 3.0, 8)
    path = vdb.write(tmp_path / "half.vdb", band, name=name, half=True)
    info, got = probe(tmp_path, path, name, dense=list(grid.dims))
    limit = np.float32(3 * grid.voxel_size)
    assert info["half"] and info["background"] == float(np.float16(limit))
    dense, inside = got["dense"].transpose(2, 1, 0), np.abs(volume) < limit
    assert np.array_equal(dense[inside], volume[inside].astype(np.float16).astype(np.float32))
    assert np.array_equal(np.sign(dense[~inside]), np.sign(volume[~inside]))
    assert path.stat().st_size < 0.75 * out.stat().st_size


@needs_pyopenvdb
def test_zip_codec(baked, tmp_path):
    """codec="zip": zlib, which every OpenVDB build reads."""
    out, grid, volume, name = baked
    path = vdb.write(tmp_path / "zip.vdb", bands.from_dense(volume, grid, 3.0, 8), name=name, codec="zip")
    info, got = probe(tmp_path, path, name, dense=list(grid.dims))
    limit = np.float32(3 * grid.voxel_size)
    dense = got["dense"].transpose(2, 1, 0)
    assert np.array_equal(dense, np.where(np.abs(volume) < limit, volume, np.where(volume < 0, -limit, limit)))
    assert info["metadata"]["file_compression"] == "zip + active values"
    assert vdb_read.describe(path)["grids"][0]["value_range"] == pytest.approx(info["min_max"])


def test_same_bytes_twice(baked, tmp_path):
    out, grid, volume, name = baked
    band = bands.from_dense(volume, grid, 3.0, 8)
    first, second = vdb.encode(band, name), vdb.encode(band, name)
    assert b"".join(first) == b"".join(second)
    again = tmp_path / "again.vdb"
    run_cli("sdf", meshes.obj_path(name, tmp_path), "-o", again, "--resolution", "40", "-q", check=0)
    assert again.read_bytes() == out.read_bytes()


@needs_vdb_print
def test_vdb_print_describes_it(baked):
    out, grid, volume, name = baked
    proc = subprocess.run([VDB_PRINT, "-l", "-m", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    active = int((np.abs(volume) < np.float32(3 * grid.voxel_size)).sum())
    assert f"Name: {name}" in proc.stdout and "Type: Tree_float_5_4_3" in proc.stdout
    assert f"Number of active voxels:       {active:,}" in proc.stdout
    assert "class: level set" in proc.stdout
    size = re.search(r"voxel size: (\S+)", proc.stdout)  # printed to 3 digits
    assert size and float(size.group(1)) == pytest.approx(grid.voxel_size, rel=5e-3)


def test_info_matches_the_sidecar(baked):
    out, grid, volume, name = baked
    proc = run_cli("info", out, "--json", check=0)
    report = json.loads(proc.stdout)
    g = report["grids"][0]
    side = json.loads(Path(f"{out}.json").read_text())
    active = np.abs(volume) < np.float32(3 * grid.voxel_size)
    assert g["class"] == "level set" and g["name"] == name and g["active_voxels"] == side["active_voxels"]
    assert g["active_voxels"] == int(active.sum())
    assert g["value_range"] == [float(volume[active].min()), float(volume[active].max())]
    assert g["transform"]["voxel_size"] == [grid.voxel_size] * 3
    assert "level set" in run_cli("info", out, check=0).stdout


@needs_pyopenvdb
def test_info_reads_openvdb_files(tmp_path):
    """OpenVDB's own level sets (Blosc-compressed, float and half) through the reader, against
    pyopenvdb's counts and bounds."""
    script = ("import pyopenvdb as vdb, json, sys\n"
              "g = vdb.createLevelSetSphere(radius=9.0, center=(1.5, -2.0, 30.0), voxelSize=0.25, halfWidth=3.0)\n"
              "g.name = 'ball'\nvdb.write(sys.argv[1], grids=[g])\ng.saveFloatAsHalf = True\nvdb.write(sys.argv[2], "
              "grids=[g])\nprint(json.dumps([g.activeVoxelCount(), g.leafCount(), g.evalActiveVoxelBoundingBox(), "
              "g.background]))\n")
    paths = [tmp_path / "ball.vdb", tmp_path / "ball_half.vdb"]
    proc = subprocess.run([SYSTEM_PYTHON, "-c", script, *map(str, paths)], capture_output=True, text=True, check=True)
    active, leaves, bbox, background = json.loads(proc.stdout)
    for path in paths:
        g = vdb_read.describe(path)["grids"][0]
        assert (g["active_voxels"], g["leaf_nodes"], g["index_bbox"]) == (active, leaves, [list(b) for b in bbox])
        assert g["background"] == background and g["class"] == "level set" and g["name"] == "ball"
        assert g["transform"]["voxel_size"] == [0.25] * 3


def test_build_manifest(tmp_path):
    """A manifest's .vdb is float unless it says --format r16f, as on the command line."""
    shutil.copyfile(meshes.obj_path("spot", tmp_path), tmp_path / "spot.obj")
    (tmp_path / "envbake.toml").write_text(
        '[[bake]]\nkind = "sdf"\ninputs = ["spot.obj"]\noutput = "out/{stem}.vdb"\nresolution = 24\n\n'
        '[[bake]]\nkind = "sdf"\ninputs = ["spot.obj"]\noutput = "out/{stem}_half.vdb"\nresolution = 24\n'
        'format = "r16f"\n')
    run_cli("build", tmp_path / "envbake.toml", "-q", check=0, cwd=tmp_path)
    float_grid = vdb_read.describe(tmp_path / "out" / "spot.vdb")["grids"][0]
    half_grid = vdb_read.describe(tmp_path / "out" / "spot_half.vdb")["grids"][0]
    assert not float_grid["half_float"] and half_grid["half_float"]
    assert float_grid["active_voxels"] == half_grid["active_voxels"] > 0


def test_refusals(tmp_path):
    obj = meshes.obj_path("spot", tmp_path)
    proc = run_cli("sdf", obj, "-o", tmp_path / "x.vdb", "--format", "r8", "-q")
    assert proc.returncode == 2 and "r32f" in proc.stderr and not (tmp_path / "x.vdb").exists()
    proc = run_cli("sdf", obj, "-o", tmp_path / "x.vdb", "--sign", "parity", "-q")
    assert proc.returncode == 2 and "--sign winding or none" in proc.stderr and not (tmp_path / "x.vdb").exists()
    proc = run_cli("sdf", obj, "-o", tmp_path / "x.vdb", "--container", "ktx2", "-q")
    assert proc.returncode == 2 and "disagrees" in proc.stderr
    with pytest.raises(ValueError, match="stride"):
        grid = Grid((15, 15, 15), (0.0,) * 3, 1.0, (0.0,) * 3, (1.0,) * 3)
        vdb.encode(bands.from_dense(np.ones((15, 15, 15), np.float32), grid, 3.0, 7))


def test_grid_has_room_for_the_band(baked):
    """--padding 2 (the default) is raised to the band: the shell of voxels just beyond the grid
    (baked on a grid one voxel larger on every side) holds no band voxel."""
    out, grid, volume, name = baked
    h = grid.voxel_size
    wider = dataclasses.replace(grid, dims=tuple(n + 2 for n in grid.dims), origin=tuple(o - h for o in grid.origin))
    shell, _ = bake(meshes.load(name), SdfOptions(resolution=40, padding=3), grid=wider)
    shell[1:-1, 1:-1, 1:-1] = np.inf
    assert np.abs(shell).min() >= np.float32(3 * h)
