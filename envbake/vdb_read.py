"""vdb_read: describe an OpenVDB file (.vdb) for `envbake info`: its grids, their class, transform,
background, active voxels and tiles, bounds and the range of the active values.

    report = envbake.vdb_read.describe("bunny.vdb")   # dict, JSON-ready

Reads file format 222 .. 224 (OpenVDB 3 to 12) as envbake.vdb writes it and as OpenVDB does (the
layout: docs/formats.md). Trees of float and double values with OpenVDB's 5-4-3 configuration are
walked node by node; other grids are described by their metadata and transform. Values in Blosc
buffers of a codec other than zlib or Zstandard (OpenVDB's own use LZ4) are skipped (their sizes are
stored), so such a grid's value range is not reported; its topology is. Every length, count and offset is checked against the bytes there are: a corrupt file
is an InputError naming it, never a crash, a hang or an allocation the file does not back.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

from . import blosc
from .containers import read_bytes
from .errors import InputError
from .vdb import COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC, COMPRESS_ZIP, HALF_SUFFIX, MAGIC

OLDEST, NEWEST = 222, 224   # node-mask compression (OpenVDB 3.0) .. multipass I/O (6.0 to 12)
TREES = {"Tree_float_5_4_3": 4, "Tree_double_5_4_3": 8}   # value bytes of the trees walked
VALUE_DTYPES = {2: "<f2", 4: "<f4", 8: "<f8"}
MASKED = (3, 4, 5)          # metadata bytes followed by a selection mask
ONE_VALUE, TWO_VALUES, ALL_VALUES = (2, 4, 5), 5, 6
# map type -> doubles stored (math/Maps.h read(): Vec3d members, or a Mat4d)
MAPS = {"UniformScaleTranslateMap": 18, "ScaleTranslateMap": 18, "UniformScaleMap": 15, "ScaleMap": 15,
        "TranslationMap": 3, "AffineMap": 16, "UnitaryMap": 16}
META_SCALARS = {"bool": "<?", "int32": "<i", "int64": "<q", "float": "<f", "double": "<d",
                "vec3i": "<3i", "vec3s": "<3f", "vec3d": "<3d", "vec2i": "<2i", "vec2s": "<2f", "vec2d": "<2d"}


class _Stream:
    """The file's bytes and a read position; every read checks that the bytes are there."""

    def __init__(self, path, data: bytes):
        self.path, self.data, self.pos = path, data, 0

    def fail(self, problem: str):
        raise InputError(self.path, f"not a valid OpenVDB file: {problem} (byte {self.pos})")

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            self.fail(f"the file ends inside {what}")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str, what: str):
        return struct.unpack(fmt, self.take(struct.calcsize(fmt), what))

    def string(self, what: str) -> str:
        (n,) = self.unpack("<I", what)
        return self.take(n, what).decode("utf-8", "replace")


def describe(path) -> dict:
    """The report `envbake info` prints for a .vdb file (InputError for an invalid one)."""
    path = Path(path)
    s = _Stream(path, read_bytes(path))
    if s.unpack("<q", "the header")[0] != MAGIC:
        s.fail("no VDB magic number")
    version, major, minor, offsets = s.unpack("<IIIB", "the header")
    if not OLDEST <= version <= NEWEST:
        s.fail(f"file format version {version} (envbake reads {OLDEST} to {NEWEST})")
    uuid = s.take(36, "the header's UUID").decode("ascii", "replace")
    report = {"file": str(path), "container": "vdb", "file_version": version, "library_version": f"{major}.{minor}",
              "uuid": uuid, "metadata": _meta_map(s), "grids": []}
    (count,) = s.unpack("<i", "the grid count")
    if count < 0:
        s.fail(f"a grid count of {count}")
    for _ in range(count):
        report["grids"].append(_grid(s, bool(offsets)))
    return report


def _grid(s: _Stream, offsets: bool) -> dict:
    """One grid: its descriptor, then (at its offset, when the file stores them) its data."""
    name = s.string("a grid name")
    kind = s.string("a grid type")
    parent = s.string("an instance parent name")
    end = None
    if offsets:
        start, _, end = s.unpack("<3q", "a grid's offsets")
        if not (s.pos <= start <= end <= len(s.data)):
            s.fail(f"grid {_quote(name)} has offsets {start} .. {end} outside the file")
        s.pos = start
    half = kind.endswith(HALF_SUFFIX)
    tree = kind[:-len(HALF_SUFFIX)] if half else kind
    (compression,) = s.unpack("<I", "a grid's compression flags")
    grid = {"name": name.split("\x1e")[0], "type": tree, "half_float": half, "compression": _flags(compression)}
    meta = _meta_map(s)
    grid["class"] = meta.get("class", "unknown")
    grid["metadata"] = meta
    grid["transform"] = _transform(s)
    if parent:
        grid["instance_of"] = parent
    elif tree in TREES:
        value_bytes = 2 if half else TREES[tree]
        grid.update(_Tree(s, compression, TREES[tree], value_bytes).read(grid["transform"]))
    else:
        grid["tree"] = "not read (envbake walks float and double 5-4-3 trees)"
        if end is None:
            s.fail(f"grid {_quote(name)} of type {_quote(tree)} without offsets cannot be skipped")
    if end is not None:
        s.pos = end
    return grid


def _quote(text: str) -> str:
    """A name read from the file, for a one-line message: escaped, and cut to 40 characters."""
    return ascii(text[:40]) + ("..." if len(text) > 40 else "")


def _flags(c: int) -> str:
    names = [n for bit, n in ((COMPRESS_ZIP, "zip"), (COMPRESS_BLOSC, "blosc"), (COMPRESS_ACTIVE_MASK, "active values"))
             if c & bit]
    return " + ".join(names) if names else "none"


def _meta_map(s: _Stream) -> dict:
    (count,) = s.unpack("<i", "a metadata count")
    if count < 0:
        s.fail(f"a metadata count of {count}")
    out = {}
    for _ in range(count):
        key = s.string("a metadata name")
        kind = s.string("a metadata type")
        (size,) = s.unpack("<I", "a metadata size")
        raw = s.take(size, f"metadata {_quote(key)}")
        out[key] = _meta_value(kind, raw)
    return out


def _meta_value(kind: str, raw: bytes):
    if kind == "string":
        return raw.decode("utf-8", "replace")
    fmt = META_SCALARS.get(kind)
    if fmt is None or struct.calcsize(fmt) != len(raw):
        return f"<{kind}, {len(raw)} bytes>"
    values = [_number(v) for v in struct.unpack(fmt, raw)]
    return values[0] if len(values) == 1 else values


def _number(v):
    """A JSON-ready number (None for NaN or an infinity)."""
    if isinstance(v, bool) or isinstance(v, int):
        return v
    v = float(v)
    return v if math.isfinite(v) else None


def _transform(s: _Stream) -> dict:
    """The map: its type and what it stores, as voxel size, translation and (linear maps) the 4x4
    index-to-world matrix, row vectors as OpenVDB's (world = [i j k 1] M)."""
    kind = s.string("the transform's map type")
    if kind not in MAPS:
        s.fail(f"transform map {_quote(kind)} is not one envbake reads")
    d = np.array(s.unpack(f"<{MAPS[kind]}d", f"the {kind}"), np.float64)
    if kind in ("AffineMap", "UnitaryMap"):
        m = d.reshape(4, 4)
    else:
        m = np.eye(4)
        if kind != "TranslationMap":
            scale = d[3:6] if "Translate" in kind else d[0:3]
            m[0, 0], m[1, 1], m[2, 2] = scale
        if "Translat" in kind:
            m[3, :3] = d[0:3]
    voxel = np.sqrt((m[:3, :3] ** 2).sum(axis=1))
    return {"map": kind, "voxel_size": [_number(v) for v in voxel], "translation": [_number(v) for v in m[3, :3]],
            "matrix": [[_number(v) for v in row] for row in m]}


class _Tree:
    """A 5-4-3 tree's topology and buffers: node counts, active voxels and tiles, the active bounds
    in index space and the range of the active values."""

    def __init__(self, s: _Stream, compression: int, full_bytes: int, value_bytes: int):
        self.s, self.compression = s, compression
        self.full, self.value_bytes = full_bytes, value_bytes   # root and inactive values; stored arrays
        self.leaves: list[bytes] = []          # value masks, in file order
        self.leaf_origins: list[tuple] = []
        self.counts = {"upper": 0, "lower": 0, "leaves": 0, "root_tiles": 0, "active_tiles": 0, "inside_tiles": 0}
        self.active_tile_voxels = 0
        self.bounds = [None, None]
        self.low, self.high, self.non_finite, self.unread = math.inf, -math.inf, 0, 0

    def read(self, transform: dict) -> dict:
        s = self.s
        (buffers,) = s.unpack("<i", "the tree's buffer count")
        if buffers != 1:
            s.fail(f"a tree of {buffers} buffers")
        fmt = {4: "<f", 8: "<d"}[self.full]
        (self.background,) = s.unpack(fmt, "the background")
        tiles, children = s.unpack("<II", "the root's counts")
        for _ in range(tiles):
            x, y, z, value, active = s.unpack(f"<3i{fmt[1]}?", "a root tile")
            self._tile((x, y, z), 1 << 12, value, active)
            self.counts["root_tiles"] += 1
        for _ in range(children):
            origin = s.unpack("<3i", "an internal node's origin")
            if any(c % 4096 for c in origin):
                s.fail(f"an upper internal node at {origin}, not a multiple of 4096")
            self._internal(origin, 5)
        for origin, mask in zip(self.leaf_origins, self.leaves):
            if s.take(64, "a leaf's value mask") != mask:
                s.fail(f"the leaf at {origin} has a value mask other than its topology's")
            values = self._values(mask, 512)
            self._leaf(origin, mask, values)
        return self._summary(transform)

    def _internal(self, origin, log2: int):
        """An internal node's topology (log2 5: upper, 4: lower) and, recursively, its children's."""
        s, n = self.s, 1 << (3 * log2)
        child_mask = s.take(n // 8, "an internal node's child mask")
        value_mask = s.take(n // 8, "an internal node's value mask")
        values = self._values(value_mask, n, child_mask)
        self.counts["upper" if log2 == 5 else "lower"] += 1
        child_log2 = 4 if log2 == 5 else 3
        child_span = 1 << (child_log2 + (3 if log2 == 5 else 0))
        children = np.flatnonzero(np.unpackbits(np.frombuffer(child_mask, np.uint8), bitorder="little"))
        tiles = np.flatnonzero(np.unpackbits(np.frombuffer(value_mask, np.uint8), bitorder="little"))
        if values is not None:
            tile_values = np.delete(values, children)
            self.counts["inside_tiles"] += int((tile_values < 0).sum())
        if np.intersect1d(tiles, children).size:
            s.fail("an internal node entry that is both a child and an active tile")
        for slot in tiles.tolist():
            self._tile(self._child_origin(origin, slot, log2, child_span), child_span,
                       None if values is None else values[slot], True)
        for slot in children.tolist():
            child = self._child_origin(origin, slot, log2, child_span)
            if log2 == 5:
                self._internal(child, 4)
            else:
                self.leaves.append(s.take(64, "a leaf's value mask"))
                self.leaf_origins.append(child)
                self.counts["leaves"] += 1

    @staticmethod
    def _child_origin(origin, slot: int, log2: int, span: int):
        dim = 1 << log2
        return (origin[0] + (slot >> 2 * log2) * span, origin[1] + ((slot >> log2) & (dim - 1)) * span,
                origin[2] + (slot & (dim - 1)) * span)

    def _tile(self, origin, span: int, value, active: bool):
        if not active:
            if value is not None and value < 0:
                self.counts["inside_tiles"] += 1
            return
        self.counts["active_tiles"] += 1
        self.active_tile_voxels += span ** 3
        self._grow(np.array(origin), np.array(origin) + span - 1)
        if value is not None:
            self._range(np.array([value], np.float64))

    def _leaf(self, origin, mask: bytes, values):
        on = np.unpackbits(np.frombuffer(mask, np.uint8), bitorder="little").astype(bool)
        if not on.any():
            return
        where = np.flatnonzero(on)
        local = np.stack([where >> 6, (where >> 3) & 7, where & 7], axis=1)
        self._grow(origin + local.min(axis=0), origin + local.max(axis=0))
        if values is not None:
            self._range(values[on])

    def _grow(self, lo, hi):
        b = self.bounds
        b[0] = lo if b[0] is None else np.minimum(b[0], lo)
        b[1] = hi if b[1] is None else np.maximum(b[1], hi)

    def _range(self, values: np.ndarray):
        finite = values[np.isfinite(values)]
        self.non_finite += int(values.size - finite.size)
        if finite.size:
            self.low, self.high = min(self.low, float(finite.min())), max(self.high, float(finite.max()))

    def _values(self, value_mask: bytes, n: int, child_mask: bytes | None = None):
        """io::readCompressedValues: a node's n values (inactive ones rebuilt from the metadata byte,
        its inactive values and selection mask), float64; None where they are Blosc-compressed."""
        s, full = self.s, {4: "<f", 8: "<d"}[self.full]
        (meta,) = s.unpack("<B", "a node's value metadata")
        if meta > ALL_VALUES:
            s.fail(f"a node value metadata byte of {meta}")
        inactive0 = self.background if meta == 0 else -self.background
        inactive1 = self.background
        if meta in ONE_VALUE:
            (inactive0,) = s.unpack(full, "a node's inactive value")
            if meta == TWO_VALUES:
                (inactive1,) = s.unpack(full, "a node's second inactive value")
        selection = s.take(n // 8, "a node's selection mask") if meta in MASKED else None
        on = np.unpackbits(np.frombuffer(value_mask, np.uint8), bitorder="little").astype(bool)
        masked = bool(self.compression & COMPRESS_ACTIVE_MASK) and meta != ALL_VALUES
        count = int(on.sum()) if masked else n
        data = self._data(count)
        if data is None and count:
            return None
        stored = np.frombuffer(data or b"", VALUE_DTYPES[self.value_bytes]).astype(np.float64)
        if not masked or count == n:
            return stored
        pick = np.zeros(n, bool) if selection is None else \
            np.unpackbits(np.frombuffer(selection, np.uint8), bitorder="little").astype(bool)
        out = np.where(pick, inactive1, inactive0)
        out[on] = stored
        return out

    def _data(self, count: int):
        """io::readData: `count` values, raw, zlib-compressed or Blosc-compressed (each with its
        size first; a size <= 0 means minus the size of raw bytes); None for Blosc's."""
        s, nbytes = self.s, count * self.value_bytes
        if count == 0 and self.value_bytes != self.full:  # io::HalfWriter writes nothing for no values
            return b""
        if not self.compression & (COMPRESS_ZIP | COMPRESS_BLOSC):
            return s.take(nbytes, "a node's values")
        (size,) = s.unpack("<q", "a node's compressed size")
        if size <= 0:
            if -size != nbytes:
                s.fail(f"{-size} bytes of uncompressed values where {nbytes} were expected")
            return s.take(nbytes, "a node's values")
        packed = s.take(size, "a node's compressed values")
        if self.compression & COMPRESS_BLOSC:
            try:
                out = blosc.decompress(packed, nbytes)
            except ValueError as exc:
                s.fail(str(exc))
            self.unread += out is None
            return out
        try:
            out = zlib.decompressobj().decompress(packed, nbytes)
        except zlib.error as exc:
            s.fail(f"zlib cannot inflate a node's values ({exc})")
        if len(out) != nbytes:
            s.fail(f"a node's values inflate to {len(out)} bytes, not {nbytes}")
        return out

    def _summary(self, transform: dict) -> dict:
        masks = np.frombuffer(b"".join(self.leaves), np.uint8)
        active = int(np.unpackbits(masks).sum()) + self.active_tile_voxels
        out = {"background": _number(self.background), "active_voxels": active,
               "active_tiles": self.counts["active_tiles"], "leaf_nodes": self.counts["leaves"],
               "lower_internal_nodes": self.counts["lower"], "upper_internal_nodes": self.counts["upper"],
               "root_tiles": self.counts["root_tiles"], "inactive_inside_tiles": self.counts["inside_tiles"],
               "index_bbox": None, "world_bbox": None, "value_range": None}
        if self.bounds[0] is not None:
            lo, hi = self.bounds
            out["index_bbox"] = [lo.tolist(), hi.tolist()]
            corners = np.array([[(lo, hi)[(c >> a) & 1][a] for a in range(3)] + [1] for c in range(8)], np.float64)
            world = corners @ np.array(transform["matrix"], np.float64)
            out["world_bbox"] = [[_number(v) for v in world[:, :3].min(axis=0)],
                                 [_number(v) for v in world[:, :3].max(axis=0)]]
        if self.low <= self.high:
            out["value_range"] = [self.low, self.high]
        if self.unread:
            out["values_not_read"] = f"{self.unread} nodes in a Blosc codec envbake does not inflate (zlib and zstd only)"
        if self.non_finite:
            out["non_finite_values"] = self.non_finite
        return out


def format_text(report: dict) -> str:
    """Human-readable lines for a report from describe()."""
    lines = [f"{report['file']}: OpenVDB file version {report['file_version']} (library "
             f"{report['library_version']}), {len(report['grids'])} grid(s)"]
    for key, value in report["metadata"].items():
        lines.append(f"  file metadata {key}: {value}")
    for g in report["grids"]:
        t = g["transform"]
        lines.append(f"  grid '{g['name']}': {g['type']}{' (half float)' if g['half_float'] else ''}, class "
                     f"{g['class']}, compression {g['compression']}, {t['map']} voxel size "
                     f"{', '.join(_short(v) for v in t['voxel_size'])}, translation "
                     f"{', '.join(_short(v) for v in t['translation'])}")
        for key in ("background", "active_voxels", "active_tiles", "leaf_nodes", "lower_internal_nodes",
                    "upper_internal_nodes", "root_tiles", "inactive_inside_tiles", "index_bbox", "world_bbox",
                    "value_range", "values_not_read", "non_finite_values", "instance_of", "tree"):
            if key in g:
                lines.append(f"    {key}: {g[key]}")
        for key, value in g["metadata"].items():
            lines.append(f"    metadata {key}: {value}")
    return "\n".join(lines)


def _short(v) -> str:
    return "-" if v is None else f"{v:.6g}"
