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

import re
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
    report: dict = field(default_factory=dict)
    """triangles, watertight, winding_consistent, degenerate_skipped, open_edges."""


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
    used = np.unique(faces)
    if not np.isfinite(vertices[used]).all():
        bad = int((~np.isfinite(vertices[used]).all(axis=1)).sum())
        raise InputError(name, f"{bad} vertices are NaN or infinite")
    welded = _weld(vertices, faces)
    keep = _non_degenerate(vertices, faces, welded)
    skipped = int(len(faces) - keep.sum())
    faces, welded = faces[keep], welded[keep]
    if len(faces) == 0:
        raise InputError(name, f"all {skipped} triangles are degenerate (zero area)")
    report = {"triangles": int(len(faces)), **_topology(welded), "degenerate_skipped": skipped}
    return Mesh(vertices, faces, report)


# -- helpers -------------------------------------------------------------------------------------

def _read(path: Path):
    if path.suffix.lower() == ".obj":
        plain = _read_plain_obj(path)
        if plain is not None:
            return plain
    import trimesh  # lazily (about 1 s): `envbake --help`, the IBL commands and plain OBJ files do not pay for it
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
    return np.asarray(loaded.vertices), np.asarray(loaded.faces)


_OBJ_IGNORED = {"vt", "vn", "vp", "o", "g", "s", "l", "usemtl", "mtllib"}


def _read_plain_obj(path: Path):
    """(vertices, faces) of an OBJ file of plain `v x y z` and `f i j k ...` records (positive
    indices, polygons fanned as trimesh does); None for anything else, which trimesh then reads."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    if "\\\n" in text:  # line continuations
        return None
    v_rows, f_rows, f_counts = [], [], []
    for line in text.splitlines():
        parts = line.split(None, 1)
        if not parts or parts[0].startswith("#"):
            continue
        key = parts[0]
        if key == "v":
            v_rows.append(parts[1] if len(parts) > 1 else "")
        elif key == "f":
            refs = parts[1].split("#", 1)[0] if len(parts) > 1 else ""
            f_rows.append(refs)
            f_counts.append(len(refs.split()))
        elif key not in _OBJ_IGNORED:
            return None
    if not v_rows or not f_rows:
        return None
    try:
        vertices = np.array(" ".join(v_rows).split(), dtype=np.float64)
    except ValueError:
        return None
    if len(vertices) != 3 * len(v_rows):  # w or colour columns: leave it to trimesh
        return None
    f_text = re.sub(r"/\S*", "", "\n".join(f_rows))
    counts = np.array(f_counts)
    if (counts < 3).any():
        return None
    try:
        with warnings.catch_warnings():  # a non-integer ends the parse early (a warning or an error)
            warnings.simplefilter("ignore", DeprecationWarning)
            index = np.fromstring(f_text, dtype=np.int64, sep=" ")
    except ValueError:
        return None
    if len(index) != counts.sum() or index.min() < 1:  # also relative (negative) indices: trimesh
        return None
    index -= 1
    if (counts == 3).all():
        return vertices.reshape(-1, 3), index.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    faces = [index[starts[counts == 3, None] + np.arange(3)]]
    for start, n in zip(starts[counts > 3], counts[counts > 3]):
        ring = index[start:start + n]
        if n == 4:
            faces.append(ring[[[0, 1, 2], [2, 3, 0]]])
        else:
            faces.append(np.stack([np.full(n - 2, ring[0]), ring[1:-1], ring[2:]], axis=1))
    return vertices.reshape(-1, 3), np.concatenate(faces)


def _weld(vertices, faces):
    """Face indices into vertices merged by exact position."""
    _, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return inverse.reshape(-1)[faces]


def _non_degenerate(vertices, faces, welded):
    distinct = (welded[:, 0] != welded[:, 1]) & (welded[:, 1] != welded[:, 2]) & (welded[:, 0] != welded[:, 2])
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return distinct & (area2 > 0.0)


def _topology(welded):
    """Open edges, watertightness and orientation consistency of the welded triangles."""
    directed = np.concatenate([welded[:, [0, 1]], welded[:, [1, 2]], welded[:, [2, 0]]])
    undirected = np.sort(directed, axis=1)
    key = undirected[:, 0] * (int(welded.max()) + 1) + undirected[:, 1]  # one int64 per edge: fast unique
    _, edge_id, uses = np.unique(key, return_inverse=True, return_counts=True)
    edge_id = edge_id.reshape(-1)
    open_edges = int((uses == 1).sum())
    manifold = bool((uses == 2).all())
    # Consistent winding: each edge shared by two faces is traversed once each way.
    forward = (directed[:, 0] < directed[:, 1]).astype(np.int64)
    forward_count = np.bincount(edge_id, weights=forward, minlength=len(uses))
    shared = uses == 2
    consistent = bool((forward_count[shared] == 1).all())
    return {"watertight": manifold, "winding_consistent": consistent, "open_edges": open_edges}
