"""sdf: triangle mesh → 3D signed distance volume (exact distances, winding-number sign).

    import envbake.sdf as sdf
    result = sdf.sdf("bunny.obj", "bunny_sdf.ktx2", sdf.SdfOptions(resolution=128))
    volume, grid = sdf.bake(sdf.load_mesh("bunny.obj"), sdf.SDF_DEFAULTS)   # float32 (nz, ny, nx)

Samples sit at voxel centres: voxel (i, j, k) is at grid.origin + (i + 0.5, j + 0.5, k + 0.5) * H,
x fastest in memory. Values are in mesh units, negative inside. Each distance is the exact distance
to the nearest triangle, found by a BVH search (built once here in numpy, searched in kernels/sdf.cl)
that starts from the bound d(brick centre) + |voxel - brick centre|, so the cost follows the
surface, not triangles × voxels. The sign is the generalised winding number (Jacobson 2013; inside
where |w| > 0.5), summed with Barill et al.'s (2018) far-field expansion, so holes, open lids and
flipped parts still get a sensible inside; `parity` counts ray crossings along x, y and z and takes
the majority; `none` leaves the distance unsigned.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__, runtime
from .errors import OptionError
from .fileio import write_bytes, write_json
from .formats import encode
from .mesh import Mesh, load_mesh
from .texture import Texture

log = logging.getLogger("envbake")
Progress = Callable[[int, int], None]  # (done, total) in work units

FORMATS = ("r16f", "r32f", "r8")
SIGN_METHODS = ("winding", "parity", "none")
CONTAINERS = ("ktx2", "dds", "raw")


@dataclass(frozen=True)
class SdfOptions:
    resolution: int = 64
    """N: voxels along the longest axis of the padded bounds (ignored when voxel_size is set)."""
    voxel_size: float | None = None
    """H: voxel edge in mesh units; overrides resolution."""
    padding: int = 2
    """P: empty voxels added on every side of the mesh's bounds."""
    format: str = "r16f"
    """r16f, r32f, or r8 (a ±4-voxel band remapped to 0..1; scale and bias in the sidecar)."""
    sign: str = "winding"
    """winding (generalised winding number, robust to holes), parity (ray crossings) or none."""
    container: str | None = None
    """ktx2, dds or raw (little-endian array); default: from the output's extension (else ktx2)."""
    max_voxels: int = 512 ** 3
    """Refuse grids with more voxels than this (an OptionError naming the memory needed)."""
    beta: float = 2.0
    """Winding-number accuracy: a BVH node is summed by its expansion beyond beta × its radius."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""


SDF_DEFAULTS = SdfOptions()

BRICK = 4            # must match kernels/sdf.cl
LEAF_SIZE = 8        # triangles per BVH leaf, at most (leaves hold LEAF_SIZE/2 .. LEAF_SIZE)
WIDTH = 8            # children per wide node and triangles per leaf packet: one float8 (kernels/sdf.cl)
NODE_FIELDS = 16     # float8 per wide node, must match kernels/sdf.cl
PACKET_FIELDS = 32   # float8 per leaf packet (30 used), must match kernels/sdf.cl
CYLINDER_LEVELS = 7  # lowest BVH levels that also get a cylinder bound (leaves to ~512 triangles)
R8_BAND_VOXELS = 4.0
WINDING_MARGIN = 0.1  # corners must clear 0.5 by this much to decide a whole brick
BYTES_PER_VOXEL = 12  # distance + winding/parity on the device, plus the float32 volume on the host
CHUNK_ITEMS = 1 << 18  # work-items per launch: progress steps, and short enough for GPU watchdogs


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
    volume: np.ndarray
    grid: Grid
    manifest: dict = field(default_factory=dict)


def sdf(mesh_path, output, options: SdfOptions = SDF_DEFAULTS, progress: Progress | None = None) -> SdfResult:
    """Load `mesh_path`, bake its signed distance volume and write it to `output` plus `output`.json."""
    check_options(options)
    container = _container(output, options.container)
    mesh = mesh_path if isinstance(mesh_path, Mesh) else load_mesh(mesh_path)
    report = mesh.report
    log.info(f"sdf: {report['triangles']} triangles, watertight: {_yes(report['watertight'])}, "
             f"winding consistent: {_yes(report['winding_consistent'])}, "
             f"degenerate faces skipped: {report['degenerate_skipped']}")
    if not report["watertight"]:
        log.warning(f"sdf: {mesh_path}: the mesh is not watertight ({report['open_edges']} open edges); "
                    f"the {options.sign} sign is a best guess there")
    volume, grid = bake(mesh, options, progress)
    encoded, encoding = _encode(volume, options.format, grid.voxel_size)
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
        "mesh": {"source": Path(str(mesh_path)).name if not isinstance(mesh_path, Mesh) else None,
                 "triangles": report["triangles"], "watertight": report["watertight"],
                 "winding_consistent": report["winding_consistent"],
                 "degenerate_skipped": report["degenerate_skipped"], "open_edges": report["open_edges"]},
    }
    path = Path(output)
    if container == "raw":
        data = encode(options.format, encoded[..., None])
        write_bytes(path, data)
        write_json(path.with_name(path.name + ".json"), {
            "envbake_version": __version__, **manifest, "file": path.name, "container": "raw",
            "layout": "little-endian, x fastest, then y, then z, no header"})
    else:
        from . import containers
        texture = Texture("3d", [encoded[..., None]], options.format)
        containers.write(path, texture, container=container, manifest=manifest)
    return SdfResult(path, volume, grid, manifest)


def check_options(options: SdfOptions) -> None:
    if options.format not in FORMATS:
        raise OptionError(f"--format must be one of {', '.join(FORMATS)}, not '{options.format}'")
    if options.sign not in SIGN_METHODS:
        raise OptionError(f"--sign must be one of {', '.join(SIGN_METHODS)}, not '{options.sign}'")
    if options.container is not None and options.container not in CONTAINERS:
        raise OptionError(f"--container must be one of {', '.join(CONTAINERS)}, not '{options.container}'")
    if options.padding < 0:
        raise OptionError(f"--padding must be 0 or more, not {options.padding}")
    if options.voxel_size is not None:
        if not (options.voxel_size > 0 and math.isfinite(options.voxel_size)):
            raise OptionError(f"--voxel-size must be a positive number, not {options.voxel_size}")
    elif options.resolution <= 2 * options.padding:
        raise OptionError(f"--resolution ({options.resolution}) must exceed twice the padding ({options.padding})")
    if not options.beta > 1.0:
        raise OptionError(f"beta must be above 1, not {options.beta}")


def bake(mesh, options: SdfOptions = SDF_DEFAULTS, progress: Progress | None = None):
    """Signed distance volume of `mesh` (a Mesh, or (vertices, faces)) -> (float32 (nz, ny, nx), Grid)."""
    check_options(options)
    if not isinstance(mesh, Mesh):
        from .mesh import from_arrays
        mesh = from_arrays(*mesh)
    grid = make_grid(mesh.vertices[np.unique(mesh.faces)], options)
    nx, ny, nz = grid.dims
    voxels = nx * ny * nz
    if voxels > options.max_voxels:
        raise OptionError(f"the grid {nx} x {ny} x {nz} = {voxels:,} voxels exceeds --max-voxels "
                          f"{options.max_voxels:,}; it would need {voxels * BYTES_PER_VOXEL / 2**30:.1f} GiB")
    # Work relative to the bounds' centre: float32 keeps its precision near the mesh.
    centre = 0.5 * (np.asarray(grid.bounds_min) + np.asarray(grid.bounds_max))
    bvh = build_bvh(mesh.vertices - centre, mesh.faces, winding=options.sign == "winding")
    rt = runtime.get(options.device)
    origin = np.zeros(4, np.float32)
    origin[:3] = np.asarray(grid.origin) - centre
    h = np.float32(grid.voxel_size)
    dims = np.array([nx, ny, nz, 0], np.int32)
    bricks = np.array([-(-nx // BRICK), -(-ny // BRICK), -(-nz // BRICK), 0], np.int32)
    n_bricks = int(bricks[0] * bricks[1] * bricks[2])
    items = n_bricks * BRICK ** 3

    tris = rt.to_device(bvh.triangles)
    wide = rt.to_device(bvh.wide)
    packets = rt.to_device(bvh.packets)
    leaf_start = rt.to_device(bvh.leaf_start)
    leaf_base = np.int32(bvh.leaf_base)
    signed = options.sign != "none"
    total = n_bricks + items + (items if signed else 0)
    done = 0

    def step(n):
        nonlocal done
        done += n
        if progress:
            rt.queue.finish()
            progress(done, total)

    brick_dist = rt.empty(4 * n_bricks)
    brick_leaf = rt.empty(4 * n_bricks)
    for start in range(0, n_bricks, CHUNK_ITEMS):
        count = min(CHUNK_ITEMS, n_bricks - start)
        rt.run("sdf_brick_distance", (count,), wide, packets, origin, h, bricks, np.int32(start),
               brick_dist, brick_leaf)
        step(count)
    dist = rt.empty(4 * voxels)
    for start in range(0, items, CHUNK_ITEMS):
        count = min(CHUNK_ITEMS, items - start)
        rt.run("sdf_voxel_distance", (count,), wide, packets, origin, h, dims, bricks, np.int32(start),
               brick_leaf, dist)
        step(count)
    volume = rt.to_host(dist, (nz, ny, nx), np.float32)

    if options.sign == "winding":
        expand = rt.to_device(bvh.expansion)
        beta = np.float32(options.beta)
        lattice = bricks + np.array([1, 1, 1, 0], np.int32)
        corners = int(lattice[0] * lattice[1] * lattice[2])
        corner_winding = rt.empty(4 * corners)
        for start in range(0, corners, CHUNK_ITEMS):
            count = min(CHUNK_ITEMS, corners - start)
            rt.run("sdf_winding_lattice", (count,), wide, expand, packets, beta, origin,
                   np.float32(BRICK * h), lattice, np.int32(start), corner_winding)
        flags = rt.empty(voxels)
        # A brick's corners lie BRICK*sqrt(3)/2 voxels from its centre; one voxel more keeps the
        # surface well outside the brick.
        clear_radius = np.float32((BRICK * math.sqrt(3.0) / 2.0 + 1.0) * h)
        for start in range(0, items, CHUNK_ITEMS):
            count = min(CHUNK_ITEMS, items - start)
            rt.run("sdf_winding", (count,), wide, expand, packets, beta, origin, h, dims,
                   bricks, np.int32(start), brick_dist, corner_winding, clear_radius,
                   np.float32(WINDING_MARGIN), flags)
            step(count)
        inside = rt.to_host(flags, (nz, ny, nx), np.uint8).view(bool)
    elif options.sign == "parity":
        box = rt.to_device(bvh.bounds)
        bits = rt.to_device(np.zeros(voxels, np.uint8))
        for axis in range(3):
            rows = voxels // int(dims[axis])
            rt.run("sdf_parity", (rows,), tris, box, leaf_start, leaf_base, origin, h, dims,
                   np.int32(axis), bits)
            step(items // 3 if axis < 2 else items - 2 * (items // 3))
        b = rt.to_host(bits, (nz, ny, nx), np.uint8)
        inside = ((b & 1) + ((b >> 1) & 1) + ((b >> 2) & 1)) >= 2
    else:
        inside = None
    if inside is not None:
        np.negative(volume, out=volume, where=inside)
    return volume, grid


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


@dataclass
class Bvh:
    triangles: np.ndarray   # float32 (F * 3, 4): corners in leaf order
    bounds: np.ndarray      # float32 (nodes * 2, 4): binary node box min, box max (parity)
    leaf_start: np.ndarray  # uint32 (leaves + 1,)
    leaf_base: int          # index of the first leaf node
    wide: np.ndarray        # float32 (wide nodes * NODE_FIELDS * WIDTH,): 8-wide nodes, see kernels/sdf.cl
    packets: np.ndarray     # float32 (leaves * PACKET_FIELDS * WIDTH,): each leaf's triangles, SoA
    expansion: np.ndarray | None  # float32 (wide nodes * 16 * WIDTH,): winding-number data, see kernels/sdf.cl


def build_bvh(vertices, faces, winding: bool = True) -> Bvh:
    """Complete binary BVH (each node's triangles split at the median along its longest axis),
    also read as an 8-wide tree for the distance search.

    Every node covers a contiguous run of the sorted triangles (node j of level l holds
    j*F >> l .. (j+1)*F >> l), so a level's split is one argsort, its boxes one numpy reduceat
    over the triangles, and a parent's expansion data the sum of its children's (no Python loop
    per node). The distance search uses every third level (8 children per node, their bounds side
    by side so one float8 test covers all) and leaves of at most 8 triangles stored as one packet.
    Wide children on the lowest CYLINDER_LEVELS levels are also bounded by a flat cylinder around
    their mean plane (centre, axis = area-weighted normal, radius, half height): far from a finely
    tessellated surface a box, fat across the surface, cannot tell the leaf under the query point
    from its neighbours, while a cylinder can.
    """
    corners = np.asarray(vertices, np.float64)[faces]  # (F, 3, 3)
    f = len(faces)
    depth = max(0, math.ceil(math.log2(f / LEAF_SIZE))) if f > LEAF_SIZE else 0
    corners = corners[_median_split_order((corners[:, 0] + corners[:, 1] + corners[:, 2]) / 3.0, depth)]
    leaves = 1 << depth
    nodes = 2 * leaves - 1
    tri_lo = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])
    tri_hi = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    centroids = (corners[:, 0] + corners[:, 1] + corners[:, 2]) / 3.0
    area_vec = 0.5 * np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = np.linalg.norm(area_vec, axis=1)
    bounds = np.zeros((nodes, 2, 4), np.float32)
    slack = 1e-6 * float(np.abs(corners).max() + 1.0)  # float32 rounding: keep bounds conservative
    child_levels, parent_levels = _wide_levels(depth)
    cylinders = {}

    level_area = level_a = level_centre = None
    for level in range(depth, -1, -1):
        n = 1 << level
        starts = (np.arange(n, dtype=np.int64) * f) >> level
        b = bounds[n - 1:2 * n - 1]
        b[:, 0, :3] = np.minimum.reduceat(tri_lo, starts, axis=0)
        b[:, 1, :3] = np.maximum.reduceat(tri_hi, starts, axis=0)
        if level == depth:
            level_area = np.add.reduceat(area, starts)
            level_a = np.add.reduceat(area_vec, starts, axis=0)
            level_centre = np.add.reduceat(area[:, None] * centroids, starts, axis=0) / np.maximum(level_area, 1e-300)[:, None]
        else:  # parents from their children: 2j+1, 2j+2 at the level below are pairs (2j, 2j+1)
            child_area = level_area.reshape(n, 2)
            level_centre = (child_area[..., None] * level_centre.reshape(n, 2, 3)).sum(axis=1) / np.maximum(child_area.sum(axis=1), 1e-300)[:, None]
            level_area = child_area.sum(axis=1)
            level_a = level_a.reshape(n, 2, 3).sum(axis=1)
        if level in child_levels and level > depth - CYLINDER_LEVELS:
            counts = np.diff(np.append(starts, f))
            length = np.linalg.norm(level_a, axis=1)
            axis = np.where(length[:, None] > 0, level_a / np.maximum(length, 1e-300)[:, None], [0.0, 0.0, 1.0])
            offset = corners - np.repeat(level_centre, counts, axis=0)[:, None, :]
            height = np.einsum("fkc,fc->fk", offset, np.repeat(axis, counts, axis=0))
            lateral = np.sqrt(np.maximum(np.einsum("fkc,fkc->fk", offset, offset) - height * height, 0.0))
            cylinders[level] = (level_centre, axis, np.maximum.reduceat(_max3(lateral), starts) + slack,
                                np.maximum.reduceat(_max3(np.abs(height)), starts) + slack)

    expansion = None
    if winding:
        expansion = _wide_expansion(_expansion(corners, centroids, area_vec, area, depth), depth,
                                    child_levels, parent_levels)
    leaf_start = ((np.arange(leaves + 1, dtype=np.int64) * f) >> depth).astype(np.uint32)
    wide = _wide_nodes(bounds, cylinders, depth, child_levels, parent_levels)
    packets = _packets(corners, leaf_start)
    triangles = np.zeros((f, 3, 4), np.float32)
    triangles[:, :, :3] = corners
    return Bvh(triangles.reshape(-1, 4), bounds.reshape(-1, 4), leaf_start, leaves - 1, wide, packets, expansion)


def _wide_levels(depth):
    """Binary levels read as the 8-wide tree: (levels of children, levels of their parents).

    The leaves' level and every third level above it; the root (level 0) has 2, 4 or 8 children.
    A single leaf (depth 0) gets a root whose one child it is.
    """
    children = list(range(depth, 0, -3))[::-1] or [0]
    return children, [0] + children[:-1]


def _wide_lanes(depth, child_levels, parent_levels):
    """(wide node slice, binary child nodes (n, lanes), their index within their level) per parent level."""
    offsets = np.cumsum([0] + [1 << p for p in parent_levels])
    for i, (p, c) in enumerate(zip(parent_levels, child_levels)):
        child = (np.arange(1 << p)[:, None] << (c - p)) + np.arange(1 << (c - p))[None, :]
        refs = ~child if c == depth else offsets[i + 1] + child
        yield slice(offsets[i], offsets[i + 1]), (1 << c) - 1 + child, child, refs


def _wide_nodes(bounds, cylinders, depth, child_levels, parent_levels):
    """8-wide nodes, NODE_FIELDS float8 each (lane k = child k): box min xyz, box max xyz, cylinder
    centre xyz, axis xyz, radius (-1: none), half height, child (int bits: wide node index, ~leaf,
    or 0 for an empty lane; the root is nobody's child)."""
    out = np.zeros((sum(1 << p for p in parent_levels), NODE_FIELDS, WIDTH), np.float32)
    out[:, 0:3], out[:, 3:6], out[:, 12] = np.inf, -np.inf, -1.0  # empty lanes: never entered
    for rows, node, child, refs in _wide_lanes(depth, child_levels, parent_levels):
        lanes = node.shape[1]
        o = out[rows, :, :lanes]
        o[:, 0:3] = bounds[node, 0, :3].transpose(0, 2, 1)
        o[:, 3:6] = bounds[node, 1, :3].transpose(0, 2, 1)
        level = int(math.log2(node[0, 0] + 1))
        if level in cylinders:
            centre, axis, radius, half = cylinders[level]
            o[:, 6:9] = centre[child].transpose(0, 2, 1)
            o[:, 9:12] = axis[child].transpose(0, 2, 1)
            o[:, 12], o[:, 13] = radius[child], half[child]
        out[rows, 14, :lanes].view(np.int32)[:] = refs
    return out.reshape(-1)


def _wide_expansion(expansion, depth, child_levels, parent_levels):
    """The binary nodes' expansion records (16 floats, see _expansion) laid out lane by lane like
    _wide_nodes: 16 float8 per wide node; empty lanes are zero (the kernel skips them by child 0)."""
    out = np.zeros((sum(1 << p for p in parent_levels), 16, WIDTH), np.float32)
    flat = expansion.reshape(len(expansion), 16)
    for rows, node, _, _ in _wide_lanes(depth, child_levels, parent_levels):
        out[rows, :, :node.shape[1]] = flat[node].transpose(0, 2, 1)
    return out.reshape(-1)


def _packets(corners, leaf_start):
    """Each leaf's triangles as PACKET_FIELDS float8 (lane k = triangle k; short leaves repeat their
    first triangle): a, ab, ac, bc, 1/|ab|^2, 1/|ac|^2, 1/|bc|^2, unit normal n, the in-plane edge
    normals n x ab, n x bc, n x ca, the offsets ab.(n x bc), ac.(n x ca) of the inside test, and
    1 for a real triangle, 0 for a repeat.
    Derived in float64, so a sliver's normal is as good as its corners."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac, bc = b - a, c - a, c - b
    n = np.cross(ab, ac)
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    m_ab, m_bc, m_ca = np.cross(n, ab), np.cross(n, bc), np.cross(n, -ac)
    inv = [1.0 / np.maximum(np.einsum("fc,fc->f", e, e), 1e-300)[:, None] for e in (ab, ac, bc)]
    fields = np.concatenate([a, ab, ac, bc, *inv, n, m_ab, m_bc, m_ca,
                             np.einsum("fc,fc->f", ab, m_bc)[:, None], np.einsum("fc,fc->f", ac, m_ca)[:, None]],
                            axis=1)  # (F, 29)
    start = leaf_start[:-1].astype(np.int64)
    count = np.diff(leaf_start.astype(np.int64))
    lane = start[:, None] + np.minimum(np.arange(WIDTH)[None, :], count[:, None] - 1)  # (leaves, 8)
    out = np.zeros((len(start), PACKET_FIELDS, WIDTH), np.float32)
    out[:, :fields.shape[1]] = fields[lane].transpose(0, 2, 1)
    out[:, fields.shape[1]] = np.arange(WIDTH)[None, :] < count[:, None]  # 1: a real triangle (winding sum)
    return out.reshape(-1)


def _expansion(corners, centroids, area_vec, area, depth):
    """Per node: expansion centre (area-weighted centroid), radius, area vector, first moment.

    A parent sums its children's areas, area vectors and moments S = sum a_t c_t^T
    (M = S - A centre^T); the radius is measured on every level (a bound built from the
    children's radii grows loose toward the root, and the root's radius gates every query).
    """
    f = len(corners)
    leaves = 1 << depth
    expansion = np.zeros((2 * leaves - 1, 4, 4), np.float32)
    starts = (np.arange(leaves, dtype=np.int64) * f) >> depth
    node_area = np.add.reduceat(area, starts)
    a_sum = np.add.reduceat(area_vec, starts, axis=0)
    centre = np.add.reduceat(area[:, None] * centroids, starts, axis=0) / np.maximum(node_area, 1e-300)[:, None]
    s_sum = np.add.reduceat((area_vec[:, :, None] * centroids[:, None, :]).reshape(f, 9), starts, axis=0)
    for level in range(depth, -1, -1):
        n = 1 << level
        if level < depth:
            child_area = node_area.reshape(n, 2)
            child_centre = centre.reshape(n, 2, 3)
            node_area = child_area.sum(axis=1)
            centre = (child_area[..., None] * child_centre).sum(axis=1) / np.maximum(node_area, 1e-300)[:, None]
            a_sum = a_sum.reshape(n, 2, 3).sum(axis=1)
            s_sum = s_sum.reshape(n, 2, 9).sum(axis=1)
        starts = (np.arange(n, dtype=np.int64) * f) >> level
        offset = corners - np.repeat(centre, np.diff(np.append(starts, f)), axis=0)[:, None, :]
        radius = np.sqrt(np.maximum.reduceat(_max3(np.einsum("fkc,fkc->fk", offset, offset)), starts))
        m = s_sum - (a_sum[:, :, None] * centre[:, None, :]).reshape(n, 9)
        e = expansion[n - 1:2 * n - 1]
        e[:, 0, :3], e[:, 0, 3] = centre, radius
        e[:, 1, :3], e[:, 1, 3] = a_sum, m[:, 0] + m[:, 4] + m[:, 8]
        e[:, 2], e[:, 3] = m[:, 0:4], m[:, 4:8]
    return expansion


# -- helpers -------------------------------------------------------------------------------------

def _max3(a):
    """Row maximum of an (F, 3) array (numpy's reduction over a length-3 axis is slow)."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def _median_split_order(centroids, depth):
    """Triangle order of a top-down median split along each node's longest centroid extent."""
    f = len(centroids)
    order = np.arange(f)
    for level in range(depth):
        n = 1 << level
        starts = (np.arange(n, dtype=np.int64) * f) >> level
        node = np.repeat(np.arange(n), np.diff(np.append(starts, f)))
        c = centroids[order]
        lo, hi = np.minimum.reduceat(c, starts, axis=0), np.maximum.reduceat(c, starts, axis=0)
        axis = np.argmax(hi - lo, axis=1)[node]
        key = (c[np.arange(f), axis] - lo[node, axis]) / np.maximum((hi - lo)[node, axis], 1e-300)
        # node index + position in [0, 1) along its axis: one stable sort splits every node at once
        order = order[np.argsort(node + np.minimum(key, 0.999999), kind="stable")]
    return order


def _encode(volume, fmt: str, h: float):
    """Volume as stored: r8 maps ±4 voxels to 0..1 (d = value * scale + bias)."""
    if fmt == "r8":
        scale = 2.0 * R8_BAND_VOXELS * h
        bias = -R8_BAND_VOXELS * h
        return (volume - bias) / scale, {"type": "unorm8", "scale": scale, "bias": bias,
                                         "decode": "distance = value * scale + bias",
                                         "band_voxels": R8_BAND_VOXELS}
    return volume, {"type": "float16" if fmt == "r16f" else "float32", "scale": 1.0, "bias": 0.0}


def _container(output, container):
    if container:
        return container
    ext = Path(output).suffix.lower()
    return {".dds": "dds", ".raw": "raw", ".bin": "raw"}.get(ext, "ktx2")


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"
