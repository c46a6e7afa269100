"""envbake.sparse: the band baked directly equals the band cut from the dense bake on the same grid,
bit for bit (values and every block's sign), on the stand-in meshes; far blocks' signs against the
brute-force winding number."""

from __future__ import annotations

import numpy as np
import pytest

from envbake import band, sdf, sparse
from envbake.errors import OptionError
from envbake.options import SdfOptions
from tests import meshes
from tests.reference import sdf as reference


def _dense_band(mesh, options, grid, half_width, stride):
    volume, _ = sdf.bake(mesh, options, grid=grid)
    return band.from_dense(volume, grid, half_width, stride), volume


def _assert_same(got: band.Band, want: band.Band):
    assert got.grid == want.grid and got.stride == want.stride and got.half_width == want.half_width
    np.testing.assert_array_equal(got.coords, want.coords)
    assert got.values.dtype == np.float32 and got.values.shape == want.values.shape
    # bit for bit: the same float32 words (a -0.0 for a 0.0 would fail too)
    np.testing.assert_array_equal(got.values.view(np.uint32), want.values.view(np.uint32))
    np.testing.assert_array_equal(got.inside, want.inside)


@pytest.mark.parametrize("name, resolution", [("scan-with-holes", 88), ("open-union", 72), ("spot", 64),
                                              ("nonmanifold-head", 64)])
@pytest.mark.parametrize("stride, half_width", [(8, 3.0), (7, 4.0), (8, 1.5)])
def test_the_band_baked_directly_is_the_dense_bakes_bit_for_bit(name, resolution, stride, half_width):
    mesh = meshes.load(name)
    options = SdfOptions(resolution=resolution)
    grid = band.grid_for(mesh, options, stride, half_width)
    got = band.bake_band(mesh, options, stride, half_width, grid=grid)
    want, volume = _dense_band(mesh, options, grid, half_width, stride)
    _assert_same(got, want)
    assert 0 < len(got.coords) < np.prod(got.blocks)
    # the grid holds the whole band: the dense volume is at least the band's edge away on every face
    limit = half_width * grid.voxel_size
    for axis in range(3):
        for face in (0, -1):
            assert np.abs(np.take(volume, face, axis=axis)).min() >= limit - grid.voxel_size


def test_unsigned_and_a_small_tile_grouping(monkeypatch):
    """--sign none, and a grid whose dense tiles hold an odd number of brick layers (groups of one
    layer at every other tile's start): still the dense bake's bricks and bytes."""
    mesh = meshes.load("cad-part")
    options = SdfOptions(resolution=60, sign="none")
    grid = band.grid_for(mesh, options, 8, 3.0)
    _assert_same(band.bake_band(mesh, options, 8, 3.0, grid=grid), _dense_band(mesh, options, grid, 3.0, 8)[0])
    monkeypatch.setattr(sdf, "TILE_VOXELS", 3 * 64 * 16 * 16)  # 3 layers of 16 x 16 bricks a tile
    options = SdfOptions(resolution=60)
    grid = band.grid_for(mesh, options, 7, 2.0)
    _assert_same(band.bake_band(mesh, options, 7, 2.0, grid=grid), _dense_band(mesh, options, grid, 2.0, 7)[0])


def test_far_blocks_take_the_exact_winding_numbers_sign():
    """Every block outside the band: its sign is |w| > 0.5 of the exact (brute-force) winding number
    at its first sample, across the scan's holes too."""
    mesh = meshes.load("scan-with-holes")
    options = SdfOptions(resolution=72)
    got = band.bake_band(mesh, options, 8, 3.0)
    listed = np.zeros(got.inside.shape, bool)
    listed[got.coords[:, 2], got.coords[:, 1], got.coords[:, 0]] = True
    z, y, x = np.nonzero(~listed)
    first = got.grid.centres(np.stack([x, y, z], 1) * got.stride)
    w = reference.winding_number(first, mesh.vertices[mesh.faces])
    exact = np.abs(w) > 0.5
    assert exact.any() and not exact.all()
    agree = exact == got.inside[z, y, x]
    assert agree.mean() >= 0.999, f"{(~agree).sum()} of {len(agree)} far blocks disagree"


def test_parity_and_unknown_strides_are_refused():
    mesh = meshes.load("spot")
    with pytest.raises(OptionError, match="parity"):
        band.bake_band(mesh, SdfOptions(resolution=32, sign="parity"), 8)
    with pytest.raises(ValueError, match="stride"):
        band.bake_band(mesh, SdfOptions(resolution=32), 6)


def test_a_grid_beyond_the_sparse_limit_is_refused_before_any_work():
    mesh = meshes.load("spot")
    with pytest.raises(OptionError, match=str(sparse.MAX_AXIS)):
        band.grid_for(mesh, SdfOptions(resolution=sparse.MAX_AXIS + 1, max_voxels=1 << 40), 8)
    grid = band.grid_for(mesh, SdfOptions(resolution=sparse.MAX_AXIS), 8)  # the dense bake's limit is not it
    assert max(grid.dims) <= sparse.MAX_AXIS + 7 and band.blocks_for(grid.dims, 8, 8)


SPARSE_PEAK = """
import sys
from envbake import band, mesh
from envbake.options import SdfOptions
m = mesh.load_mesh(sys.argv[1])
b = band.bake_band(m, SdfOptions(resolution=int(sys.argv[2])), int(sys.argv[3]), float(sys.argv[4]))
# VmHWM, not ru_maxrss: a child spawned by a large pytest process inherits that process's maxrss
print(len(b.coords), open("/proc/self/status").read().split("VmHWM:")[1].split()[0])
"""


@pytest.mark.slow
@pytest.mark.parametrize("resolution, stride, half_width", [(768, 7, 4.0), (1024, 8, 3.0)])
def test_the_sparse_memory_estimate_is_within_25_percent_of_the_measured_peak(resolution, stride, half_width):
    """A child process's peak resident memory (its VmHWM) against memory.sparse_estimate: the band's
    blocks from the mesh's area (sdf.mesh_area), the BVH from its triangles."""
    import subprocess
    import sys
    from pathlib import Path

    from envbake import memory, mesh as meshes_io

    path = Path(__file__).resolve().parent.parent / "sample_meshes" / "torus.obj"
    options = SdfOptions(resolution=resolution)
    torus = meshes_io.load_mesh(path)
    estimate = sparse.estimate(torus, options, stride, half_width)
    args = [sys.executable, "-c", SPARSE_PEAK, str(path), str(resolution), str(stride), str(half_width)]
    # twice: a first run of the kernels compiles them (PoCL: 150 MiB and more, once), which the
    # estimates leave out (test_memory._compile_kernels)
    subprocess.run(args, capture_output=True, check=True)
    done = subprocess.run(args, capture_output=True, text=True, check=True)
    count, peak = map(int, done.stdout.split())
    peak *= 1024
    grid = band.grid_for(torus, options, stride, half_width)
    predicted = memory.sparse_band_blocks(grid.dims, half_width, stride, sdf.mesh_area(torus) / grid.voxel_size ** 2)
    assert abs(predicted - count) <= 0.1 * count, (predicted, count)
    assert estimate.parts["band blocks"] > 0.3 * (estimate.total - estimate.parts["baseline"])  # the band sizes it
    assert abs(estimate.total - peak) <= 0.25 * peak, \
        f"estimated {estimate.total / memory.MiB:.0f} MiB, measured {peak / memory.MiB:.0f} MiB"
