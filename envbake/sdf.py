"""sdf: triangle mesh → 3D signed distance volume (exact distances, winding-number sign).

    import envbake.sdf as sdf
    result = sdf.sdf("bunny.obj", "bunny_sdf.ktx2", sdf.SdfOptions(resolution=128))
    volume, grid = sdf.bake(sdf.load_mesh("bunny.obj"), sdf.SDF_DEFAULTS)   # float32 (nz, ny, nx)

Samples sit at voxel centres: voxel (i, j, k) is at grid.origin + (i + 0.5, j + 0.5, k + 0.5) * H,
x fastest in memory. Values are in mesh units, negative inside. Each distance is the exact distance
to the nearest triangle, found by a BVH search (built on the device by envbake/bvh.py, searched in kernels/sdf.cl
as an 8-wide tree whose child bounds and 8-triangle leaves are float8 packets, SIMD on a CPU) that
starts from the bound d(brick centre) + |voxel - brick centre|, so the cost follows the surface,
not triangles × voxels. The sign is the generalised winding number (Jacobson 2013; inside where
|w| > 0.5), summed with Barill et al.'s (2018) far-field expansion, so holes, open lids and flipped
parts still get a sensible inside; a brick or 2^3 sub-brick the surface cannot reach takes the
answer its corners agree on (_WindingSign). `parity` counts ray crossings along x, y and z and
takes the majority; `none` leaves the distance unsigned.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__, runtime
from .bvh import Bvh, build_bvh  # noqa: F401  (Bvh: part of this module's API)
from .constants import FLOAT32_MAX
from .containers import container_for, sidecar_path
from .errors import InputError, OptionError
from .fileio import write_json
from .mesh import Mesh, load_mesh  # noqa: F401  (load_mesh: part of this module's API)
from .options import SDF_CONTAINERS, SDF_DEFAULTS, SdfOptions, check_sdf as check_options
from .stages import STAGES, check_memory, open_input
from .texture import Texture

log = logging.getLogger("envbake")
Progress = Callable[[int, int], None]  # (done, total) in work units

BRICK = 4            # must match kernels/sdf.cl
R8_BAND_VOXELS = 4.0
COORDINATE_LIMIT = 2.0 ** 125  # |x| at most: the padded grid's distances then fit float32
# Float formats: (largest finite, smallest normal). Distances fit in mesh units when every one is
# at most the first and the voxel size at least the second (full precision down to a voxel).
FLOAT_RANGE = {"r16f": (65504.0, 2.0 ** -14), "r32f": (FLOAT32_MAX, float(np.finfo(np.float32).tiny))}
WINDING_MARGIN = 0.1  # corners must clear 0.5 by this much to decide a brick or sub-brick
BYTES_PER_VOXEL = 4  # the float32 volume; the tiles' working set beside it does not grow with the grid
CHUNK_ITEMS = 1 << 18  # work-items per launch, at most: short enough for GPU watchdogs
TILE_VOXELS = 1 << 21  # voxels per tile (whole brick layers, at least one): its buffers, 8 MiB each
CANDIDATES = 16      # leaves a brick lists for its voxels, at most: must match kernels/sdf.cl
SUB_VOXELS = 8       # voxels a work-item of sdf_voxel_distance searches together (a 2^3 sub-brick)
SUBS_PER_BRICK = BRICK ** 3 // SUB_VOXELS


@dataclass(frozen=True)
class Grid:
    dims: tuple[int, int, int]
    """(nx, ny, nz) voxels."""
    origin: tuple[float, float, float]
    """World position of the corner of voxel (0, 0, 0); its centre is origin + 0.5 * voxel_size."""
    voxel_size: float
    bounds_min: tuple[float, float, float]
    bounds_max: tuple[float, float, float]

    def centres(self, ijk) -> np.ndarray:
        """World positions of voxel centres for integer (..., 3) indices (i, j, k)."""
        return np.asarray(self.origin) + (np.asarray(ijk, dtype=np.float64) + 0.5) * self.voxel_size


@dataclass
class SdfResult:
    path: Path
    volume: np.ndarray | None
    """The dense volume (None for a sparse output: see `bricks`)."""
    grid: Grid
    manifest: dict = field(default_factory=dict)
    bricks: object = None
    """--sparse: the envbake.bricks.BrickVolume written."""
    paths: list = field(default_factory=list)
    """Every file written (a brick volume's atlas, indirections and sidecar)."""


def sdf(mesh_path, output, options: SdfOptions = SDF_DEFAULTS, progress: Progress | None = None) -> SdfResult:
    """Load `mesh_path`, bake its signed distance volume and write it to `output` plus `output`.json
    (a .vdb output: an OpenVDB level set of the band, envbake.vdb; its result has no volume)."""
    check_options(options)
    stage = STAGES["sdf"]
    container = container_for(output, options.container, SDF_CONTAINERS)
    if container == "vdb":  # an OpenVDB level set: the band only (envbake.vdb), --sparse or not
        from .vdb import sdf_vdb
        return sdf_vdb(mesh_path, output, options, progress)
    if options.sparse:  # a brick volume (envbake.bricks)
        return _sparse(mesh_path, output, options, progress)
    mesh = open_input(stage, mesh_path, options, [output, sidecar_path(output)], container)
    grid = grid_for(mesh, options)  # a grid too large is refused before the mesh is reported
    check_memory(stage, MeshExtent(np.array([grid.bounds_min, grid.bounds_max]), len(mesh.faces)), options,
                 container, mesh.name)

    def describe():  # once the BVH is built: the mesh's topology is found on a thread meanwhile
        report = mesh.report
        log.info(f"sdf: {report['triangles']} triangles, watertight: {_yes(report['watertight'])}, "
                 f"winding consistent: {_yes(report['winding_consistent'])}, "
                 f"degenerate faces skipped: {report['degenerate_skipped']}")
        if not report["watertight"]:
            log.warning(f"sdf: {mesh.name}: the mesh is not watertight ({report['open_edges']} open edges); "
                        f"the {options.sign} sign is a best guess there")

    volume, grid = bake(mesh, options, progress, grid, on_bvh=describe)
    report = mesh.report
    encoded, encoding = _encode(volume, options.format, grid.voxel_size, mesh.name)
    if options.format != "r8" and encoding["scale"] != 1.0:
        log.info(f"sdf: mesh units do not fit {options.format}: it stores multiples of {encoding['scale']:.6g} "
                 f"mesh units (encoding.scale in the sidecar)")
    manifest = {
        "kind": "sdf",
        "dims": list(grid.dims),
        "origin": list(grid.origin),
        "voxel_size": grid.voxel_size,
        "bounds_min": list(grid.bounds_min),
        "bounds_max": list(grid.bounds_max),
        "units": "mesh units",
        "negative_inside": options.sign != "none",
        "sign_method": options.sign,
        "format": options.format,
        "encoding": encoding,
        "min_value": float(volume.min()),
        "max_value": float(volume.max()),
        "sample_position": "origin + (index + 0.5) * voxel_size; x fastest, then y, then z",
        "mesh": _mesh_record(mesh_path, report),
    }
    path = Path(output)
    if container == "raw":
        from . import raw
        raw.write(path, Texture("3d", [encoded[..., None]], options.format))
        write_json(sidecar_path(path), {
            "envbake_version": __version__, **manifest, "file": path.name, "container": "raw",
            "layout": "little-endian, x fastest, then y, then z, no header"})
    else:
        from . import containers
        texture = Texture("3d", [encoded[..., None]], options.format)
        containers.write(path, texture, container=container, manifest=manifest)
    return SdfResult(path, volume, grid, manifest)


def _mesh_record(mesh_path, report: dict) -> dict:
    return {"source": Path(str(mesh_path)).name if not isinstance(mesh_path, Mesh) else None,
            "triangles": report["triangles"], "watertight": report["watertight"],
            "winding_consistent": report["winding_consistent"],
            "degenerate_skipped": report["degenerate_skipped"], "open_edges": report["open_edges"]}


def _sparse(mesh_path, output, options: SdfOptions, progress: Progress | None) -> SdfResult:
    """--sparse: the brick volume (envbake.bricks): an atlas, an indirection per mip, a sidecar. The
    padding is at least the band (as for a .vdb), so mip 0's band is whole."""
    import dataclasses

    from . import band as bands, bricks

    half_width = bricks.DEFAULT_BAND if options.band is None else float(options.band)
    options = dataclasses.replace(options, padding=max(options.padding, math.ceil(half_width)))
    if options.voxel_size is None and options.resolution <= 2 * options.padding:
        raise OptionError(f"--resolution ({options.resolution}) must exceed twice the padding, which --sparse "
                          f"raises to the band ({options.padding})")
    if options.format not in bricks.FORMATS:
        raise OptionError(f"--sparse stores --format r8 or r16f, not {options.format}")
    container = container_for(output, options.container, SDF_CONTAINERS)
    if container != "ktx2":
        raise OptionError(f"{output}: --sparse writes KTX2 files (the atlas NAME.ktx2, NAME.mip<m>.ktx2), not {container}")
    if options.sign == "parity":
        raise OptionError("--sparse bakes the band alone: --sign winding or none, not parity")
    atlas, indirection, sidecar = bricks.file_names(output, options.mips)
    stage = STAGES["sdf"]
    mesh = open_input(stage, mesh_path, options, [atlas, *indirection, sidecar], "ktx2")
    grid = bands.grid_for(mesh, options, bricks.CELLS, half_width)  # the dense grid's voxels, in whole bricks
    dense_dims = make_grid(used_points(mesh), options).dims
    check_memory(stage, MeshExtent(np.array([grid.bounds_min, grid.bounds_max]), len(mesh.faces), mesh_area(mesh)),
                 options, "ktx2", mesh.name)
    volume = bricks.bake(mesh, options, progress, grid)
    manifest = {"dims": list(dense_dims), "voxel_size": grid.voxel_size,  # the dense grid's: mip 0 holds it
                "negative_inside": options.sign != "none", "sign_method": options.sign,
                "bounds_min": list(grid.bounds_min), "bounds_max": list(grid.bounds_max),
                "mesh": _mesh_record(mesh_path, mesh.report)}
    paths = bricks.write(volume, output, manifest)
    log.info(f"sdf: {sum(m.count for m in volume.mips)} bricks in {len(volume.mips)} mips, atlas "
             f"{' x '.join(map(str, volume.atlas.shape[::-1]))} {options.format}")
    return SdfResult(atlas, None, volume.mips[0].grid, manifest, volume, paths)


def bake(mesh, options: SdfOptions = SDF_DEFAULTS, progress: Progress | None = None, grid: Grid | None = None,
         tile_bricks: int | None = None, on_bvh: Callable[[], None] | None = None):
    """Signed distance volume of `mesh` (a Mesh, or (vertices, faces)) -> (float32 (nz, ny, nx), Grid).
    `grid`: grid_for(mesh, options), when the caller has it already. The volume is baked a tile at a
    time, each tile a slab of whole brick layers of about `tile_bricks` bricks (default TILE_VOXELS
    voxels' worth; at least one layer), so beside the volume the memory it needs is one tile's;
    `progress(done, total)` counts bricks; `on_bvh()` is called once the BVH is built."""
    check_options(options)
    if not isinstance(mesh, Mesh):
        from .mesh import from_arrays
        mesh = from_arrays(*mesh)
    grid = grid or grid_for(mesh, options)
    nx, ny, nz = grid.dims
    scene = _Scene(mesh, grid, options, tile_bricks)
    if on_bvh:
        on_bvh()
    sign = _SIGNS[options.sign](scene, options)
    volume = np.empty((nz, ny, nx), np.float32)
    done = 0
    for tile in scene.tiles():
        slab = volume[tile.z0:tile.z1]
        scene.distances(tile, slab)
        inside = sign.inside(tile, slab)
        if inside is not None:
            np.negative(slab, out=slab, where=inside)
        slab *= np.float32(scene.unit)  # back to mesh units (exact: a power of two)
        done += tile.bricks
        if progress:
            progress(done, scene.n_bricks)
    return volume, grid


class _Scene:
    """One bake's device side: the mesh's BVH in the kernels' frame, and the unsigned distances of
    a tile at a time, into buffers sized once for the largest tile."""

    def __init__(self, mesh: Mesh, grid: Grid, options: SdfOptions, tile_bricks: int | None, tiles: bool = True):
        nx, ny, nz = grid.dims
        # The kernels work in float32 in a local frame: centred on the bounds, so float32 keeps its
        # precision near a mesh far from the origin, and in units of `unit`, the power of two at or
        # below the voxel size, so squared distances stay far from float32's limits at any mesh scale.
        # Scaling by a power of two is exact in every float32 operation: the distances are those the
        # mesh's own units would give, wherever those fit float32.
        self.unit = _power_of_two_below(grid.voxel_size)
        centre = 0.5 * (np.asarray(grid.bounds_min) + np.asarray(grid.bounds_max))
        self.rt = rt = runtime.get(options.device)
        self.bvh = build_bvh((mesh.vertices - centre) / self.unit, mesh.faces, winding=options.sign == "winding",
                             rt=rt)
        self.origin = np.zeros(4, np.float32)
        self.origin[:3] = (np.asarray(grid.origin) - centre) / self.unit
        self.h = np.float32(grid.voxel_size / self.unit)
        self.dims = np.array([nx, ny, nz, 0], np.int32)
        self.bricks = np.array([-(-nx // BRICK), -(-ny // BRICK), -(-nz // BRICK), 0], np.int32)
        self.n_bricks = int(self.bricks[0] * self.bricks[1] * self.bricks[2])
        self.wide = rt.to_device(self.bvh.wide)
        self.packets = rt.wrap(self.bvh.packets)  # the largest array (128 bytes a triangle): no second copy on a CPU
        # Tiles are slabs of whole brick layers, so rows along x and y lie inside one; the working set
        # on both sides is one tile's buffers.
        self.layer = int(self.bricks[0] * self.bricks[1])  # bricks per layer of bricks
        self.layers = max(1, min(tile_bricks or TILE_VOXELS // BRICK ** 3, self.n_bricks) // self.layer)
        if not tiles:  # a sparse bake (envbake.sparse) brings buffers of its own
            return
        cells = self.layers * self.layer
        self.brick_dist, self.brick_leaf = rt.empty(4 * cells), rt.empty(4 * cells)
        self.candidate_count = rt.empty(4 * cells)
        self.candidates = rt.empty(4 * CANDIDATES * cells)
        self.dist = rt.empty(4 * min(self.layers * BRICK, nz) * ny * nx)

    def tiles(self):
        """The tiles, top first: parity's z rows carry the crossings above a tile down to it."""
        layers = int(self.bricks[2])
        for bz in reversed(range(0, layers, self.layers)):
            yield _Tile(bz, min(self.layers, layers - bz), self.layer, int(self.dims[2]))

    def distances(self, tile: _Tile, slab: np.ndarray) -> None:
        """The tile's unsigned distances (in kernel units) into `slab`, its layers of the volume;
        the bricks' centre distances stay in brick_dist."""
        rt, start = self.rt, np.int32(tile.first_brick)
        groups = -(-int(self.bricks[0]) // 2) * -(-int(self.bricks[1]) // 2) * -(-tile.layers // 2)  # 2^3 bricks each
        rt.run_items("sdf_brick_distance", groups, self.wide, self.packets, self.origin, self.h, self.bricks, start,
                     np.int32(tile.bricks), self.brick_dist, self.brick_leaf, self.candidate_count, self.candidates)
        items = tile.bricks * SUBS_PER_BRICK  # a work-item: a 2^3 sub-brick's voxels
        chunk = CHUNK_ITEMS // SUB_VOXELS
        for offset in range(0, items, chunk):
            rt.run_items("sdf_voxel_distance", min(chunk, items - offset), self.wide, self.packets, self.origin,
                         self.h, self.dims, self.bricks, start, np.int32(offset), np.int32(items), np.int32(tile.z0),
                         self.brick_leaf, self.candidate_count, self.candidates, self.dist)
        rt.to_host(self.dist, out=slab)  # exactly the slab's bytes: the buffer's head

    def brick_distances(self, tile: _Tile) -> np.ndarray:
        """float32 (layers, by, bx): the distances from the tile's brick centres to the mesh."""
        shape = (tile.layers, int(self.bricks[1]), int(self.bricks[0]))
        return self.rt.to_host(self.brick_dist, shape, np.float32)


class _Unsigned:
    """--sign none: no voxel is inside."""

    def __init__(self, scene: _Scene, options: SdfOptions):
        pass

    def inside(self, tile: _Tile, distance: np.ndarray) -> None:
        return None


class _ParitySign:
    """--sign parity: inside where rays along at least two of x, y and z cross the surface an odd
    number of times on the way out (sdf_parity, on the BVH's binary parity tree)."""

    def __init__(self, scene: _Scene, options: SdfOptions):
        rt, bvh = scene.rt, scene.bvh
        self.scene = scene
        self.tree = (rt.to_device(bvh.triangles), rt.to_device(bvh.bounds), rt.to_device(bvh.leaf_start),
                     np.int32(bvh.leaf_base))
        nx, ny = int(scene.dims[0]), int(scene.dims[1])
        self.carry = rt.to_device(np.zeros(nx * ny, np.uint8), writable=True)  # z rows: parity of the tiles above

    def inside(self, tile: _Tile, distance: np.ndarray) -> np.ndarray:
        s, rt = self.scene, self.scene.rt
        nx, ny = int(s.dims[0]), int(s.dims[1])
        depth = tile.z1 - tile.z0
        bits = rt.to_device(np.zeros(depth * ny * nx, np.uint8), writable=True)  # the kernel flips its bits
        for axis in range(3):
            rows = (ny * depth, nx * depth, nx * ny)[axis]
            rt.run_items("sdf_parity", rows, *self.tree, s.origin, s.h, s.dims, np.int32(axis), np.int32(tile.z0),
                         np.int32(depth), self.carry, bits)
        b = rt.to_host(bits, (depth, ny, nx), np.uint8)
        return ((b & 1) + ((b >> 1) & 1) + ((b >> 2) & 1)) >= 2


@dataclass(frozen=True)
class MeshExtent:
    """What the memory model reads of a mesh read: its bounds and triangle count (stages.check_memory),
    and for a sparse bake its surface area (mesh_area)."""
    bounds: np.ndarray   # (2, 3): the bounds' min and max corners
    triangles: int
    area: float | None = None

    def dims(self, options: SdfOptions) -> tuple[int, int, int]:
        return make_grid(self.bounds, options).dims

    def area_voxels(self, options: SdfOptions) -> float | None:
        """The surface area in voxels (squared voxel sizes) at `options`' grid, if known."""
        return None if self.area is None else self.area / make_grid(self.bounds, options).voxel_size ** 2


def mesh_area(mesh: Mesh, chunk: int = 1 << 18) -> float:
    """The mesh's surface area (mesh units squared), a slab of triangles at a time."""
    total = 0.0
    for start in range(0, len(mesh.faces), chunk):
        t = mesh.vertices[mesh.faces[start:start + chunk]]
        total += 0.5 * float(np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())
    return total


@dataclass(frozen=True)
class _Tile:
    """A slab of whole brick layers: bricks bz .. bz + layers - 1 along z, voxel layers z0 .. z1 - 1."""
    bz: int
    layers: int
    layer: int  # bricks per brick layer
    nz: int

    @property
    def first_brick(self) -> int:
        return self.bz * self.layer

    @property
    def bricks(self) -> int:
        return self.layers * self.layer

    @property
    def z0(self) -> int:
        return self.bz * BRICK

    @property
    def z1(self) -> int:
        return min((self.bz + self.layers) * BRICK, self.nz)


def _check_float32(grid: Grid, name) -> None:
    """InputError unless the grid's distances (up to its diagonal) and its voxel size are normal
    float32 numbers: the volume is float32 in mesh units."""
    diagonal = float(np.linalg.norm(np.asarray(grid.dims, np.float64) * grid.voxel_size))
    if not diagonal <= FLOAT32_MAX:
        raise InputError(name, f"the grid spans {diagonal:.3g} mesh units, beyond float32 "
                               f"({FLOAT32_MAX:.3g}); scale the mesh down")
    tiny = FLOAT_RANGE["r32f"][1]
    if grid.voxel_size < tiny:
        raise InputError(name, f"the voxel size {grid.voxel_size:.3g} is below float32's smallest normal "
                               f"number ({tiny:.3g}); scale the mesh up")


def _power_of_two_below(x: float) -> float:
    """The largest power of two <= x (x > 0)."""
    return math.ldexp(1.0, math.frexp(x)[1] - 1)


class _WindingSign:
    """--sign winding: inside where |w| > 0.5, summing as few winding numbers as it can.

    w is harmonic away from the surface, so a cell the surface cannot reach whose eight corners all
    agree by more than WINDING_MARGIN takes their answer: first each brick whose centre is farther
    from the mesh than its half diagonal plus a voxel, then each 2^3-voxel sub-brick of the bricks
    left, with the same rule (its centre's distance bounded below by its voxels' exact distances,
    less half a voxel diagonal), its corners summed only where needed. Every other voxel sums its
    own winding number. Corners are points of grid-wide lattices (a tile's top corners are its upper
    neighbour's bottom ones, summed again the same way), so the answer does not depend on the tiling.
    """

    def __init__(self, scene: _Scene, options: SdfOptions):
        self.scene = scene
        self.expand = scene.rt.to_device(scene.bvh.expansion)
        self.beta = np.float32(options.beta)

    def inside(self, tile: _Tile, distance: np.ndarray) -> np.ndarray:
        """bool (z1 - z0, ny, nx): the tile's inside flags; `distance`: its unsigned distances."""
        s = self.scene
        nx, ny = int(s.dims[0]), int(s.dims[1])
        origin, h = s.origin, s.h
        brick_dist = s.brick_distances(tile)
        clear = _brick_clear(brick_dist, h)
        coarse = self._corners(clear, origin, BRICK * h, tile.bz)
        state = np.where(clear, _corner_vote(coarse), -1)  # per brick: 1 inside, 0 outside, -1 open

        depth = tile.z1 - tile.z0
        sub = (-(-depth // 2), -(-ny // 2), -(-nx // 2))  # the tile's sub-bricks (z0 is even)
        nearest = np.full((2 * sub[0], 2 * sub[1], 2 * sub[2]), -np.inf, np.float32)
        nearest[:depth, :ny, :nx] = distance
        nearest = np.maximum(nearest[0::2], nearest[1::2])  # pairwise: numpy's multi-axis max is slow
        nearest = np.maximum(nearest[:, 0::2], nearest[:, 1::2])
        nearest = np.maximum(nearest[:, :, 0::2], nearest[:, :, 1::2])
        open_brick = _expand(state, 2, sub) < 0
        sub_clear = open_brick & _sub_clear(nearest, h)
        fine = self._corners(sub_clear, origin, 2 * h, tile.z0 // 2)
        sub_state = np.where(sub_clear, _corner_vote(fine), -1)

        voxel_state = _expand(state, BRICK, (depth, ny, nx))
        voxel_state = np.where(voxel_state < 0, _expand(sub_state, 2, (depth, ny, nx)), voxel_state)
        # the voxels neither decides sum their own winding numbers
        rest = voxel_state < 0
        own = self._sum(_voxel_base(origin, h), h, rest, tile.z0)
        return np.where(rest, np.abs(own) > 0.5, voxel_state == 1)

    def _corners(self, cells, base, spacing, z_offset):
        """The corner lattice (cells + 1 per axis) with w summed at the corners of the `cells` set
        (NaN elsewhere: those cells are not decided by their corners)."""
        lattice = (cells.shape[0] + 1, cells.shape[1] + 1, cells.shape[2] + 1)
        needed = np.zeros(lattice, bool)
        for dz, dy, dx in np.ndindex(2, 2, 2):
            needed[dz:dz + cells.shape[0], dy:dy + cells.shape[1], dx:dx + cells.shape[2]] |= cells
        return np.where(needed, self._sum(base, spacing, needed, z_offset), np.float32(np.nan))

    def _sum(self, base, spacing, needed, z_offset):
        """Winding numbers at the lattice points base + (x, y, z_offset + z) * spacing where `needed`
        (z, y, x) is set (0 elsewhere), summed by the 2^3 blocks of points that hold any
        (sdf_winding_blocks: a block's points walk the tree together)."""
        s, rt = self.scene, self.scene.rt
        shape = needed.shape
        padded = np.zeros(tuple(n + n % 2 for n in shape), bool)
        padded[:shape[0], :shape[1], :shape[2]] = needed
        bits = np.zeros(tuple(n // 2 for n in padded.shape), np.uint8)  # per block, its points
        for dz, dy, dx in np.ndindex(2, 2, 2):
            bits |= padded[dz::2, dy::2, dx::2].view(np.uint8) << np.uint8(dx + 2 * dy + 4 * dz)
        bits = bits.reshape(-1)
        index = np.flatnonzero(bits).astype(np.int32)
        w = np.zeros(shape, np.float32)
        if len(index):
            out = rt.to_device(w, writable=True)
            device_index, device_mask = rt.to_device(index), rt.to_device(bits[index])
            lattice = np.array([shape[2], shape[1], shape[0], 0], np.int32)
            chunk = CHUNK_ITEMS // SUB_VOXELS  # 2^3 points a work-item
            for start in range(0, len(index), chunk):
                count = min(chunk, len(index) - start)
                rt.run_items("sdf_winding_blocks", count, s.wide, self.expand, s.packets, self.beta, base,
                             np.float32(spacing), lattice, np.int32(z_offset), np.int32(start), np.int32(len(index)),
                             device_index, device_mask, out)
            rt.to_host(out, out=w)
        return w


_SIGNS = {"winding": _WindingSign, "parity": _ParitySign, "none": _Unsigned}


def _brick_clear(brick_dist, h):
    """Bricks (centre distances, kernel units) the surface cannot reach: their corners vote."""
    return brick_dist > np.float32((BRICK * math.sqrt(3.0) / 2.0 + 1.0) * h)


def _sub_clear(nearest, h):
    """Sub-bricks (their voxels' largest distance) the surface cannot reach: their corners vote."""
    return nearest - math.sqrt(3.0) / 2.0 * h > (math.sqrt(3.0) + 1.0) * h


def _voxel_base(origin, h):
    """The lattice base of voxel centres (the winding numbers of voxels that sum their own)."""
    return origin + np.array([0.5, 0.5, 0.5, 0.0], np.float32) * h


def _vote_masks(w):
    """(inside, outside): where |w| clears 0.5 by the margin, up and down."""
    a = np.abs(w)
    margin = np.float32(WINDING_MARGIN)
    return a > np.float32(0.5) + margin, a < np.float32(0.5) - margin


def _corner_vote(w):
    """Per cell of a corner lattice w (z, y, x): 1 if all 8 corners have |w| > 0.5 + margin, 0 if
    all have |w| < 0.5 - margin, else -1 (NaN corners never agree)."""
    votes = []
    for m in _vote_masks(w):
        every = np.ones(tuple(n - 1 for n in w.shape), bool)
        for dz, dy, dx in np.ndindex(2, 2, 2):
            every &= m[dz:dz + every.shape[0], dy:dy + every.shape[1], dx:dx + every.shape[2]]
        votes.append(every)
    return np.where(votes[0], 1, np.where(votes[1], 0, -1)).astype(np.int8)


def _expand(cells, factor, shape):
    """Per-cell values repeated factor times along each axis, cropped to shape (z, y, x)."""
    out = cells.repeat(factor, axis=0).repeat(factor, axis=1).repeat(factor, axis=2)
    return out[:shape[0], :shape[1], :shape[2]]


def grid_for(mesh: Mesh, options: SdfOptions) -> Grid:
    """The grid bake() samples `mesh` on; raises before any work for one too large or beyond float32."""
    grid = make_grid(used_points(mesh), options)
    nx, ny, nz = grid.dims
    voxels = nx * ny * nz
    if voxels > options.max_voxels:
        raise OptionError(f"the grid {nx} x {ny} x {nz} = {voxels:,} voxels exceeds --max-voxels "
                          f"{options.max_voxels:,}; it would need {voxels * BYTES_PER_VOXEL / 2**30:.1f} GiB")
    _check_float32(grid, mesh.name)
    return grid


def used_points(mesh: Mesh) -> np.ndarray:
    """The vertices the faces use (InputError where they reach beyond COORDINATE_LIMIT)."""
    points = mesh.vertices[np.bincount(mesh.faces.reshape(-1), minlength=len(mesh.vertices)) > 0]
    reach = float(np.abs(points).max())
    if reach > COORDINATE_LIMIT:  # before make_grid, whose sums could overflow
        raise InputError(mesh.name, f"coordinates reach {reach:.3g}; beyond {COORDINATE_LIMIT:.3g} the "
                                    f"grid's float32 distances could overflow: scale the mesh down")
    return points


def make_grid(points, options: SdfOptions) -> Grid:
    """The voxel grid around `points`: N (or H-sized) cubic voxels, P of padding, mesh centred."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = hi - lo
    p = options.padding
    if options.voxel_size is not None:
        h = float(options.voxel_size)
    else:
        longest = float(extent.max())
        h = longest / (options.resolution - 2 * p) if longest > 0 else 1.0
    inner = np.maximum(1, np.ceil(extent / h - 1e-9)).astype(np.int64)
    dims = inner + 2 * p
    origin = 0.5 * (lo + hi) - 0.5 * dims * h
    return Grid(tuple(int(d) for d in dims), tuple(float(o) for o in origin), h,
                tuple(float(v) for v in lo), tuple(float(v) for v in hi))


def _encode(volume, fmt: str, h: float, name="mesh"):
    """Volume as stored, and how to decode it: distance = value * scale + bias (mesh units).

    r8 maps ±4 voxels to 0..1. A float format stores mesh units (scale 1) where they fit it (see
    FLOAT_RANGE: r16f holds ±65504 and is normal from 2^-14 up); elsewhere it stores units of a
    power of two (scale: the one at or below the voxel size, so values count voxels roughly),
    which an engine multiplies back exactly. Only a grid too long for r16f even in voxels is refused.
    """
    decode = "distance = value * scale + bias"
    if fmt == "r8":
        scale = 2.0 * R8_BAND_VOXELS * h
        bias = -R8_BAND_VOXELS * h
        return (volume - bias) / scale, {"type": "unorm8", "scale": scale, "bias": bias, "decode": decode,
                                         "band_voxels": R8_BAND_VOXELS}
    largest, smallest = FLOAT_RANGE[fmt]
    reach = max(-float(volume.min()), float(volume.max()))  # no |volume| temporary (the size of the volume)
    scale = 1.0
    if reach > largest or h < smallest:
        scale = _power_of_two_below(h)
        if reach / scale > largest:
            raise OptionError(f"{name}: distances up to {reach / h:.0f} voxels do not fit {fmt} "
                              f"(at most {largest:g}); use --format r32f")
        volume = volume / np.float32(scale)
    return volume, {"type": "float16" if fmt == "r16f" else "float32", "scale": scale, "bias": 0.0,
                    "decode": decode}


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"
