"""Reference SDF pieces in plain numpy (float64), for tests and benchmarks: slow, simple, exact.

- point_triangle_distance(points, triangles): exact distance by projection onto the plane when the
  foot lies inside the triangle, else the nearest of the three edge segments (a different route
  from the kernel's Voronoi-region walk).
- distance(points, triangles): min over all triangles (brute force, chunked).
- winding_number(points, triangles): exact generalised winding number, sum of solid angles / 4 pi.
- box_sdf / sphere_sdf / torus_sdf: closed-form signed distances.
"""

from __future__ import annotations

import numpy as np


# Vectors as (x, y, z) tuples of arrays that broadcast (points (P, 1), triangles (1, T)): the
# arithmetic of np.cross and np.einsum written out, without their (P, T, 3) temporaries.

def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _segment_distance2(p, a, b):
    """Squared distance from points p to segments a-b."""
    ab, ap = _sub(b, a), _sub(p, a)
    denom = _dot(ab, ab)
    t = np.clip(_dot(ap, ab) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)
    d = tuple(ap[c] - t * ab[c] for c in range(3))
    return _dot(d, d)


def point_triangle_distance(points, triangles) -> np.ndarray:
    """(P, T) exact distances from points (P, 3) to triangles (T, 3, 3)."""
    p = np.asarray(points, np.float64)
    tri = np.asarray(triangles, np.float64)
    p = tuple(p[:, c, None] for c in range(3))
    a, b, c = (tuple(tri[None, :, k, i] for i in range(3)) for k in range(3))
    n = _cross(_sub(b, a), _sub(c, a))
    nn = _dot(n, n)
    # Foot of the perpendicular and its barycentric test (edge functions against the normal).
    h = _dot(_sub(p, a), n) / nn
    foot = tuple(p[i] - h * n[i] for i in range(3))
    inside = np.ones(h.shape, bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= _dot(_cross(_sub(v, u), _sub(foot, u)), n) >= 0.0
    plane2 = h * h * nn
    edge2 = np.minimum(np.minimum(_segment_distance2(p, a, b), _segment_distance2(p, b, c)),
                       _segment_distance2(p, c, a))
    return np.sqrt(np.where(inside, plane2, edge2))


def distance(points, triangles, chunk: int = 1_000_000) -> np.ndarray:
    """Unsigned distance from each point to the nearest triangle (brute force, in blocks)."""
    points = np.asarray(points, np.float64)
    triangles = np.asarray(triangles, np.float64)
    out = np.empty(len(points))
    rows = max(1, min(len(points), chunk // max(1, len(triangles))))
    cols = max(1, chunk // rows)
    for i in range(0, len(points), rows):
        block = points[i:i + rows]
        best = np.full(len(block), np.inf)
        for j in range(0, len(triangles), cols):
            best = np.minimum(best, point_triangle_distance(block, triangles[j:j + cols]).min(axis=1))
        out[i:i + rows] = best
    return out


def winding_number(points, triangles, chunk: int = 1_000_000) -> np.ndarray:
    """Exact generalised winding number (Jacobson 2013): sum of signed solid angles / 4 pi."""
    points = np.asarray(points, np.float64)
    triangles = np.asarray(triangles, np.float64)
    out = np.zeros(len(points))
    rows = max(1, chunk // max(1, len(triangles)))
    corners = [tuple(triangles[None, :, k, i] for i in range(3)) for k in range(3)]   # (1, T) each
    for i in range(0, len(points), rows):
        p = tuple(points[i:i + rows, c, None] for c in range(3))                      # (P, 1) each
        a, b, c = (_sub(corner, p) for corner in corners)                              # (P, T) each
        la, lb, lc = (np.sqrt(_dot(v, v)) for v in (a, b, c))
        det = _dot(a, _cross(b, c))
        div = la * lb * lc + _dot(a, b) * lc + _dot(a, c) * lb + _dot(b, c) * la
        out[i:i + rows] = (2.0 * np.arctan2(det, div)).sum(axis=1) / (4.0 * np.pi)
    return out


def box_sdf(points, half_extents) -> np.ndarray:
    """Signed distance to an origin-centred box with the given half extents."""
    q = np.abs(np.asarray(points, np.float64)) - np.asarray(half_extents, np.float64)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(q.max(axis=-1), 0.0)


def sphere_sdf(points, radius) -> np.ndarray:
    return np.linalg.norm(np.asarray(points, np.float64), axis=-1) - radius


def torus_sdf(points, major, minor) -> np.ndarray:
    """Signed distance to a torus around z (as trimesh.creation.torus builds it)."""
    p = np.asarray(points, np.float64)
    ring = np.hypot(p[..., 0], p[..., 1]) - major
    return np.hypot(ring, p[..., 2]) - minor
