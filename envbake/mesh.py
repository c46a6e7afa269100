"""mesh: load a triangle mesh (OBJ, PLY, STL, OFF, glTF/GLB) through trimesh and check it.

    from envbake.mesh import load_mesh
    mesh = load_mesh("bunny.obj")
    mesh.vertices, mesh.faces, mesh.report   # float64 (V, 3), int64 (F, 3), dict for the sidecar

Scenes (glTF, multi-object OBJ) are flattened with their node transforms. Faces with a repeated
vertex index or zero area are skipped and counted; the topology report (watertight, winding
consistency, open edges) is computed on vertices welded by exact position, so a seam in UVs or
normals does not read as a hole.
"""

from __future__ import annotations

import contextlib
import re
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")


@dataclass
class Mesh:
    vertices: np.ndarray
    """float64 (V, 3) positions, in mesh units, after node transforms."""
    faces: np.ndarray
    """int64 (F, 3) vertex indices of the non-degenerate triangles."""
    _report: "dict | _Background" = field(default_factory=dict, repr=False)
    name: str = "mesh"
    """The file it came from (or the name given to from_arrays), for error messages."""

    @property
    def report(self) -> dict:
        """triangles, watertight, winding_consistent, open_edges, degenerate_skipped (the topology is
        computed on a thread from_arrays starts: a bake builds its BVH meanwhile)."""
        if isinstance(self._report, _Background):
            self._report = self._report.result()
        return self._report


class _Background(threading.Thread):
    """fn(*args) on a thread; result() waits for it and returns its value or raises its error. numpy
    releases the GIL in its sorts, number parsing and array loops, so this runs beside the caller
    on a second core."""

    def __init__(self, fn, *args):
        super().__init__(name="envbake-mesh")
        self._call, self._value, self._error = (fn, args), None, None
        self.start()

    def run(self):
        fn, args = self._call
        try:
            self._value = fn(*args)
        except BaseException as exc:  # handed to the caller of result()
            self._error = exc
        self._call = None

    def result(self):
        self.join()
        if self._error is not None:
            raise self._error
        return self._value


def load_mesh(path) -> Mesh:
    """Read `path` and return its non-degenerate triangles; InputError if it has none or bad values."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.suffix.lower() not in EXTENSIONS:
        raise InputError(path, f"unsupported mesh type '{path.suffix}' (use {', '.join(EXTENSIONS)})")
    vertices, faces = _read(path)
    return from_arrays(vertices, faces, name=path)


def from_arrays(vertices, faces, name="mesh") -> Mesh:
    """Check and clean in-memory arrays the same way load_mesh does (for tests and the Python API)."""
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError(name, "the mesh has no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(name, "a face refers to a vertex that does not exist")
    used = np.compress(np.bincount(faces.reshape(-1), minlength=len(vertices)) > 0, vertices, axis=0)  # quicker than []
    if not np.isfinite(used).all():
        bad = int((~np.isfinite(used).all(axis=1)).sum())
        raise InputError(name, f"{bad} vertices are NaN or infinite")
    keep = _non_degenerate(vertices, faces, float(np.abs(used).max()))
    skipped = int(len(faces) - keep.sum())
    faces = np.compress(keep, faces, axis=0)
    if len(faces) == 0:
        raise InputError(name, f"all {skipped} triangles are degenerate (zero area)")
    return Mesh(vertices, faces, _Background(_report, vertices, faces, skipped), str(name))


# -- helpers -------------------------------------------------------------------------------------

def _read(path: Path):
    if path.suffix.lower() == ".obj":
        plain = _read_plain_obj(path)
        if plain is not None:
            return plain
    import trimesh  # lazily (a slow import): `envbake --help`, the IBL commands and plain OBJ files do not pay for it
    try:
        # process=False: we weld and clean ourselves, so the report counts what the file holds.
        loaded = trimesh.load(str(path), process=False, force=None)
    except Exception as exc:  # trimesh raises many types for unreadable files
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(path, f"cannot read the mesh ({message})") from None
    if isinstance(loaded, trimesh.Scene):
        # Flatten: every geometry instance with its node's world transform.
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, geometry_name = loaded.graph[node]
            geometry = loaded.geometry.get(geometry_name)
            if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
                parts.append(geometry.copy().apply_transform(transform))
        if not parts:
            raise InputError(path, "the mesh has no triangles")
        vertices = np.concatenate([p.vertices for p in parts])
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets)])
        return vertices, faces
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(path, "the mesh has no triangles")
    vertices = np.asarray(loaded.vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3:  # e.g. OBJ vertices with two coordinates
        raise InputError(path, f"vertices have {vertices.shape[-1] if vertices.ndim == 2 else '?'} coordinates, not 3")
    return vertices, np.asarray(loaded.faces)


_OBJ_IGNORED = {"vt", "vn", "vp", "o", "g", "s", "l", "usemtl", "mtllib"}
INDEX_DIGITS = 9  # digits of a face index on the fast path, at most
DEGENERATE_CHUNK = 1 << 14  # faces tested for zero area at a time


def _read_plain_obj(path: Path):
    """(vertices, faces) of an OBJ file of `v x y z` and `f i j k ...` records (indices 1-based, or
    negative: relative to the vertices before the face, where no vertex follows it; each optionally
    with /vt/vn; polygons fanned as trimesh does, in file order; the records of _OBJ_IGNORED and
    comments skipped); None for anything else, which trimesh then reads.

    Vectorised over the whole file, with no Python loop per line: lines are told apart by their first
    bytes; the `v` lines' text goes to one numpy number parse, and so do the `f` lines' (where a
    token holds a `/`, the first number of every token is read one digit column at a time)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    lines = _obj_lines(data)
    if lines is None:
        return None
    data, starts, ends, is_v, is_f = lines
    # numpy ends a parse at a bad number with a DeprecationWarning (or, under -W error, raises it):
    # silenced once here, not in each parse: the filters are process-wide and two parses overlap
    # (every way out waits for the vertices' parse, so it never runs past the filter)
    with warnings.catch_warnings(), contextlib.ExitStack() as on_exit:
        warnings.simplefilter("ignore", DeprecationWarning)
        v_lines = np.flatnonzero(is_v)
        v_text, v_offsets = _record_text(data, starts, ends, v_lines)
        vertices = _Background(_parse_numbers, v_text, np.float64)  # beside the checks and the faces' parse
        on_exit.callback(vertices.join)
        coordinates = _tokens_per_line(_token_starts(v_text), v_offsets)
        if (coordinates < 3).any():
            raise InputError(path, f"line {v_lines[np.argmax(coordinates < 3)] + 1}: a vertex needs x, y and z")
        if (coordinates != 3).any():  # w or colour columns: trimesh
            return None
        del v_text

        f_lines = np.flatnonzero(is_f)
        f_text, f_offsets = _record_text(data, starts, ends, f_lines)
        del data, starts, ends
        corners = _face_corners(f_text, f_offsets)
        if corners is None:
            return None
        index, counts = corners
        vertices = vertices.result()
        if vertices is None or len(vertices) != 3 * len(v_lines):
            return None
        index = _vertex_indices(path, index, counts, f_lines, v_lines)
        return None if index is None else (vertices.reshape(-1, 3), _fan(index, counts))


def _obj_lines(data: bytes):
    """(data, line starts, line ends, is_v, is_f) of an OBJ file's bytes, comments after a record
    dropped; None where a line continues on the next or a record is not one the fast path reads."""
    if not data.endswith(b"\n"):
        data += b"\n"
    if b"\\" in data and (b"\\\n" in data or b"\\\r\n" in data):  # line continuations (a byte's search first)
        return None
    b = np.frombuffer(data, np.uint8)
    hashes = np.flatnonzero(b == ord("#"))
    if len(hashes) and ((hashes > 0) & (b[np.maximum(hashes - 1, 0)] != 10)).any():
        data = re.sub(rb"#[^\n]*", b"", data)  # comments after a record: drop every comment's text
        b = np.frombuffer(data, np.uint8)
    ends = np.flatnonzero(b == 10)
    starts = np.empty_like(ends)
    starts[0], starts[1:] = 0, ends[:-1] + 1
    first, second = b[starts], b[np.minimum(starts + 1, len(b) - 1)]
    third = b[np.minimum(starts + 2, len(b) - 1)]
    blank, blank3 = (second == 32) | (second == 9), (third == 32) | (third == 9)
    is_v, is_f = (first == ord("v")) & blank, (first == ord("f")) & blank
    skipped = ((first == ord("#")) | (first == 10) | (first == 13) | ((first == ord("v")) & blank3 & (
        (second == ord("t")) | (second == ord("n")) | (second == ord("p")))))
    for i in np.flatnonzero(~(is_v | is_f | skipped)):  # the few other records: o, g, usemtl, ...
        key = data[starts[i]:ends[i]].split(None, 1)
        if key and not key[0].startswith(b"#") and key[0].decode("latin-1") not in _OBJ_IGNORED:
            return None
    if not is_v.any() or not is_f.any():
        return None
    return data, starts, ends, is_v, is_f


def _face_corners(f_text, f_offsets):
    """(the corners' vertex indices as written, corners per face) of the `f` lines' text; None for
    a face of fewer than three corners or an index that is not an integer."""
    at = _token_starts(f_text)
    counts = _tokens_per_line(at, f_offsets)
    if (counts < 3).any():
        return None
    if (f_text == ord("/")).any():  # v/vt/vn: the first number of each token
        index = _parse_indices(f_text, at)
    else:  # numbers only: numpy's parser is quicker than reading digit columns
        index = _parse_numbers(f_text, np.int64)
        if index is not None and (len(index) != len(at) or (f_text == ord(".")).any() or (f_text == ord("e")).any()):
            index = None
    return None if index is None else (index, counts)


def _vertex_indices(path, index, counts, f_lines, v_lines):
    """OBJ's face indices (1-based, or negative: relative) as 0-based vertex indices; InputError for
    an index 0; None where a relative index precedes a vertex (trimesh reads those)."""
    if (index == 0).any():
        line = f_lines[np.searchsorted(np.cumsum(counts), np.argmax(index == 0), side="right")] + 1
        raise InputError(path, f"line {line}: face index 0 (OBJ indices start at 1)")
    negative = index < 0
    if negative.any():  # relative: -1 is the last vertex before the face's line
        line = f_lines[np.searchsorted(np.cumsum(counts), np.argmax(negative), side="right")]
        if v_lines[-1] > line:  # vertices after it: trimesh counts from the end of the file; so do we, there
            return None
        return np.where(negative, index + len(v_lines), index - 1)
    index -= 1
    return index


def _record_text(data: bytes, starts, ends, lines):
    """The listed lines (each with its newline) as one uint8 array with their keyword's letter
    blanked, and where each line starts in it. Consecutive lines are copied as one run."""
    run = np.flatnonzero(np.diff(lines) != 1) + 1
    run_first, run_last = lines[np.concatenate([[0], run])], lines[np.concatenate([run - 1, [len(lines) - 1]])]
    text = bytearray().join(data[s:e + 1] for s, e in zip(starts[run_first], ends[run_last]))  # one copy
    length = ends[lines] - starts[lines] + 1
    offsets = np.concatenate([[0], np.cumsum(length)[:-1]])
    array = np.frombuffer(text, np.uint8)
    array[offsets] = 32
    return array, offsets


def _token_starts(text) -> np.ndarray:
    """Positions in `text` where a whitespace-separated token starts (bytes up to space count as
    whitespace, as numpy's number parser reads them)."""
    word = text > 32
    at = np.flatnonzero(word[1:] > word[:-1])
    at += 1
    return np.concatenate([[0], at]) if word[0] else at


def _tokens_per_line(at, offsets) -> np.ndarray:
    """How many of the token starts `at` fall in each line (lines start at `offsets`)."""
    k = len(at) // len(offsets)
    if k and len(at) == k * len(offsets) and (at[::k] >= offsets).all() and (at[k - 1::k][:-1] < offsets[1:]).all():
        return np.full(len(offsets), k)  # line i holds tokens k i .. k i + k - 1: no search
    return np.diff(np.append(np.searchsorted(at, offsets), len(at)))


def _parse_indices(text, at) -> np.ndarray | None:
    """The integer at each token start `at` of `text` (optionally signed, up to a `/` or whitespace),
    read for every token at once one digit column after another; None if one is not an integer."""
    negative = text[at] == ord("-")
    at = at + negative
    last = len(text) - 1
    value = np.zeros(len(at), np.int64)
    alive = np.ones(len(at), bool)
    for column in range(INDEX_DIGITS + 1):
        byte = text[np.minimum(at + column, last)]
        digit = byte - np.uint8(48)  # wraps below '0': any non-digit is > 9
        ended = alive & (digit > 9)
        if (ended & ((byte > 32) & (byte != ord("/")) | (column == 0))).any():
            return None  # not an integer, or nothing at all after a sign
        alive &= ~ended
        if not alive.any():
            return np.where(negative, -value, value)
        value = np.where(alive, value * 10 + digit, value)
    return None  # more than INDEX_DIGITS digits


def _fan(index, counts) -> np.ndarray:
    """Triangles of polygons whose corners are `index` (counts[i] per polygon, in order), fanned as
    trimesh does (quads 0 1 2, 2 3 0; others 0 k k+1), in file order."""
    if (counts == 3).all():
        return index.reshape(-1, 3)
    per = counts - 2
    polygon = np.repeat(np.arange(len(counts)), per)
    k = np.arange(len(polygon)) - np.repeat(np.cumsum(per) - per, per)
    start = np.repeat(np.cumsum(counts) - counts, per)
    corners = np.stack([np.zeros_like(k), k + 1, k + 2], axis=1)
    quad = counts[polygon] == 4
    corners[quad & (k == 1)] = (2, 3, 0)
    return index[start[:, None] + corners]


def _parse_numbers(text, dtype):
    """Whitespace-separated numbers, or None if one does not parse (a bad token ends the parse early:
    a short array, a ValueError, or the DeprecationWarning raised as an error)."""
    try:
        return np.fromstring(text, dtype=dtype, sep=" ")
    except (ValueError, DeprecationWarning):
        return None


def _report(vertices, faces, skipped) -> dict:
    return {"triangles": int(len(faces)), **_topology(_weld(vertices, faces)), "degenerate_skipped": skipped}


def _weld(vertices, faces):
    """Face indices into vertices merged by exact position: each vertex's rank among the distinct
    positions in lexicographic (x, y, z) order. From each coordinate's rank among its axis' values,
    packed into one int64 as far as they fit (21 bits each up to 2M vertices) and ranked again:
    unstable argsorts, quicker than np.lexsort's stable ones. Distinct x values alone settle it."""
    bits = max(1, (len(vertices) - 1).bit_length())
    label, distinct = _dense_rank(vertices[:, 0])
    if distinct < len(vertices):  # else no two vertices share an x: y and z cannot reorder them
        packed = bits
        for axis in (1, 2):
            if packed + bits > 63:
                label, packed = _dense_rank(label)[0], bits
            label <<= bits
            label |= _dense_rank(vertices[:, axis])[0]
            packed += bits
        label = _dense_rank(label)[0]
    return label.astype(np.int32 if len(vertices) < 2 ** 31 else np.int64)[faces]  # half the memory


def _dense_rank(values):
    """(each value's rank among the distinct values, int64; how many are distinct). Equal as ==
    has it: 0.0 and -0.0 are one value, and every NaN one of its own, ranked last (as in np.lexsort)."""
    order = np.argsort(values)
    ordered = values[order]
    new = np.empty(len(values), bool)
    new[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=new[1:])
    count = np.cumsum(new)
    rank = np.empty(len(values), np.int64)
    rank[order] = count - 1
    return rank, int(count[-1])


def _non_degenerate(vertices, faces, reach):
    """Faces with a non-zero area (which rules out two corners at one position, welded or not: an
    edge of length 0 makes the cross product exactly 0). The mesh is scaled by a power of two
    (exact) to coordinates of at most 1 first (`reach`: the largest |coordinate| of a used vertex),
    so the cross products neither overflow at 1e200 nor underflow at 1e-200. DEGENERATE_CHUNK faces
    at a time: their float64 temporaries stay in the caches."""
    exponent = -np.frexp(reach)[1]
    axes = np.ldexp(vertices.T, exponent, out=np.empty((3, len(vertices))))  # (3, V): np.take gives (3, faces)
    keep = np.empty(len(faces), bool)
    for f0 in range(0, len(faces), DEGENERATE_CHUNK):
        corners = faces[f0:f0 + DEGENERATE_CHUNK]
        a = np.take(axes, corners[:, 0], axis=1)
        u = np.take(axes, corners[:, 1], axis=1)
        v = np.take(axes, corners[:, 2], axis=1)
        u -= a
        v -= a
        keep[f0:f0 + DEGENERATE_CHUNK] = ((u[1] * v[2] != u[2] * v[1]) | (u[2] * v[0] != u[0] * v[2])
                                          | (u[0] * v[1] != u[1] * v[0]))
    return keep


def _topology(welded):
    """Open edges, watertightness and orientation consistency of the welded triangles, from one sort
    of the edges: each edge as (smaller corner, larger corner, traversed forward: the lowest bit),
    one int64 a use, sorted in place (the topology is found beside the BVH build: its memory adds
    to the build's)."""
    f = len(welded)
    n = int(welded.max()) + 1
    key = np.empty(3 * f, np.int64)
    for i, (u, v) in enumerate(((0, 1), (1, 2), (2, 0))):
        a, b = welded[:, u], welded[:, v]
        part = key[i * f:(i + 1) * f]
        np.multiply(np.minimum(a, b), n, out=part, dtype=np.int64)
        part += np.maximum(a, b)
        part <<= 1
        part += a < b
    key.sort()
    # Neighbours in the sorted uses: their xor is 0 for the same edge the same way, 1 for the same
    # edge the other way, more for another edge. Flags per use, not per edge: no index arrays.
    step = key[1:] ^ key[:-1]
    start, end = np.ones(len(key), bool), np.ones(len(key), bool)  # the first, the last use of its edge
    np.greater(step, 1, out=start[1:])
    end[:-1] = start[1:]
    open_edges = int(np.count_nonzero(start & end))  # used once
    manifold = bool((start != end).all())  # every edge used twice: a first use, a last one, none between
    # Consistent winding: each edge shared by two faces is traversed once each way.
    pair = start[:-1] & end[1:] & ~end[:-1]  # the first use of an edge of two
    consistent = not (pair & (step == 0)).any()
    return {"watertight": manifold, "winding_consistent": consistent, "open_edges": open_edges}
