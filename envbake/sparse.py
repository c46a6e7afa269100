"""sparse: a mesh's narrow band baked directly, exact where it is stored and a sign elsewhere.

    grid = envbake.sparse.grid_for(mesh, options, stride=8, half_width=3.0)
    band = envbake.sparse.bake_band(mesh, options, stride=8, half_width=3.0, grid=grid)

The result equals envbake.band.from_dense(envbake.sdf.bake(mesh, options, grid=grid)[0], grid, ...)
bit for bit (values and every block's sign), at the cost of the band, not of the grid:

1. Blocks are classified on an octree of cells (whole blocks at level 0, 2^k blocks a side at level
   k): a cell whose centre lies farther from the mesh than its samples' half diagonal plus the band
   holds no band sample. Such a cell takes the sign its corners' winding numbers agree on (w is
   harmonic away from the surface; a wider margin than the dense bake's, so where the two could
   differ the cell goes down a level); cells that may hold the band, or whose corners disagree,
   are split. What is left at level 0 are the candidate blocks and a few far blocks near a turn
   of the sign (across a hole), whose first sample is baked as below.
2. The candidate blocks' bricks (4^3 voxels, envbake.sdf's) are baked as the dense bake bakes
   them, in the groups of 2^3 bricks its tiles make: the bricks' centre distances and candidate
   leaves (sdf_brick_groups), their voxels' exact distances (sdf_voxel_distance_list), and the
   dense bake's sign chain (_WindingSign) on them: a brick's corner vote, its sub-bricks', the
   winding number of each voxel neither decides (sdf_winding_points at the same lattice points).
3. The blocks with a sample within the band keep all their samples; every block keeps its sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import memory, sdf
from .band import Band, blocks_for, padded_dims
from .errors import OptionError
from .mesh import Mesh
from .options import SdfOptions, check_sdf

MAX_AXIS = 2048          # voxels along the longest axis of a sparse grid, before whole blocks
SLACK = 0.05             # voxels: the cell tests' allowance for float32 rounding in a distance
CELL_MARGIN = 0.2        # a cell's corners must clear 0.5 by this much (the dense bake's: 0.1)
BRICK_REACH = 1.5 * math.sqrt(3.0)  # voxels from a brick's centre to its farthest voxel centre
CELL_CLEARANCE = 1.0 + math.sqrt(3.0) / 2.0  # voxels from the samples' box to the surface, at least
TOP_CELLS = 16           # cells along each axis, at most, at the octree's top
CHUNK_BRICKS = memory.SPARSE_CHUNK_BRICKS  # bricks baked together (their working set: memory.SPARSE_CHUNK)
LAUNCH_POINTS = sdf.CHUNK_ITEMS  # points a launch of the point kernels, at most (GPU watchdogs)
CLASSIFY_CELLS = 1 << 16  # cells tested together (their temporaries: about 20 MiB)
LOOKUP_LIMIT = 1 << 24   # bricks a chunk's lookup table may span (its bytes: 8 apiece)
LAUNCH_GROUPS = 1 << 13  # brick groups a launch of sdf_brick_groups, at most
DEFAULT_BAND = {8: 3.0, 7: 4.0}  # OpenVDB's half-width; UE5-like bricks'
GROUP = 8                # bricks a group of sdf_brick_groups (2^3): must match kernels/sdf.cl
CORNERS = np.array([(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)], np.int64)  # (8, 3): x, y, z


def default_band(options: SdfOptions, stride: int) -> float:
    """The band's half-width in voxels: options.band, else OpenVDB's 3 (stride 8) or 4 (bricks)."""
    return float(options.band) if options.band is not None else DEFAULT_BAND.get(stride, 4.0)


def grid_for(mesh: Mesh, options: SdfOptions, stride: int = 8, half_width: float | None = None,
             size: int = 8) -> sdf.Grid:
    """The sparse bake's grid: as envbake.sdf's (--resolution N along the longest axis, or the voxel
    size) with padding of at least the band, so that every band voxel lies inside, then grown to
    whole blocks on its far side: a dense bake at that padding samples the same points. Refuses
    (OptionError) more than MAX_AXIS voxels along an axis; --max-voxels, the dense bake's limit,
    does not apply."""
    half_width = default_band(options, stride) if half_width is None else float(half_width)
    points = sdf.used_points(mesh)
    padding = max(options.padding, math.ceil(half_width))
    if options.voxel_size is None and options.resolution <= 2 * padding:
        raise OptionError(f"--resolution ({options.resolution}) must exceed twice the padding ({padding}: "
                          f"at least the band)")
    base = sdf.make_grid(points, replace(options, padding=padding))
    if max(base.dims) > MAX_AXIS:
        raise OptionError(f"the grid {' x '.join(map(str, base.dims))} exceeds {MAX_AXIS} voxels along an axis, "
                          f"the most a sparse bake takes")
    grid = replace(base, dims=tuple(int(d) for d in padded_dims(base.dims, stride, size)))
    sdf._check_float32(grid, mesh.name)
    return grid


def estimate(mesh: Mesh, options: SdfOptions, stride: int = 8, half_width: float | None = None,
             grid: sdf.Grid | None = None):
    """bake_band's peak memory (envbake.memory.sparse_estimate), from the grid, the triangles and
    the mesh's surface area."""
    half_width = default_band(options, stride) if half_width is None else float(half_width)
    grid = grid or grid_for(mesh, options, stride, half_width)
    area = sdf.mesh_area(mesh) / grid.voxel_size ** 2
    return memory.sparse_estimate(grid.dims, len(mesh.faces), max(grid.dims), half_width, stride, area)


def bake_band(mesh, options: SdfOptions, stride: int = 8, half_width: float | None = None,
              grid: sdf.Grid | None = None, progress=None, size: int = 8) -> Band:
    """The narrow band of `mesh` (a Mesh, or (vertices, faces)) on `grid` (grid_for's by default):
    from_dense's Band of the dense bake on the same grid, computed for the band only. `progress(done,
    total)` counts blocks baked. --sign parity is refused (its rays cross the whole grid)."""
    check_sdf(options)
    if options.sign == "parity":
        raise OptionError("a sparse bake takes --sign winding or none, not parity")
    if size != 8 or stride not in (7, 8):
        raise ValueError(f"blocks of 8 samples at stride 7 or 8, not {size} at {stride}")
    if not isinstance(mesh, Mesh):
        from .mesh import from_arrays
        mesh = from_arrays(*mesh)
    half_width = default_band(options, stride) if half_width is None else float(half_width)
    grid = grid or grid_for(mesh, options, stride, half_width, size)
    blocks = blocks_for(grid.dims, stride, size)
    scene = sdf._Scene(mesh, grid, options, None, tiles=False)
    baker = _Baker(scene, options, stride, half_width)
    candidates, chain, inside = baker.classify(blocks)
    # the band is among the candidates: room for them all, then shrunk in place (no second copy)
    coords = np.empty((len(candidates), 3), np.int32)
    values = np.empty((len(candidates), size, size, size), np.float32)
    total, done, kept = len(candidates) + len(chain), 0, 0
    limit = np.float32(half_width * grid.voxel_size)
    for part, whole in ((candidates, True), (chain, False)):
        for chunk in _chunks(part, stride, CHUNK_BRICKS):
            firsts, maybe, samples = baker.blocks(chunk, whole)
            inside[chunk[:, 2], chunk[:, 1], chunk[:, 0]] = firsts < 0
            near = np.flatnonzero((np.abs(samples) < limit).any(axis=(1, 2, 3)))
            coords[kept:kept + len(near)] = chunk[maybe[near]]
            values[kept:kept + len(near)] = samples[near]
            kept += len(near)
            done += len(chunk)
            if progress:
                progress(done, total)
    coords.resize((kept, 3), refcheck=False)
    values.resize((kept, size, size, size), refcheck=False)
    return Band(grid, half_width, stride, size, coords, values, inside)


def _chunks(blocks: np.ndarray, stride: int, bricks: int):
    """Consecutive runs of `blocks` of about `bricks` bricks each."""
    per_block = memory.SPARSE_BLOCK_BRICKS[stride]  # stride 7: 27 at most, about (7 / 4)^3 once shared
    step = max(1, bricks // per_block)
    for start in range(0, len(blocks), step):
        yield blocks[start:start + step]


class _Baker:
    """One sparse bake's work on the device, in the dense bake's frame (envbake.sdf._Scene)."""

    def __init__(self, scene, options: SdfOptions, stride: int, half_width: float):
        self.scene, self.rt, self.stride = scene, scene.rt, stride
        self.winding = options.sign == "winding"
        self.beta = np.float32(options.beta)
        self.expand = scene.rt.to_device(scene.bvh.expansion) if self.winding else None
        self.h = scene.h  # the voxel size in kernel units
        self.limit = half_width * float(self.h)  # the band's edge in kernel units

    # -- device calls ------------------------------------------------------------------------
    def _points(self, name, coords, base, spacing, *head):
        """float32 (n,): kernel `name` (sdf_point_distance, sdf_winding_points) at the lattice points
        base + coords * spacing (coords int (n, 3): x, y, z)."""
        rt, n = self.rt, len(coords)
        out = np.empty(n, np.float32)
        for start in range(0, n, LAUNCH_POINTS):
            part = np.zeros((min(LAUNCH_POINTS, n - start), 4), np.int32)
            part[:, :3] = coords[start:start + len(part)]
            result = rt.empty(4 * len(part))
            rt.run_items(name, -(-len(part) // sdf.SUB_VOXELS), *head, base, np.float32(spacing),
                         rt.to_device(part), np.int32(len(part)), result)
            rt.to_host(result, out=out[start:start + len(part)])
        return out

    def distances_at(self, coords, base, spacing):
        s = self.scene
        return self._points("sdf_point_distance", coords, base, spacing, s.wide, s.packets)

    def winding_at(self, coords, base, spacing, shared: bool = True):
        """Winding numbers at lattice points (coords >= 0, int (n, 3)). `shared` (corners shared by
        cells): each computed once, in 2^3 blocks of points (a work-item's eight lie together); else
        in the order given, which the caller makes coherent."""
        s = self.scene
        if shared and len(coords):
            m = (int(coords.max()) >> 1) + 1
            half, odd = coords >> 1, coords & 1
            key = (((half[:, 2] * m + half[:, 1]) * m + half[:, 0]) << 3) + odd[:, 0] + 2 * odd[:, 1] + 4 * odd[:, 2]
            key, inverse = np.unique(key, return_inverse=True)
            block, odd = key >> 3, key & 7
            points = np.empty((len(key), 3), np.int64)
            points[:, 0] = 2 * (block % m) + (odd & 1)
            points[:, 1] = 2 * (block // m % m) + (odd >> 1 & 1)
            points[:, 2] = 2 * (block // (m * m)) + (odd >> 2)
            w = self._points("sdf_winding_points", points, base, spacing, s.wide, self.expand, s.packets, self.beta)
            return w[inverse.reshape(-1)]
        return self._points("sdf_winding_points", coords, base, spacing, s.wide, self.expand, s.packets, self.beta)

    # -- step 1: the octree of cells -----------------------------------------------------------
    def classify(self, blocks):
        """(candidate blocks int64 (K, 3), far blocks whose first sample is to be baked (J, 3), inside
        bool (Bz, By, Bx) with every other block's sign set), the blocks in C order (z, y, x)."""
        bx, by, bz = blocks
        top = 0
        while max(blocks) > TOP_CELLS << top:
            top += 1
        n = [-(-b // (1 << top)) for b in blocks]
        z, y, x = np.meshgrid(np.arange(n[2]), np.arange(n[1]), np.arange(n[0]), indexing="ij")
        live = np.stack([x.ravel(), y.ravel(), z.ravel()], 1).astype(np.int64)
        marks = {}  # per level: its cells decided inside
        for level in range(top, -1, -1):
            cells_shape = tuple(-(-b // (1 << level)) for b in (bz, by, bx))
            marks[level] = np.zeros(cells_shape, bool)
            rest, far_rest = [], []
            for start in range(0, len(live), CLASSIFY_CELLS):  # bounded temporaries
                part = live[start:start + CLASSIFY_CELLS]
                far, decided, vote = self._cells(part, level, np.asarray(blocks))
                yes = part[decided][vote]
                marks[level][yes[:, 2], yes[:, 1], yes[:, 0]] = True
                rest.append(part[~decided])
                far_rest.append(far[~decided])
            rest, far_rest = np.concatenate(rest), np.concatenate(far_rest)
            if level == 0:
                break
            live = (2 * rest[:, None, :] + CORNERS[None]).reshape(-1, 3)
            live = live[(live < -(-np.asarray(blocks) // (1 << (level - 1)))).all(axis=1)]
        inside = marks.pop(0)
        for level, m in marks.items():
            if m.any():
                k = 1 << level
                inside |= m.repeat(k, 0).repeat(k, 1).repeat(k, 2)[:bz, :by, :bx]
        return _c_order(rest[~far_rest], blocks), _c_order(rest[far_rest], blocks), inside

    def _cells(self, cells, level, blocks):
        """Per cell of `level`: far (no sample within the band), decided (far, clear of the surface,
        and its corners agree), and the decided cells' inside flags."""
        s, k = self.stride, 1 << level
        b0, b1 = cells * k, np.minimum((cells + 1) * k, blocks)
        lo, hi = s * b0, s * (b1 - 1) + 7  # the samples' voxel indices
        h = float(self.h)
        # centres at base + (lo + hi + 1) * h / 2: on a lattice of half voxels
        d = self.distances_at(lo + hi + 1, self.scene.origin, self.h / np.float32(2))
        reach = d.astype(np.float64) - 0.5 * np.linalg.norm(hi - lo, axis=1) * h
        far = reach >= self.limit + SLACK * h
        clear = far & (reach >= CELL_CLEARANCE * h + SLACK * h)
        if not self.winding:
            return far, far, np.zeros(int(far.sum()), bool)
        decided = clear.copy()
        vote = np.zeros(0, bool)
        if clear.any():
            # corners: the block lattice (voxel corners s * b) around the cells' first samples
            box0, box1 = b0[clear], b1[clear]
            corners = np.where(CORNERS[None].astype(bool), box1[:, None, :], box0[:, None, :]).reshape(-1, 3)
            w = self.winding_at(corners, self.scene.origin, s * self.h).reshape(-1, 8)
            a = np.abs(w)
            yes, no = (a > 0.5 + CELL_MARGIN).all(axis=1), (a < 0.5 - CELL_MARGIN).all(axis=1)
            decided[clear] = yes | no
            vote = yes[yes | no]
        return far, decided, vote

    # -- step 2: bricks as the dense bake bakes them -----------------------------------------------
    def blocks(self, chunk, whole: bool):
        """(first, kept, samples): every block's first sample (float32 (M,), mesh units, signed) and,
        with whole, the blocks that may hold the band (indices into chunk: those with a brick whose
        centre lies within its half diagonal of the band) with their samples (float32 (k, 8, 8, 8))."""
        s = self.stride
        nbx, nby = int(self.scene.bricks[0]), int(self.scene.bricks[1])
        first = s * chunk  # (M, 3): the blocks' first voxels
        n = 3 if whole and s % 4 else (2 if whole else 1)  # bricks a block spans per axis, at most
        last = first + (7 if whole else 0)
        b = np.minimum(first[:, None, :] // 4 + np.arange(n)[None, :, None], last[:, None, :] // 4)  # (M, n, 3)
        key = (b[:, :, None, None, 2] * nby + b[:, None, :, None, 1]) * nbx + b[:, None, None, :, 0]  # (M, n, n, n)
        keys = np.unique(key)
        coords = np.stack([keys % nbx, keys // nbx % nby, keys // (nbx * nby)], 1)
        # the bricks in Morton order: the work-items side by side on the device lie together
        order = np.argsort(_morton(coords), kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        coords, index = coords[order], rank[_lookup(keys, key)]
        pass_ = self._brick_pass(coords)
        kept = np.zeros(0, np.int64)
        need = np.zeros(len(keys), bool)
        need[index[:, 0, 0, 0]] = True  # every block's first brick: its sign
        if whole:
            reach = pass_.centre_dist[index].reshape(len(chunk), -1).min(axis=1)
            kept = np.flatnonzero(reach - BRICK_REACH * self.h < self.limit + SLACK * self.h)
            need[index[kept]] = True
        values = np.zeros((len(keys), 4, 4, 4), np.float32)
        values[need] = self._voxels(coords[need], pass_, need).reshape(-1, 4, 4, 4)  # (K, z, y, x)
        f = first & 3
        firsts = values[index[:, 0, 0, 0], f[:, 2], f[:, 1], f[:, 0]]
        if not whole or not len(kept):
            return firsts, kept, np.zeros((0, 8, 8, 8), np.float32)
        index = index[kept]
        if n == 2:  # stride 8: a block is 2^3 whole bricks, side by side
            return firsts, kept, values[index].transpose(0, 1, 4, 2, 5, 3, 6).reshape(len(kept), 8, 8, 8)
        # stride 7: its bricks side by side (12^3), cut at the block's offset in them, an offset at a time
        samples = np.empty((len(kept), 8, 8, 8), np.float32)
        cls = (f[kept, 2] * 4 + f[kept, 1]) * 4 + f[kept, 0]
        for c in np.unique(cls):
            oz, oy, ox = c // 16, c // 4 % 4, c % 4
            sel = np.flatnonzero(cls == c)
            region = values[index[sel]].transpose(0, 1, 4, 2, 5, 3, 6).reshape(len(sel), 12, 12, 12)
            samples[sel] = region[:, oz:oz + 8, oy:oy + 8, ox:ox + 8]
        return firsts, kept, samples

    def _brick_pass(self, coords):
        """The bricks' centre distances, nearest leaves and candidate lists, by their dense groups
        (sdf_brick_groups): the device buffers, each brick's slot in them and its centre distance."""
        sc, rt = self.scene, self.rt
        groups, slots = self._groups(coords)
        cells = GROUP * len(groups)
        brick_dist, brick_leaf, count = rt.empty(4 * cells), rt.empty(4 * cells), rt.empty(4 * cells)
        candidates = rt.empty(4 * sdf.CANDIDATES * cells)
        device_groups = rt.to_device(groups)
        for start in range(0, len(groups), LAUNCH_GROUPS):
            rt.run_items("sdf_brick_groups", min(LAUNCH_GROUPS, len(groups) - start), sc.wide, sc.packets, sc.origin,
                         sc.h, sc.bricks, device_groups, np.int32(start), np.int32(len(groups)), brick_dist,
                         brick_leaf, count, candidates)
        centre_dist = rt.to_host(brick_dist, (cells,), np.float32)[slots]
        return _BrickPass(slots, centre_dist, brick_leaf, count, candidates)

    def _voxels(self, coords, pass_, need):
        """float32 (K, 64): the signed voxels (mesh units, x fastest) of bricks `coords`, the `need`ed
        ones of the brick pass."""
        sc, rt = self.scene, self.rt
        listed = np.zeros((len(coords), 4), np.int32)
        listed[:, :3], listed[:, 3] = coords, pass_.slots[need]
        device_list = rt.to_device(listed)
        dist = rt.empty(4 * 64 * len(coords))
        items = len(coords) * sdf.SUBS_PER_BRICK
        chunk = sdf.CHUNK_ITEMS // sdf.SUB_VOXELS
        for offset in range(0, items, chunk):
            rt.run_items("sdf_voxel_distance_list", min(chunk, items - offset), sc.wide, sc.packets, sc.origin,
                         sc.h, sc.dims, device_list, np.int32(offset), np.int32(items), pass_.leaf, pass_.count,
                         pass_.candidates, dist)
        d = rt.to_host(dist, (len(coords), 64), np.float32)
        if self.winding:
            inside = self._sign(coords, pass_.centre_dist[need], d, device_list)
            np.negative(d, out=d, where=inside)
        d *= np.float32(sc.unit)  # mesh units (exact: a power of two)
        return d

    def _groups(self, coords):
        """The dense bake's groups of 2^3 bricks that hold `coords`: int32 (G, 4) (first brick x, y, z;
        layers 1 or 2), and each brick's slot 8 g + i in sdf_brick_groups' results."""
        x, y, z = coords[:, 0], coords[:, 1], coords[:, 2]
        layers, nbz = self.scene.layers, int(self.scene.bricks[2])
        tile = z // layers
        z0 = tile * layers + (z - tile * layers) // 2 * 2  # groups start at even layers of a tile
        depth = np.minimum(2, np.minimum((tile + 1) * layers, nbz) - z0)
        gx, gy = x // 2, y // 2
        ngx, ngy = -(-int(self.scene.bricks[0]) // 2), -(-int(self.scene.bricks[1]) // 2)
        key = (z0 * ngy + gy) * ngx + gx
        keys, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        groups = np.stack([2 * gx[first], 2 * gy[first], z0[first], depth[first]], 1).astype(np.int32)
        slots = GROUP * inverse.reshape(-1) + (x - 2 * gx) + 2 * (y - 2 * gy) + 4 * (z - z0)
        return groups, slots

    # -- the dense bake's sign chain, on listed bricks -------------------------------------------
    def _sign(self, coords, centre_dist, d, device_list):
        """bool (K, 64): the dense bake's inside flags for the voxels of bricks `coords`, from their
        centre distances and voxel distances d (kernel units; -inf past the grid); device_list: the
        bricks as sdf_voxel_distance_list took them."""
        sc, h = self.scene, self.h
        state = np.full(len(coords), -1, np.int8)
        clear = sdf._brick_clear(centre_dist, h)
        if clear.any():
            corners = (coords[clear][:, None, :] + CORNERS[None]).reshape(-1, 3)
            w = self.winding_at(corners, sc.origin, np.float32(sdf.BRICK * h)).reshape(-1, 8)
            state[clear] = _vote(w)
        voxel_state = np.repeat(state[:, None], 64, axis=1)
        open_bricks = np.flatnonzero(state < 0)
        if len(open_bricks):
            sub = d[open_bricks].reshape(-1, 2, 2, 2, 2, 2, 2)  # brick, (sz, z, sy, y, sx, x)
            nearest = np.maximum(sub[:, :, 0], sub[:, :, 1])  # pairwise: numpy's multi-axis max is slow
            nearest = np.maximum(nearest[:, :, :, 0], nearest[:, :, :, 1])
            nearest = np.maximum(nearest[..., 0], nearest[..., 1])  # (K, sz, sy, sx)
            sub_clear = sdf._sub_clear(nearest, h)
            sub_state = np.full(nearest.shape, -1, np.int8)
            if sub_clear.any():
                k, sz, sy, sx = np.nonzero(sub_clear)
                first = 2 * coords[open_bricks[k]] + np.stack([sx, sy, sz], 1)
                w = self.winding_at((first[:, None, :] + CORNERS[None]).reshape(-1, 3), sc.origin,
                                    np.float32(2 * h)).reshape(-1, 8)
                sub_state[k, sz, sy, sx] = _vote(w)
            voxels = np.broadcast_to(sub_state[:, :, None, :, None, :, None], sub.shape)
            voxel_state[open_bricks] = voxels.reshape(-1, 64)
        rest = (voxel_state < 0) & (d != -np.inf)
        inside = voxel_state == 1
        if rest.any():
            own = self._own_winding(device_list, rest)
            inside = np.where(rest, np.abs(own) > 0.5, inside)
        return inside

    def _own_winding(self, device_list, rest):
        """float32 (K, 64): winding numbers at the listed bricks' voxels where `rest` (K, 64) is set
        (sdf_winding_bricks, a sub-brick a work-item; the other values are undefined)."""
        sc, rt = self.scene, self.rt
        bits = rest.reshape(-1, 2, 2, 2, 2, 2, 2).transpose(0, 1, 3, 5, 2, 4, 6).reshape(-1, 8, 8)  # (K, s, i)
        mask = np.packbits(bits, axis=-1, bitorder="little").reshape(-1)
        index = np.flatnonzero(mask).astype(np.int32)  # the sub-bricks with voxels to sum
        out = rt.empty(4 * rest.size)
        device_index, device_mask = rt.to_device(index), rt.to_device(mask[index])
        step = LAUNCH_POINTS // sdf.SUB_VOXELS
        for offset in range(0, len(index), step):
            rt.run_items("sdf_winding_bricks", min(step, len(index) - offset), sc.wide, self.expand, sc.packets,
                         self.beta, sdf._voxel_base(sc.origin, self.h), self.h, device_list, device_index,
                         device_mask, np.int32(offset), np.int32(len(index)), out)
        return rt.to_host(out, rest.shape, np.float32)


@dataclass
class _BrickPass:
    """sdf_brick_groups' results for a chunk's bricks: slots, centre distances (host), the rest on the device."""
    slots: np.ndarray
    centre_dist: np.ndarray
    leaf: object
    count: object
    candidates: object


def _morton(coords):
    """Morton codes (x, y, z bits interleaved) of non-negative int (n, 3) coordinates below 2^20."""
    code = np.zeros(len(coords), np.int64)
    for bit in range(int(coords.max()).bit_length() if len(coords) else 0):
        for axis in range(3):
            code |= ((coords[:, axis] >> bit) & 1) << (3 * bit + axis)
    return code


def _lookup(keys, key):
    """Positions of `key` in the sorted unique `keys`: a table over their range where it is small,
    cheaper than a search."""
    span = int(keys[-1] - keys[0]) + 1
    if span > LOOKUP_LIMIT:
        return np.searchsorted(keys, key)
    table = np.empty(span, np.int64)
    table[keys - keys[0]] = np.arange(len(keys))
    return table[key - keys[0]]


def _vote(w):
    """int8 per row of 8 corner winding numbers: the dense bake's vote (1 inside, 0 outside, -1 none)."""
    yes, no = sdf._vote_masks(w)
    return np.where(yes.all(axis=1), 1, np.where(no.all(axis=1), 0, -1)).astype(np.int8)


def _c_order(cells, blocks):
    """Blocks (x, y, z) sorted by z, then y, then x."""
    key = (cells[:, 2] * blocks[1] + cells[:, 1]) * blocks[0] + cells[:, 0]
    return cells[np.argsort(key, kind="stable")]
