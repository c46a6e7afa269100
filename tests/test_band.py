"""envbake.band: the narrow band cut from a dense volume, checked voxel by voxel with plain loops."""

from __future__ import annotations

import numpy as np
import pytest

from envbake import band, sdf


def _grid(dims, h=0.5):
    return sdf.Grid(tuple(dims), (0.0, 0.0, 0.0), h, (0.0, 0.0, 0.0), tuple(np.multiply(dims, h)))


def _sphere_volume(dims, h, radius):
    nx, ny, nz = dims
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    c = np.multiply(dims, h) / 2
    p = np.stack([i, j, k], -1) * h + h / 2 - c
    return (np.linalg.norm(p, axis=-1) - radius).astype(np.float32)


@pytest.mark.parametrize("stride", [8, 7])
def test_blocks_hold_the_band_and_the_rest_only_its_sign(stride):
    dims = band.padded_dims((30, 25, 20), stride, 8)
    assert all(d >= n for d, n in zip(dims, (30, 25, 20)))
    h = 0.5
    volume = _sphere_volume(dims, h, 4.0)
    b = band.from_dense(volume, _grid(dims, h), 2.0, stride)
    bx, by, bz = b.blocks
    listed = {tuple(c) for c in b.coords}
    for z in range(bz):
        for y in range(by):
            for x in range(bx):
                s = volume[z * stride:z * stride + 8, y * stride:y * stride + 8, x * stride:x * stride + 8]
                near = bool((np.abs(s) < 2.0 * h).any())
                assert ((x, y, z) in listed) == near
                assert b.inside[z, y, x] == (s[0, 0, 0] < 0)
                if not near:
                    assert (s < 0).all() or (s > 0).all()  # far blocks: one sign
    for c, v in zip(b.coords, b.values):
        x, y, z = (int(t) * stride for t in c)
        np.testing.assert_array_equal(v, volume[z:z + 8, y:y + 8, x:x + 8])
    keys = [(int(c[2]), int(c[1]), int(c[0])) for c in b.coords]
    assert keys == sorted(keys) and len(keys) > 0


def test_a_grid_of_partial_blocks_is_refused():
    with pytest.raises(ValueError, match="not 8"):
        band.from_dense(np.zeros((8, 8, 9), np.float32), _grid((9, 8, 8)), 3.0)
