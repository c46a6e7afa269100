"""band: a signed distance field's narrow band, as blocks of samples (what sparse outputs store).

    band = envbake.band.from_dense(volume, grid, half_width=3.0, stride=8)   # OpenVDB leaves
    band = envbake.band.from_dense(volume, grid, half_width=4.0, stride=7)   # bricks with a shared border

A block (bx, by, bz) holds size^3 samples, the voxels stride * b .. stride * b + size - 1 along each
axis (voxel centres as in envbake.sdf: origin + (index + 0.5) * voxel_size). stride 8 with size 8 are
OpenVDB's leaf nodes; stride 7 with size 8 are bricks whose last sample is their neighbour's first
(UE5's layout: trilinear filtering inside a brick needs no neighbour). The grid spans whole blocks:
dims = stride * blocks + size - stride on each axis. A block belongs to the band when one of its
samples lies within half_width voxels of the surface (|d| < half_width * voxel_size); every other
block is known only by its sign (`inside`, its first sample's): uniform there, as a surface crossing
would put a sample within one voxel of it, except where a winding-number sign turns across a hole,
away from every triangle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sdf import Grid


@dataclass
class Band:
    grid: Grid
    half_width: float
    """Band half-width in voxels."""
    stride: int
    size: int
    coords: np.ndarray
    """int32 (K, 3): (bx, by, bz) of the band's blocks, sorted by bz, then by, then bx."""
    values: np.ndarray
    """float32 (K, size, size, size), [z][y][x]: signed distances in mesh units, negative inside."""
    inside: np.ndarray
    """bool (Bz, By, Bx): every block's sign; for band blocks, the sign of its first sample."""

    @property
    def blocks(self) -> tuple[int, int, int]:
        """(Bx, By, Bz): blocks along each axis."""
        return blocks_for(self.grid.dims, self.stride, self.size)

    def limit(self) -> float:
        """The band's edge in mesh units: samples at or beyond it are outside the band."""
        return self.half_width * self.grid.voxel_size


def blocks_for(dims, stride: int, size: int) -> tuple[int, int, int]:
    """Blocks per axis of a grid that spans whole blocks (ValueError if it does not)."""
    out = []
    for n in dims:
        b, rest = divmod(int(n) - (size - stride), stride)
        if rest or b < 1:
            raise ValueError(f"a grid of {n} voxels is not {stride} * blocks + {size - stride}")
        out.append(b)
    return tuple(out)


def padded_dims(dims, stride: int, size: int) -> tuple[int, int, int]:
    """The smallest grid at least `dims` that spans whole blocks."""
    return tuple(stride * max(1, -(-(int(n) - (size - stride)) // stride)) + size - stride for n in dims)


def from_dense(volume: np.ndarray, grid: Grid, half_width: float, stride: int = 8, size: int = 8) -> Band:
    """The band of a dense volume (float32 (nz, ny, nx), envbake.sdf.bake's) whose grid spans whole
    blocks: the reference every sparse bake is compared with."""
    bx, by, bz = blocks_for(grid.dims, stride, size)
    nx, ny, nz = grid.dims
    if volume.shape != (nz, ny, nx):
        raise ValueError(f"volume shape {volume.shape} is not the grid's {(nz, ny, nx)}")
    s0, s1, s2 = volume.strides
    # (Bz, By, Bx, size, size, size) views of every block, without copying the volume
    view = np.lib.stride_tricks.as_strided(
        volume, (bz, by, bx, size, size, size), (stride * s0, stride * s1, stride * s2, s0, s1, s2), writeable=False)
    limit = np.float32(half_width * grid.voxel_size)
    in_band = (np.abs(view) < limit).any(axis=(3, 4, 5))
    inside = view[..., 0, 0, 0] < 0
    z, y, x = np.nonzero(in_band)  # C order: sorted by z, then y, then x
    coords = np.stack([x, y, z], axis=1).astype(np.int32)
    values = np.ascontiguousarray(view[z, y, x], dtype=np.float32)
    return Band(grid, float(half_width), stride, size, coords, values, inside)


def grid_for(mesh, options, stride: int = 8, half_width: float | None = None, size: int = 8) -> Grid:
    """The sparse bake's grid for `mesh` at options' resolution (envbake.sparse.grid_for): padding of
    at least the band, whole blocks."""
    from . import sparse
    return sparse.grid_for(mesh, options, stride, half_width, size)


def bake_band(mesh, options, stride: int = 8, half_width: float | None = None, grid: Grid | None = None,
              progress=None, size: int = 8) -> Band:
    """The band of `mesh` baked directly (envbake.sparse.bake_band): from_dense(sdf.bake(mesh, options,
    grid=grid)[0], grid, half_width, stride) bit for bit, at the cost of the band. half_width None:
    options.band, else 3 (stride 8, OpenVDB's) or 4 (stride 7)."""
    from . import sparse
    return sparse.bake_band(mesh, options, stride, half_width, grid, progress, size)
