"""vdb: an OpenVDB FloatGrid level set (.vdb) from a distance field's narrow band.

    from envbake import band, vdb
    vdb.write("bunny.vdb", band.from_dense(volume, grid, 3.0), name="bunny")

OpenVDB's own tree, 5-4-3 (root -> 32^3 internal nodes -> 16^3 internal nodes -> 8^3 leaves), in its
file format 224 (OpenVDB 6 to 12 read it), written from the format's facts (docs/formats.md). The
band's blocks (stride 8) are the leaves. Active voxels: |d| < half_width * h, holding the exact
signed distances in mesh units; every inactive value is +background outside or -background inside
(background = half_width * h), whole inside leaves and internal nodes being inactive -background
tiles, as OpenVDB's level set tools leave them. Index space puts voxel centres at integer
coordinates: envbake's voxel (i, j, k) is index (i, j, k), and the transform (a uniform scale by the
voxel size, translated by origin + h / 2) maps it to the voxel's centre. Values are stored as
OpenVDB does (active values only, with a bit mask choosing -background or +background for the
others), each leaf's values in a Blosc buffer as OpenVDB writes level sets, byte-shuffled but
Zstandard-compressed where OpenVDB uses LZ4 (envbake.blosc; c-blosc decodes either), so the file is
smaller than OpenVDB's own; codec="zip" gives zlib instead, which every OpenVDB build reads. The
UUID is a digest of the grid: the same band gives the same bytes.
"""

from __future__ import annotations

import hashlib
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from . import __version__, blosc
from .band import Band
from .fileio import write_bytes, write_json

MAGIC = 0x56444220          # " BDV" as a little-endian int64
FILE_VERSION = 224          # OPENVDB_FILE_VERSION_MULTIPASS_IO: node-mask compression, per-grid flags
LIBRARY_VERSION = (10, 0)   # the OpenVDB release whose reader the tests judge the files with
TREE_TYPE = "Tree_float_5_4_3"
HALF_SUFFIX = "_HalfFloat"
MAP_TYPE = "UniformScaleTranslateMap"
COMPRESS_ZIP, COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC = 0x1, 0x2, 0x4
# file_compression metadata of each codec's flags (io::compressionToString)
CODECS = {"blosc": (COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK, "blosc + active values"),
          "zip": (COMPRESS_ZIP | COMPRESS_ACTIVE_MASK, "zip + active values")}
# per node, what its inactive values are (io::writeCompressedValues' metadata byte)
NO_MASK_OR_INACTIVE_VALS, NO_MASK_AND_MINUS_BG, MASK_AND_NO_INACTIVE_VALS = 0, 1, 3
LOG2 = (3, 4, 5)            # leaf, lower internal, upper internal node: log2 of their children per axis
LEAF = 8                    # voxels per leaf edge
ZIP_LEVEL = 6               # zlib's default, OpenVDB's ZIP_COMPRESSION_LEVEL
BATCH = 2048                # leaves a thread compresses at a time (zlib and zstd let go of the GIL)

OUTSIDE, INSIDE, CHILD = 0, 1, 2   # what a node's table entry holds
DEFAULT_BAND = 3.0          # voxels: OpenVDB's LEVEL_SET_HALF_WIDTH
FORMATS = {"r32f": False, "r16f": True}   # --format -> half floats (OpenVDB's saveFloatAsHalf)


def sdf_vdb(mesh_path, output, options, progress=None):
    """`envbake sdf mesh -o NAME.vdb`: the mesh's band as a level set, plus NAME.vdb.json. The
    grid's padding is at least the band, so that no band voxel lies beyond it."""
    import dataclasses

    from . import band as bands
    from .containers import sidecar_path
    from .errors import OptionError
    from .sdf import MeshExtent, SdfResult, _mesh_record, mesh_area
    from .stages import STAGES, check_memory, open_input

    if options.format not in FORMATS:
        raise OptionError(f"a .vdb holds --format r32f (float) or r16f (half float), not {options.format}")
    if options.sign == "parity":
        raise OptionError("a .vdb is a sparse bake: --sign winding or none, not parity")
    half_width = DEFAULT_BAND if options.band is None else float(options.band)
    options = dataclasses.replace(options, padding=max(options.padding, int(np.ceil(half_width))))
    stage, path = STAGES["sdf"], Path(output)
    mesh = open_input(stage, mesh_path, options, [path, sidecar_path(path)], "vdb")
    grid = bands.grid_for(mesh, options, LEAF, half_width)
    check_memory(stage, MeshExtent(np.array([grid.bounds_min, grid.bounds_max]), len(mesh.faces), mesh_area(mesh)),
                 options, "vdb", mesh.name)
    band = bands.bake_band(mesh, options, LEAF, half_width, grid=grid, progress=progress)
    name = Path(str(mesh_path)).stem if isinstance(mesh_path, (str, Path)) else "surface"
    half = FORMATS[options.format]
    chunks = encode(band, name, {"envbake_sign_method": options.sign}, half)
    write_bytes(path, chunks)
    active = np.abs(band.values) < np.float32(band.limit())
    values = band.values[active]
    manifest = {
        "kind": "sdf", "container": "vdb", "file": path.name, "grid_name": name, "grid_class": "level set",
        "tree": TREE_TYPE, "value_type": "half float" if half else "float", "format": options.format,
        "dims": list(grid.dims), "origin": list(grid.origin), "voxel_size": grid.voxel_size,
        "bounds_min": list(grid.bounds_min), "bounds_max": list(grid.bounds_max), "units": "mesh units",
        "band_voxels": half_width, "background": float(np.float32(band.limit())),
        "active_voxels": int(active.sum()), "leaves": len(band.coords),
        "negative_inside": options.sign != "none", "sign_method": options.sign,
        "min_value": float(values.min()) if values.size else 0.0,
        "max_value": float(values.max()) if values.size else 0.0,
        "index_to_world": "world = index * voxel_size + origin + voxel_size / 2: index (i, j, k) is envbake's "
                          "voxel (i, j, k), its centre",
        "mesh": _mesh_record(mesh_path, mesh.report),
    }
    write_json(sidecar_path(path), {"envbake_version": __version__, **manifest})
    return SdfResult(path, None, grid, manifest)


def write(path, band: Band, name: str = "surface", metadata: dict | None = None, half: bool = False,
          codec: str = "blosc") -> Path:
    """Write `band` (stride 8, size 8: OpenVDB leaves) to `path` as a level set grid `name`,
    atomically. `metadata`: extra grid metadata (str, bool, int, float, or 3-tuples of floats or
    ints). `half`: store values as half floats (OpenVDB's saveFloatAsHalf). `codec`: blosc or zip."""
    return write_bytes(path, encode(band, name, metadata, half, codec))


def encode(band: Band, name: str = "surface", metadata: dict | None = None, half: bool = False,
           codec: str = "blosc") -> list[bytes]:
    """The .vdb file's bytes, as chunks in order."""
    flags, flags_text = CODECS[codec]
    if band.stride != LEAF or band.size != LEAF:
        raise ValueError(f"OpenVDB leaves are blocks of stride and size 8, not {band.stride} and {band.size}")
    h = float(band.grid.voxel_size)
    background = np.float32(band.limit())
    leaves = _Leaves(band, background, half)
    tables = _Tables(band, leaves)
    topology = [struct.pack("<i", 1), *_root_topology(tables, leaves, background, half)]
    buffers = leaves.buffers(codec)
    meta = {"class": "level set", "creator": f"envbake {__version__}", "name": name,
            "file_compression": flags_text, "file_voxel_count": int(leaves.active_count),
            **({"is_saved_as_half_float": True} if half else {}), **(metadata or {})}
    if leaves.active_count:
        meta["file_bbox_min"], meta["file_bbox_max"] = leaves.bbox()
    grid_head = struct.pack("<I", flags) + _meta_map(meta) + _transform(band.grid.origin, h)
    body = [grid_head, *topology]
    block_offset = sum(map(len, body))
    body += buffers
    digest = hashlib.sha256()
    for chunk in body:
        digest.update(chunk)
    header = _header(digest.hexdigest()) + struct.pack("<ii", 0, 1)  # no file metadata, one grid
    descriptor = _string(name) + _string(TREE_TYPE + (HALF_SUFFIX if half else "")) + _string("")
    grid_pos = len(header) + len(descriptor) + 24
    end = grid_pos + sum(map(len, body))
    return [header, descriptor + struct.pack("<3q", grid_pos, grid_pos + block_offset, end), *body]


def _header(hex_digest: str) -> bytes:
    """Magic, file and library versions, "has grid offsets", and a 36-character UUID (hyphenated
    hex, here the grid's digest, so that the same grid gives the same file)."""
    u = hex_digest[:32].upper()
    uuid = f"{u[:8]}-{u[8:12]}-{u[12:16]}-{u[16:20]}-{u[20:32]}".encode("ascii")
    return struct.pack("<qIIIB", MAGIC, FILE_VERSION, *LIBRARY_VERSION, 1) + uuid


def _string(s: str) -> bytes:
    b = s.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _meta_value(value) -> tuple[str, bytes]:
    """(OpenVDB metadata type name, value bytes) of a Python value."""
    if isinstance(value, bool):
        return "bool", struct.pack("<?", value)
    if isinstance(value, (int, np.integer)):
        return "int64", struct.pack("<q", int(value))
    if isinstance(value, (float, np.floating)):
        return "double", struct.pack("<d", float(value))
    if isinstance(value, str):
        return "string", value.encode("utf-8")
    if isinstance(value, (tuple, list)) and len(value) == 3:
        if all(isinstance(v, (int, np.integer)) for v in value):
            return "vec3i", struct.pack("<3i", *map(int, value))
        return "vec3d", struct.pack("<3d", *map(float, value))
    raise ValueError(f"no OpenVDB metadata type holds {value!r}")


def _meta_map(meta: dict) -> bytes:
    """A MetaMap: count, then per entry (sorted by name, as OpenVDB's std::map) its name, type name,
    byte count and value."""
    out = [struct.pack("<i", len(meta))]
    for key in sorted(meta):
        kind, value = _meta_value(meta[key])
        out += [_string(key), _string(kind), struct.pack("<I", len(value)), value]
    return b"".join(out)


def _transform(origin, h: float) -> bytes:
    """UniformScaleTranslateMap: world = index * h + (origin + h / 2), so that index (i, j, k) is
    envbake's voxel centre origin + (ijk + 0.5) h. Its six Vec3d: translation, scale, voxel size,
    1 / scale, 1 / scale^2, 1 / (2 scale)."""
    t = [float(o) + 0.5 * h for o in origin]
    rows = (t, [h] * 3, [h] * 3, [1.0 / h] * 3, [1.0 / (h * h)] * 3, [0.5 / h] * 3)
    return _string(MAP_TYPE) + b"".join(struct.pack("<3d", *row) for row in rows)


class _Leaves:
    """The band's blocks as OpenVDB leaves, in the order the tree writes them (depth first: upper
    node by origin, then each level's table order, x slowest, z fastest)."""

    def __init__(self, band: Band, background: np.float32, half: bool):
        origins = band.coords.astype(np.int64) * LEAF                       # (K, 3) x, y, z
        self.key = _tree_key(origins)
        order = np.argsort(self.key, kind="stable")
        self.key, self.origins = self.key[order], origins[order]
        # [z][y][x] samples -> OpenVDB's leaf offset x * 64 + y * 8 + z
        values = band.values[order].transpose(0, 3, 2, 1).reshape(len(order), LEAF ** 3)
        self.values = values
        self.active = np.abs(values) < background
        inactive = ~self.active
        self.outside = inactive & (values > 0)
        has_in = (inactive & (values < 0)).any(axis=1)
        has_out = self.outside.any(axis=1)
        self.meta = np.where(has_in & has_out, MASK_AND_NO_INACTIVE_VALS,
                             np.where(has_in, NO_MASK_AND_MINUS_BG, NO_MASK_OR_INACTIVE_VALS)).astype(np.uint8)
        self.masks = np.packbits(self.active, axis=1, bitorder="little")    # 8 uint64 words, bit n = offset n
        self.counts = self.active.sum(axis=1)
        self.active_count = int(self.counts.sum())
        self.half = half

    def bbox(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Index bounds (inclusive) of the active voxels."""
        cube = self.active.reshape(-1, LEAF, LEAF, LEAF)                    # [leaf][x][y][z]
        lo, hi = [], []
        for axis in range(3):
            along = cube.any(axis=tuple(a + 1 for a in range(3) if a != axis))  # (K, 8)
            first = np.where(along.any(axis=1), along.argmax(axis=1), LEAF)
            last = LEAF - 1 - along[:, ::-1].argmax(axis=1)
            used = along.any(axis=1)
            lo.append(int((self.origins[used, axis] + first[used]).min()))
            hi.append(int((self.origins[used, axis] + last[used]).max()))
        return tuple(lo), tuple(hi)

    def buffers(self, codec: str) -> list[bytes]:
        """Per leaf: its value mask, the metadata byte, the inside/outside mask where both occur,
        and its active values, compressed (OpenVDB's LeafNode::writeBuffers)."""
        data = self.values[self.active]                                     # every leaf's, in order
        data = data.astype(np.float16 if self.half else np.float32)
        ends = np.cumsum(self.counts) * data.itemsize
        raw = data.tobytes()
        starts = np.concatenate([[0], ends[:-1]])
        spans = list(zip(starts.tolist(), ends.tolist()))
        batches = [spans[i:i + BATCH] for i in range(0, len(spans), BATCH)]
        pack = _zip if codec == "zip" else _blosc
        with ThreadPoolExecutor(max_workers=2) as pool:
            zipped = [z for batch in pool.map(lambda b: [pack(raw[s:e], data.itemsize) for s, e in b], batches)
                      for z in batch]
        selection = np.packbits(self.outside, axis=1, bitorder="little")
        out = []
        for i, blob in enumerate(zipped):
            mask = self.masks[i].tobytes()
            if self.meta[i] == MASK_AND_NO_INACTIVE_VALS:
                out.append(mask + b"\x03" + selection[i].tobytes() + blob)
            else:
                out.append(mask + bytes((int(self.meta[i]),)) + blob)
        return out


def _blosc(raw: bytes, typesize: int) -> bytes:
    """io::bloscToStream: the size and the Blosc buffer, or minus the size and the bytes as they are."""
    frame = blosc.compress(raw, typesize)
    if frame is None:
        return struct.pack("<q", -len(raw)) + raw
    return struct.pack("<q", len(frame)) + frame


def _zip(raw: bytes, typesize: int) -> bytes:
    """io::zipToStream: the compressed size and bytes, or minus the size and the bytes as they are
    when zlib does not make them smaller."""
    packed = zlib.compress(raw, ZIP_LEVEL)
    if len(packed) < len(raw):
        return struct.pack("<q", len(packed)) + packed
    return struct.pack("<q", -len(raw)) + raw


def _tree_key(origins: np.ndarray) -> np.ndarray:
    """A sort key giving OpenVDB's depth-first order of leaves with these origins (>= 0)."""
    upper = origins >> (LOG2[0] + LOG2[1] + LOG2[2])
    span = int(upper.max()) + 1 if len(upper) else 1
    upper_rank = (upper[:, 0] * span + upper[:, 1]) * span + upper[:, 2]
    lower = (origins >> (LOG2[0] + LOG2[1])) & ((1 << LOG2[2]) - 1)
    leaf = (origins >> LOG2[0]) & ((1 << LOG2[1]) - 1)
    lower_offset = (lower[:, 0] << 2 * LOG2[2]) + (lower[:, 1] << LOG2[2]) + lower[:, 2]
    leaf_offset = (leaf[:, 0] << 2 * LOG2[1]) + (leaf[:, 1] << LOG2[1]) + leaf[:, 2]
    return (upper_rank << (3 * LOG2[2] + 3 * LOG2[1])) + (lower_offset << 3 * LOG2[1]) + leaf_offset


class _Tables:
    """What every node's table entry holds (OUTSIDE, INSIDE or CHILD), for the band's blocks
    (the leaf slots of the lower internal nodes) and for the lower nodes (the upper nodes' slots);
    both padded with OUTSIDE to whole nodes."""

    def __init__(self, band: Band, leaves: _Leaves):
        blocks = np.where(band.inside, np.int8(INSIDE), np.int8(OUTSIDE))  # (Bz, By, Bx)
        x, y, z = band.coords.T
        blocks[z, y, x] = CHILD
        self.blocks = _pad(blocks, 1 << LOG2[1])
        self.lower = _pad(_reduce(self.blocks, 1 << LOG2[1]), 1 << LOG2[2])
        self.upper = _reduce(self.lower, 1 << LOG2[2])


def _pad(states: np.ndarray, n: int) -> np.ndarray:
    """`states` (z, y, x), padded with OUTSIDE to multiples of n along each axis."""
    return np.pad(states, [(0, -s % n) for s in states.shape], constant_values=OUTSIDE)


def _reduce(states: np.ndarray, n: int) -> np.ndarray:
    """Per node of n^3 entries: OUTSIDE or INSIDE where all its entries are, else CHILD."""
    z, y, x = (s // n for s in states.shape)
    cells = states.reshape(z, n, y, n, x, n)
    outside = (cells == OUTSIDE).all(axis=(1, 3, 5))
    inside = (cells == INSIDE).all(axis=(1, 3, 5))
    return np.where(outside, np.int8(OUTSIDE), np.where(inside, np.int8(INSIDE), np.int8(CHILD)))


def _node_table(states: np.ndarray, half: bool) -> tuple[bytes, np.ndarray]:
    """An internal node's child mask, value mask (no active tiles), and values (every tile inactive:
    +background or -background; only the metadata byte and a selection mask say which); and the
    table (x slowest, z fastest) it was made of. `states`: the node's entries, (z, y, x)."""
    table = states.transpose(2, 1, 0).reshape(-1)
    child = np.packbits(table == CHILD, bitorder="little").tobytes()
    tiles = table[table != CHILD]
    has_in, has_out = bool((tiles == INSIDE).any()), bool((tiles == OUTSIDE).any())
    out = [child, bytes(len(child))]
    if has_in and has_out:
        out += [bytes((MASK_AND_NO_INACTIVE_VALS,)), np.packbits(table == OUTSIDE, bitorder="little").tobytes()]
    else:
        out.append(bytes((NO_MASK_AND_MINUS_BG if has_in else NO_MASK_OR_INACTIVE_VALS,)))
    if not half:  # no active values: io::zipToStream of zero bytes (HalfWriter writes nothing)
        out.append(struct.pack("<q", 0))
    return b"".join(out), table


def _root_topology(tables: _Tables, leaves: _Leaves, background: np.float32, half: bool) -> list[bytes]:
    """RootNode::writeTopology: background, tile and child counts, the tiles (inside upper nodes),
    then each upper node with its subtree, by origin (x, then y, then z)."""
    bg = np.float32(np.float16(background)) if half else background
    up = LOG2[0] + LOG2[1] + LOG2[2]
    order = lambda zyx: sorted(map(tuple, zyx[:, ::-1].tolist()))  # noqa: E731  (x, y, z), sorted
    tiles = order(np.argwhere(tables.upper == INSIDE))
    children = order(np.argwhere(tables.upper == CHILD))
    out = [struct.pack("<fII", bg, len(tiles), len(children))]
    out += [struct.pack("<3if?", *(c << up for c in xyz), -background, False) for xyz in tiles]
    done = 0
    for xyz in children:
        out.append(struct.pack("<3i", *(c << up for c in xyz)))
        done = _upper_topology(tables, leaves, xyz, out, done, half)
    assert done == len(leaves.origins), (done, len(leaves.origins))
    return out


def _upper_topology(tables: _Tables, leaves: _Leaves, xyz, out: list, done: int, half: bool) -> int:
    """An upper internal node's table, then each of its lower nodes' tables and leaf masks; `done`:
    leaves written before it. Returns the leaves written after it."""
    n4, n5 = 1 << LOG2[1], 1 << LOG2[2]
    x, y, z = xyz
    node, table = _node_table(_cube(tables.lower, (x, y, z), n5), half)
    out.append(node)
    for slot in np.flatnonzero(table == CHILD).tolist():
        lx, ly, lz = x * n5 + (slot >> 2 * LOG2[2]), y * n5 + ((slot >> LOG2[2]) & (n5 - 1)), z * n5 + (slot & (n5 - 1))
        node, sub = _node_table(_cube(tables.blocks, (lx, ly, lz), n4), half)
        slots = np.flatnonzero(sub == CHILD)
        expect = np.stack([lx * n4 + (slots >> 2 * LOG2[1]), ly * n4 + ((slots >> LOG2[1]) & (n4 - 1)),
                           lz * n4 + (slots & (n4 - 1))], axis=1) * LEAF
        if not np.array_equal(leaves.origins[done:done + len(slots)], expect):
            raise AssertionError(f"vdb: the leaves of the lower node at {lx, ly, lz} are out of order")
        out.append(node + leaves.masks[done:done + len(slots)].tobytes())
        done += len(slots)
    return done


def _cube(states: np.ndarray, xyz, n: int) -> np.ndarray:
    """The n^3 entries (z, y, x) of node `xyz` (x, y, z) in `states`."""
    x, y, z = xyz
    return states[z * n:(z + 1) * n, y * n:(y + 1) * n, x * n:(x + 1) * n]
