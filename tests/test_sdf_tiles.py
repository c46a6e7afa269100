"""envbake sdf in tiles: a volume baked in many small tiles is the untiled one bit for bit, the
memory beside the volume does not grow with the grid, and progress counts bricks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from envbake import sdf
from envbake.mesh import from_arrays
from tests import meshes
from tests.reference import sdf as ref

trimesh = pytest.importorskip("trimesh")


@pytest.mark.slow
@pytest.mark.parametrize("sign", ["winding", "parity", "none"])
def test_tiny_tiles_give_the_untiled_bits(sign):
    mesh = meshes.load("scan-with-holes")  # open: winding and parity differ, both must tile exactly
    options = sdf.SdfOptions(resolution=45, sign=sign, format="r32f")  # nz = 39: a short top tile
    whole, grid = sdf.bake(mesh, options)
    tiles = []
    tiled, _ = sdf.bake(mesh, options, progress=lambda done, total: tiles.append(done), tile_bricks=1)
    assert len(tiles) == -(-grid.dims[2] // sdf.BRICK)  # one brick layer per tile
    assert np.array_equal(whole.view(np.uint32), tiled.view(np.uint32))


@pytest.mark.slow
def test_tiled_distances_against_brute_force():
    # far from a finely tessellated surface most voxels take the nearest of their brick's listed leaves
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    mesh = from_arrays(sphere.vertices, sphere.faces)
    volume, grid = sdf.bake(mesh, sdf.SdfOptions(resolution=72, format="r32f"), tile_bricks=500)
    nx, ny, nz = grid.dims
    rng = np.random.default_rng(5)
    idx = np.stack([rng.integers(0, n, 1500) for n in (nx, ny, nz)], axis=-1)
    exact = ref.distance(grid.centres(idx), sphere.vertices[sphere.faces])
    got = volume[idx[:, 2], idx[:, 1], idx[:, 0]]
    diag = float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))
    assert np.abs(np.abs(got) - exact).max() <= 1e-4 * diag
    inside = np.linalg.norm(grid.centres(idx), axis=1) < 1.0 - 0.01
    outside = np.linalg.norm(grid.centres(idx), axis=1) > 1.0 + 0.01
    assert (got[inside] < 0).all() and (got[outside] > 0).all()


@pytest.mark.slow
def test_progress_reaches_total_in_bricks():
    calls = []
    _, grid = sdf.bake(meshes.load("bumpy-torus"), sdf.SdfOptions(resolution=40),
                       progress=lambda done, total: calls.append((done, total)), tile_bricks=200)
    bricks = int(np.prod([-(-n // sdf.BRICK) for n in grid.dims]))
    assert calls[-1] == (bricks, bricks)
    done = [d for d, _ in calls]
    assert done == sorted(done) and len(set(done)) == len(done) > 1


_PEAK = """
import json, sys
import trimesh
from envbake import sdf
from envbake.mesh import from_arrays
box = trimesh.creation.box(extents=(1.0, 0.6, 0.8))
volume, grid = sdf.bake(from_arrays(box.vertices, box.faces), sdf.SdfOptions(resolution=int(sys.argv[1])), **json.loads(sys.argv[2]))
# VmHWM, not ru_maxrss: a child spawned by a large pytest process inherits that process's maxrss
peak = int(open("/proc/self/status").read().split("VmHWM:")[1].split()[0]) * 1024
print(json.dumps({"peak": peak, "volume": volume.nbytes}))
"""


def _peak(n, **kw):
    out = subprocess.run([sys.executable, "-c", _PEAK, str(n), json.dumps(kw)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


@pytest.mark.slow
def test_memory_beside_the_volume_does_not_grow_with_the_grid():
    # Tiles of ~64^3 voxels at both sizes: what grows from N = 128 to 256 is the volume (4 -> 32 MB).
    # Untiled, the device's distance buffer and the sign's full-grid arrays grow with it several times over.
    small, large = _peak(128, tile_bricks=4096), _peak(256, tile_bricks=4096)
    grown = large["peak"] - small["peak"]
    volume_grown = large["volume"] - small["volume"]
    assert grown <= 1.25 * volume_grown + 16 * 2 ** 20, (grown / 2 ** 20, volume_grown / 2 ** 20)


@pytest.mark.slow
def test_a_tile_launched_in_chunks_against_brute_force(monkeypatch):
    """A tile's voxels go to the device in launches of CHUNK_ITEMS work-items; every launch must read
    its own bricks' nearest leaves and candidate lists (the second launch of a tile once read those
    of bricks a chunk earlier: wrong distances on the bunny at N = 128)."""
    monkeypatch.setattr(sdf, "CHUNK_ITEMS", 1 << 12)  # many launches per tile at a small N
    mesh = meshes.load("scan-with-holes")
    volume, grid = sdf.bake(mesh, sdf.SdfOptions(resolution=40, format="r32f", sign="none"))
    pick = np.random.default_rng(19).integers(0, volume.size, 300)
    nx, ny, _ = grid.dims
    ijk = np.stack([pick % nx, (pick // nx) % ny, pick // (nx * ny)], axis=1)
    exact = ref.distance(grid.centres(ijk), mesh.vertices[mesh.faces])
    diag = float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))
    assert np.abs(volume.reshape(-1)[pick] - exact).max() <= 1e-5 * diag
