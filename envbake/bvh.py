"""bvh: the bounding volume hierarchy that kernels/sdf.cl searches, built as a linear BVH on the device.

    from envbake.bvh import build_bvh
    bvh = build_bvh(vertices, faces)   # vertices in the kernels' local frame, float64 (V, 3)

The build (kernels/bvh.cl does the per-triangle and per-node work, numpy the rest):

1. Morton code of each triangle's centroid on a 2^21 lattice (bvh_morton), its index in the low
   bits so that every key is distinct; one numpy sort of the keys orders them (on a CPU device
   the host's sort is quicker than a radix sort kernel), and their low bits give the order.
2. The binary radix tree over the sorted keys (Karras 2012), every internal node built
   independently (bvh_radix_tree): each node covers a contiguous run of the sorted triangles.
3. Collapse to the 8-wide tree the queries read: from the root down, each wide node opens the
   child with the most triangles until it holds eight (vectorised over all nodes of a level).
   A child of at most 64 triangles is not opened: it becomes a bottom node whose lanes are its
   triangles split into at most 8 nearly full packets of at most 8 (lanes are the cost); one
   of at most 8 is a packet itself.
4. Every lane's bounds and winding-number data from its own run of triangles (bvh_lanes): box,
   a flat box oriented to its mean plane for lanes of at most ORIENTED_TRIANGLES triangles
   (far from a finely tessellated surface an axis-aligned box, fat across the surface, cannot tell
   the leaf under the query point from its neighbours; an oriented one can), and Barill et al.'s (2018)
   first-order expansion. A lane sums its triangles in a fixed order, with no atomics: the same
   bits every run, whatever the device's scheduling.
5. The leaf packets' triangle data in numpy float64 (a sliver's normal is as good as its corners).

The records the kernels read (wide nodes, leaf packets, expansions) are laid out in envbake/layouts.py,
whose table kernels/layouts.h repeats for OpenCL.

The parity sign reads a complete binary tree over the same sorted triangles (triangles, bounds,
leaf_start, leaf_base), made only when asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import runtime
from .errors import EnvbakeError
from .layouts import EXPANSION, LANES, PACKET, WIDE

LEAF_SIZE = 4        # triangles per binary leaf of the parity tree, at most
WIDTH = LANES        # children per wide node and triangles per leaf packet: one float8
BOTTOM = WIDTH * WIDTH  # a child of at most this many triangles is not opened further
WIDE_LEVELS = 13     # levels of the 8-wide tree the kernels' stacks hold (STACK in kernels/sdf.cl)
ORIENTED_TRIANGLES = 512  # wide children of at most this many triangles also get an oriented box
PACKET_CHUNK = 1 << 10  # packets derived at a time: their float64 rows (2.5 MB) stay in the caches
DERIVED = PACKET.offset("real")  # a packet's rows derived in float64: all before `real`


@dataclass
class Bvh:
    wide: np.ndarray        # float32 (wide nodes * WIDE.size * WIDTH,): 8-wide nodes (layouts.WIDE)
    packets: np.ndarray     # float32 (packets * PACKET.size * WIDTH,): up to 8 triangles each (layouts.PACKET)
    expansion: np.ndarray | None  # float32 (wide nodes * EXPANSION.size * WIDTH,): winding-number data
    order: np.ndarray       # int64 (F,): the input face of each sorted triangle
    points: np.ndarray      # float32 (V, 4): the vertices as the device read them
    sorted_faces: np.ndarray  # int32 (F, 3): the faces in sorted order

    @cached_property
    def corners(self) -> np.ndarray:
        """float32 (F, 3, 3): the triangles in sorted order."""
        return self.points[self.sorted_faces, :3]

    @cached_property
    def triangles(self) -> np.ndarray:
        """float32 (F * 3, 4): corners in sorted order (parity)."""
        out = np.zeros((len(self.corners), 3, 4), np.float32)
        out[:, :, :3] = self.corners
        return out.reshape(-1, 4)

    @cached_property
    def _parity_tree(self):
        """Complete binary tree in heap order over the sorted triangles, all leaves at one depth,
        leaf L holding triangles leaf_start[L] .. leaf_start[L+1]-1: leaves' boxes from their
        triangles, each parent's from its two children."""
        f = len(self.corners)
        depth = max(0, math.ceil(math.log2(f / LEAF_SIZE))) if f > LEAF_SIZE else 0
        leaves = 1 << depth
        bounds = np.zeros((2 * leaves - 1, 2, 4), np.float32)
        leaf_start = (np.arange(leaves + 1, dtype=np.int64) * f) >> depth
        lo = np.minimum.reduceat(self.corners.min(axis=1), leaf_start[:-1])
        hi = np.maximum.reduceat(self.corners.max(axis=1), leaf_start[:-1])
        for level in range(depth, -1, -1):
            if level < depth:
                lo, hi = np.minimum(lo[0::2], lo[1::2]), np.maximum(hi[0::2], hi[1::2])
            bounds[(1 << level) - 1:(2 << level) - 1, 0, :3] = lo
            bounds[(1 << level) - 1:(2 << level) - 1, 1, :3] = hi
        return bounds.reshape(-1, 4), leaf_start.astype(np.uint32), leaves - 1

    @property
    def bounds(self) -> np.ndarray:
        """float32 (nodes * 2, 4): binary node box min, box max (parity)."""
        return self._parity_tree[0]

    @property
    def leaf_start(self) -> np.ndarray:
        """uint32 (leaves + 1,): binary leaves' first triangles (parity)."""
        return self._parity_tree[1]

    @property
    def leaf_base(self) -> int:
        """Index of the first binary leaf node (parity)."""
        return self._parity_tree[2]


def build_bvh(vertices, faces, winding: bool = True, rt=None) -> Bvh:
    """The BVH of triangles `faces` (F, 3) over `vertices` (V, 3); with `winding`, also the
    winding-number expansion. `rt`: the runtime whose device builds it (runtime.get() if None)."""
    rt = rt or runtime.get()
    vertices = np.asarray(vertices, np.float64)
    faces = np.ascontiguousarray(faces, np.int32).reshape(-1, 3)
    points = np.zeros((len(vertices), 4), np.float32)
    points[:, :3] = vertices
    device_points = rt.to_device(points)

    order, keys = _morton_order(rt, device_points, faces, points)
    sorted_faces = faces[order]
    device_faces = rt.to_device(sorted_faces)
    first, count, left, right = _radix_tree(rt, keys)
    wide_lanes, packet_start = _collapse(first, count, left, right)
    if wide_lanes["levels"] > WIDE_LEVELS:  # balanced, that is 8^12 triangles: only a pathological spread
        raise EnvbakeError(f"the mesh's BVH is {wide_lanes['levels']} levels deep, beyond the {WIDE_LEVELS} "
                           f"the distance kernels walk: its triangles are spread too unevenly")

    n_wide = wide_lanes["nodes"]
    wide = np.zeros((n_wide, WIDE.size, WIDTH), np.float32)
    wide[:, WIDE.rows("lo")], wide[:, WIDE.rows("hi")] = np.inf, -np.inf  # empty lanes: never entered
    wide[:, WIDE.row("reach_n")] = -1.0  # and no oriented box
    expansion = np.zeros((n_wide, EXPANSION.size, WIDTH), np.float32)
    device_wide, device_expansion = rt.to_device(wide, writable=True), rt.to_device(expansion, writable=True)
    lanes = len(wide_lanes["first"])
    slack = 1e-6 * float(np.abs(points).max() + 1.0)  # float32 rounding: keep oriented boxes conservative
    rt.run_items("bvh_lanes", lanes, device_points, device_faces, rt.to_device(wide_lanes["first"]),
                 rt.to_device(wide_lanes["count"]), rt.to_device(wide_lanes["slot"]), rt.to_device(wide_lanes["ref"]),
                 np.int32(ORIENTED_TRIANGLES), np.int32(lanes),
                 np.float32(slack), np.int32(winding), device_wide, device_expansion)
    packets = _packets(vertices, sorted_faces, packet_start)  # on the host while the device fills the lanes
    rt.to_host(device_wide, out=wide)
    if winding:
        rt.to_host(device_expansion, out=expansion)
    return Bvh(wide.reshape(-1), packets, expansion.reshape(-1) if winding else None, order, points, sorted_faces)


def _morton_order(rt, device_points, faces, points):
    """(order, sorted keys): the triangles along the Morton curve of their centroids, each key
    distinct (its low bits are the triangle's index)."""
    f = len(faces)
    used = points[np.bincount(faces.reshape(-1), minlength=len(points)) > 0, :3]
    lo, hi = used.min(axis=0), used.max(axis=0)
    extent = float((hi - lo).max())
    origin = np.zeros(4, np.float32)
    origin[:3] = lo
    scale = np.full(4, 1.0 / extent if extent > 0 else 0.0, np.float32)  # one scale: the cells are cubes
    index_bits = max(1, (f - 1).bit_length())
    keys = rt.empty(8 * f)
    rt.run_items("bvh_morton", f, device_points, rt.to_device(faces), np.int32(f), origin, scale,
                 np.int32(index_bits), keys)
    host_keys = rt.to_host(keys, (f,), np.uint64)
    host_keys.sort()  # distinct keys: every sort gives this order, and the keys carry their triangles
    order = (host_keys & np.uint64((1 << index_bits) - 1)).astype(np.int64)  # the low bits: the triangle
    return order, host_keys


def _radix_tree(rt, keys):
    """Binary radix tree over the sorted keys: per binary node (internal nodes 0 .. F-2, then the
    leaves F-1 .. 2F-2, one per triangle) its first sorted triangle and triangle count, and per
    internal node its children."""
    f = len(keys)
    if f == 1:
        return np.zeros(1, np.int64), np.ones(1, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    out = [rt.empty(4 * (f - 1)) for _ in range(4)]
    rt.run_items("bvh_radix_tree", f - 1, rt.to_device(keys), np.int32(f), *out)
    first, last, left, right = (rt.to_host(b, (f - 1,), np.int32) for b in out)
    leaves = np.arange(f, dtype=np.int32)
    return (np.concatenate([first, leaves]), np.concatenate([last - first + 1, np.ones(f, np.int32)]),
            left, right)


def _collapse(first, count, left, right):
    """The 8-wide tree over the binary one: its lanes (first, count, slot = node * 8 + lane, ref)
    and the leaf packets' first triangles (sorted: the packets partition the sorted triangles).

    Wide nodes: first the inner ones (binary nodes of more than BOTTOM triangles) level by level
    from the root, then the bottom ones. A lane's ref is an inner or bottom wide node, or ~packet.
    Lanes are in ascending triangle count, so lane 0 has an oriented box if any lane does (kernels/sdf.cl).
    """
    f = int(count[0])  # the root's
    inner, lanes, levels = _inner_nodes(count, left, right)
    n_inner = len(inner)
    wide_of = np.zeros(len(count), np.int64)
    wide_of[inner] = np.arange(n_inner)

    node_row, lane = np.nonzero(lanes >= 0)
    child = lanes[node_row, lane]
    size = count[child]
    bottom = child[(size > WIDTH) & (size <= BOTTOM)] if n_inner else np.zeros(1, np.int64)  # else the root
    wide_of[bottom] = n_inner + np.arange(len(bottom))
    direct = child[size <= WIDTH]  # children that are one packet
    packet_start, packet_of, owner, rank = _split_into_packets(first, count, bottom, direct)
    packet_count = np.diff(np.append(packet_start, f))

    inner_ref = wide_of[child]
    inner_ref[size <= WIDTH] = ~packet_of[len(owner):]
    bottom_packets = packet_of[:len(owner)]
    lanes_out = {
        "first": np.concatenate([first[child], packet_start[bottom_packets]]),
        "count": np.concatenate([size, packet_count[bottom_packets]]),
        "slot": np.concatenate([node_row * WIDTH + lane, (n_inner + owner) * WIDTH + rank]),
        "ref": np.concatenate([inner_ref, ~bottom_packets]),
    }
    out = {k: np.ascontiguousarray(v, np.int32) for k, v in lanes_out.items()}
    out["nodes"] = n_inner + len(bottom)
    out["levels"] = levels + 1  # at most: bottom nodes hang below any inner level
    return out, packet_start


def _inner_nodes(count, left, right):
    """(the inner wide nodes' binary nodes, their lanes' binary nodes (-1: empty), levels): from the
    root down, each wide node opens the child with the most triangles until it holds WIDTH,
    vectorised over the nodes of a level; lanes in ascending triangle count, empty ones last."""
    f = int(count[0])
    inner, inner_lanes = [], []
    frontier = np.zeros(1 if f > BOTTOM else 0, np.int64)
    while len(frontier):
        lanes = np.full((len(frontier), WIDTH), -1, np.int64)
        lanes[:, 0], lanes[:, 1] = left[frontier], right[frontier]
        for k in range(2, WIDTH):  # open the largest child of every node at once
            size = np.where(lanes >= 0, count[np.maximum(lanes, 0)], 0)
            rows = np.flatnonzero((size > BOTTOM).any(axis=1))
            if len(rows) == 0:
                break
            pick = np.argmax(size[rows], axis=1)
            node = lanes[rows, pick]
            lanes[rows, pick], lanes[rows, k] = left[node], right[node]
        size = np.where(lanes >= 0, count[np.maximum(lanes, 0)], np.iinfo(count.dtype).max)  # empty lanes last
        lanes = np.take_along_axis(lanes, np.argsort(size, axis=1, kind="stable"), axis=1)
        inner.append(frontier)
        inner_lanes.append(lanes)
        children = lanes[lanes >= 0]
        frontier = children[count[children] > BOTTOM]
    if not inner:
        return np.zeros(0, np.int64), np.zeros((0, WIDTH), np.int64), 0
    return np.concatenate(inner), np.concatenate(inner_lanes), len(inner_lanes)


def _split_into_packets(first, count, bottom, direct):
    """The packets: every bottom node's run in ceil(n / 8) nearly equal pieces, then the `direct`
    children (one packet each). Returns their sorted first triangles, each piece's packet (bottom
    nodes' pieces first), and per bottom piece its bottom node and rank within it."""
    per = -(-count[bottom] // WIDTH)
    owner = np.repeat(np.arange(len(bottom)), per)
    rank = np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)
    bottom_starts = first[bottom][owner] + (rank * count[bottom][owner]) // per[owner]
    starts = np.concatenate([bottom_starts, first[direct]])
    packet_of = np.empty(len(starts), np.int64)
    packet_of[np.argsort(starts, kind="stable")] = np.arange(len(starts))
    return np.sort(starts), packet_of, owner, rank


def _packets(vertices, sorted_faces, packet_start):
    """Each packet's triangles as a layouts.PACKET record (lane k = triangle k; short packets repeat
    their last triangle): corner a, the edges, their inverse squared lengths, the unit normal, the
    in-plane edge normals and the inside test's offsets, then `real`: 1 for a triangle, 0 for a
    repeat. Derived in float64, so a sliver's normal is as good as its corners; PACKET_CHUNK packets
    at a time, into one reused float64 block of the DERIVED rows."""
    f = len(sorted_faces)
    axes = np.ascontiguousarray(np.asarray(vertices, np.float64).T)  # (3, V): np.take of a corner gives (3, lanes)
    count = np.diff(np.append(packet_start, f))
    out = _aligned_zeros((len(packet_start), PACKET.size, WIDTH))
    chunk = min(PACKET_CHUNK, len(packet_start)) * WIDTH
    buffer = np.empty((DERIVED, chunk))  # the float64 rows, in the record's order (ufuncs write in place)
    corner_b, corner_c, scratch = np.empty((3, chunk)), np.empty((3, chunk)), np.empty((2, chunk))
    for p0 in range(0, len(packet_start), PACKET_CHUNK):
        p1 = min(p0 + PACKET_CHUNK, len(packet_start))
        k = count[p0:p1, None]
        lane = (packet_start[p0:p1, None] + np.minimum(np.arange(WIDTH)[None, :], k - 1)).reshape(-1)
        m = len(lane)
        fields = buffer[:, :m]
        a, ab, ac, bc, n, m_ab, m_bc, m_ca = (fields[PACKET.rows(name)]  # views: (3, m) each
                                              for name in ("a", "ab", "ac", "bc", "n", "m_ab", "m_bc", "m_ca"))
        inverse = [fields[PACKET.row(name)] for name in ("inv_ab2", "inv_ac2", "inv_bc2")]
        b, c, t, u = corner_b[:, :m], corner_c[:, :m], *scratch[:, :m]
        corners = sorted_faces[lane]
        np.take(axes, corners[:, 0], axis=1, out=a)
        np.take(axes, corners[:, 1], axis=1, out=b)
        np.take(axes, corners[:, 2], axis=1, out=c)
        np.subtract(b, a, out=ab)
        np.subtract(c, a, out=ac)
        np.subtract(c, b, out=bc)
        for i, edge in enumerate((ab, ac, bc)):
            _dot(edge, edge, inverse[i], t)
            np.maximum(inverse[i], 1e-300, out=inverse[i])
            np.divide(1.0, inverse[i], out=inverse[i])
        _cross(ab, ac, n, t)
        _dot(n, n, t, u)
        np.sqrt(t, out=t)
        np.maximum(t, 1e-300, out=t)
        n /= t
        _cross(n, ab, m_ab, t)
        _cross(n, bc, m_bc, t)
        _cross(ac, n, m_ca, t)
        _dot(ab, m_bc, fields[PACKET.row("offset_bc")], t)
        _dot(ac, m_ca, fields[PACKET.row("offset_ca")], t)
        block = out[p0:p1]
        block[:, :DERIVED] = fields.reshape(DERIVED, -1, WIDTH).transpose(1, 0, 2)  # one cast and copy
        block[:, PACKET.row("real")] = np.arange(WIDTH)[None, :] < k  # 1: a real triangle (winding sum)
    return out.reshape(-1)


def _aligned_zeros(shape, alignment: int = 128) -> np.ndarray:
    """float32 zeros whose first byte sits on `alignment`: a device may read the array in place
    (runtime.wrap), with aligned float8 loads."""
    size = int(np.prod(shape))
    raw = np.zeros(size + alignment // 4, np.float32)
    skip = (-raw.ctypes.data % alignment) // 4
    return raw[skip:skip + size].reshape(shape)


def _cross(u, v, out, tmp):
    """out = u x v of (3, n) component arrays (out not u or v; tmp: n scratch values)."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        np.multiply(u[j], v[k], out=out[i])
        np.multiply(u[k], v[j], out=tmp)
        out[i] -= tmp


def _dot(u, v, out, tmp):
    """out = u . v of (3, n) component arrays, summed in the order x, y, z (tmp: n scratch values, not out)."""
    np.multiply(u[0], v[0], out=out)
    for i in (1, 2):
        np.multiply(u[i], v[i], out=tmp)
        out += tmp
