"""cube: envbake's direction conventions in numpy — the twin of kernels/common.h.

World: right-handed, +Y up (glTF).
Equirect: u = 0.5 + atan2(z, x) / 2π, v = acos(y) / π, v = 0 on the top row; the image centre
looks toward +X, u = 0.75 toward +Z.
Cube: faces +X, -X, +Y, -Y, +Z, -Z (0..5) with the OpenGL/Vulkan major-axis table; texel
(column i, row j) of an N-face is centred at s = (i + 0.5)/N, t = (j + 0.5)/N, row 0 first in memory.

Used by the tests as an independent statement of the conventions, and by envbake.exr (and the
cube layout of envbake.hdri) to resample faces between envbake's cube and OpenEXR's own cube
environment map (the last part of this module; envbake.exr's docstring describes that layout).
"""

from __future__ import annotations

import numpy as np

FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")


def face_direction(face: int, s, t) -> np.ndarray:
    """Unnormalised direction of face coordinates (s, t) in [0, 1]; broadcasts over s and t."""
    sc = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    tc = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    one = np.ones_like(sc + tc)
    sc, tc = sc * one, tc * one
    x, y, z = {
        0: (one, -tc, -sc),
        1: (-one, -tc, sc),
        2: (sc, one, tc),
        3: (sc, -one, -tc),
        4: (sc, -tc, one),
        5: (-sc, -tc, -one),
    }[face]
    return np.stack([x, y, z], axis=-1)


def direction_to_face(d: np.ndarray):
    """(face, s, t) for directions d (..., 3): the major axis picks the face (ties: x, then y)."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    face = np.where(use_x, np.where(x > 0, 0, 1), np.where(use_y, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    ma = np.where(use_x, ax, np.where(use_y, ay, az))
    sc = np.select([face == 0, face == 1, face == 2, face == 3, face == 4], [-z, z, x, x, x], -x)
    tc = np.select([face == 0, face == 1, face == 2, face == 3, face == 4], [-y, -y, z, -z, -y], -y)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 0.5 * (sc / ma + 1.0)
        t = 0.5 * (tc / ma + 1.0)
    return face, s, t


def texel_directions(n: int) -> np.ndarray:
    """Unit directions of every texel centre of an n-face cube, shape (6, n, n, 3)."""
    c = (np.arange(n) + 0.5) / n
    s, t = np.meshgrid(c, c)  # s along columns, t along rows
    d = np.stack([face_direction(f, s, t) for f in range(6)])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def texel_solid_angles(n: int) -> np.ndarray:
    """Exact solid angle of every texel of an n-face cube, shape (n, n) (the same on all faces)."""
    e = np.linspace(-1.0, 1.0, n + 1)

    def area(x, y):  # solid angle of the face rectangle [0, x] x [0, y] seen from the centre
        return np.arctan2(x * y, np.sqrt(x * x + y * y + 1.0))

    x0, y0 = np.meshgrid(e[:-1], e[:-1])
    x1, y1 = np.meshgrid(e[1:], e[1:])
    return area(x1, y1) - area(x0, y1) - area(x1, y0) + area(x0, y0)


def direction_to_equirect(d: np.ndarray):
    """(u, v) in [0, 1] for unit directions d (..., 3)."""
    d = np.asarray(d, dtype=np.float64)
    u = 0.5 + np.arctan2(d[..., 2], d[..., 0]) / (2.0 * np.pi)
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / np.pi
    return u, v


def equirect_direction(u, v) -> np.ndarray:
    """Unit direction of equirect coordinates (u, v)."""
    phi = (np.asarray(u, dtype=np.float64) - 0.5) * 2.0 * np.pi
    theta = np.asarray(v, dtype=np.float64) * np.pi
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), np.cos(theta), st * np.sin(phi)], axis=-1)


def rotate_y(d: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate directions about +Y by `degrees` (right-handed: +X turns toward -Z)."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    d = np.asarray(d, dtype=np.float64)
    return np.stack([c * d[..., 0] + s * d[..., 2], d[..., 1], -s * d[..., 0] + c * d[..., 2]], axis=-1)


def sample_equirect_bilinear(image: np.ndarray, u, v) -> np.ndarray:
    """Bilinear lookup of an equirect image (H, W, C) at (u, v); wraps in u, clamps in v."""
    h, w = image.shape[:2]
    x = np.asarray(u, dtype=np.float64) * w - 0.5
    y = np.asarray(v, dtype=np.float64) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x0 = x0.astype(np.int64) % w
    x1 = (x0 + 1) % w
    y0i = np.clip(y0.astype(np.int64), 0, h - 1)
    y1i = np.clip(y0.astype(np.int64) + 1, 0, h - 1)
    img = image.astype(np.float64, copy=False)
    top = img[y0i, x0] * (1 - fx) + img[y0i, x1] * fx
    bottom = img[y1i, x0] * (1 - fx) + img[y1i, x1] * fx
    return top * (1 - fy) + bottom * fy


def sample_cube_bilinear(faces: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Seamless bilinear lookup of a cube (6, N, N, C) in directions d (..., 3).

    Taps that fall off a face are taken from the texel of the neighbouring face that contains
    the tap's direction (the face plane extended), so filtering crosses edges without seams.
    """
    n = faces.shape[1]
    face, s, t = direction_to_face(d)
    x = s * n - 0.5
    y = t * n - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    out = 0.0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        out = out + w * _texel(faces, face, x0 + dx, y0 + dy)
    return out


def _texel(faces, face, i, j):
    """Texel (i, j) of `face`; indices off the face wrap onto the neighbour along the extended plane."""
    n = faces.shape[1]
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    f = face.copy()
    ii = i.astype(np.int64)
    jj = j.astype(np.int64)
    if not np.all(inside):
        out = ~inside
        d = np.empty(i.shape + (3,))
        for k in range(6):
            sel = out & (face == k)
            if np.any(sel):
                d[sel] = face_direction(k, (i[sel] + 0.5) / n, (j[sel] + 0.5) / n)
        f2, s2, t2 = direction_to_face(d[out])
        f[out] = f2
        ii[out] = np.clip(np.floor(s2 * n), 0, n - 1)
        jj[out] = np.clip(np.floor(t2 * n), 0, n - 1)
    return faces[f, jj, ii].astype(np.float64)


# -- OpenEXR's cube environment map (ImfEnvmap.h / ImfEnvmap.cpp) ---------------------------------
# One N x 6N image, faces stacked +X -X +Y -Y +Z -Z, corner-sampled, in OpenEXR's world: envbake's
# turned a quarter turn about +Y.

def exr_to_envbake(d: np.ndarray) -> np.ndarray:
    """Directions (..., 3) in OpenEXR's world -> envbake's: (x, y, z) -> (z, y, -x), a quarter turn
    about +Y (cube.rotate_y by +90 degrees): OpenEXR's lat-long centre, +Z, is envbake's, +X."""
    return np.stack([d[..., 2], d[..., 1], -d[..., 0]], axis=-1)


def envbake_to_exr(d: np.ndarray) -> np.ndarray:
    """The inverse of exr_to_envbake: (x, y, z) -> (-z, y, x)."""
    return np.stack([-d[..., 2], d[..., 1], d[..., 0]], axis=-1)


def exr_cube_image(gl_faces: np.ndarray) -> np.ndarray:
    """GL cube (6, N, N, C) -> OpenEXR cube image (6N, N, C), each texel sampled at OpenEXR's direction."""
    n = gl_faces.shape[1]
    image = np.empty((6 * n, n, gl_faces.shape[-1]), dtype=np.float32)
    ring = np.ones((n, n), dtype=bool)
    ring[1:-1, 1:-1] = False
    for face in range(6):
        d = exr_to_envbake(_exr_texel_directions(face, n))
        block = image[face * n:(face + 1) * n]
        if n > 2:
            block[1:-1, 1:-1] = _inner_texels(gl_faces, d[1:-1, 1:-1])
        block[ring] = sample_cube_bilinear(gl_faces, d[ring])  # on the cube's edges: seamless lookup
    return image


def _inner_texels(gl_faces: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Bilinear lookup at the inner texels' directions d (rows, cols, 3) of one EXR face.

    They all lie inside one GL face and their taps stay on it. Both faces are axis-aligned grids on
    the same plane, so GL's s runs along one block axis and t along the other: two 1D lookups.
    """
    n = gl_faces.shape[1]
    gl_face, s_row, t_row = direction_to_face(d[0])     # along the first inner row
    _, s_col, t_col = direction_to_face(d[:, 0])        # along the first inner column
    face = gl_faces[gl_face[0]]
    if np.ptp(s_row) > 0:  # s along the block's columns
        return _separable_bilinear(face, s_row * n - 0.5, t_col * n - 0.5)
    return _separable_bilinear(face, s_col * n - 0.5, t_row * n - 0.5).transpose(1, 0, 2)


def _separable_bilinear(face: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """face (N, N, C) sampled at every (x[i], y[j]) in texel coordinates -> (len(y), len(x), C),
    taps clamped to the face."""
    n = face.shape[0]
    x0 = np.clip(np.floor(x), 0, max(n - 2, 0)).astype(np.int64)
    y0 = np.clip(np.floor(y), 0, max(n - 2, 0)).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, n - 1), np.minimum(y0 + 1, n - 1)
    fx = (x - x0).astype(np.float32)[None, :, None]
    fy = (y - y0).astype(np.float32)[:, None, None]
    left = np.take(face, x0, axis=1)  # np.take: far faster than fancy indexing on axis 1
    columns = np.take(face, x1, axis=1) - left
    columns *= fx
    columns += left
    top = np.take(columns, y0, axis=0)
    out = np.take(columns, y1, axis=0) - top
    out *= fy
    out += top
    return out


def _exr_texel_directions(face: int, n: int) -> np.ndarray:
    """OpenEXR's direction (its own world) of every texel (row, column) of `face`'s n x n block.

    Inverts CubeMap::pixelPosition (face-local position -> image pixel) to get the position in face,
    then applies CubeMap::direction (corner-sampled: position 0 and n-1 map to -1 and +1).
    """
    r, col = np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64), indexing="ij")
    last = n - 1.0
    px, py = {  # position in face (pif.x, pif.y) of image texel (col, row within the block)
        0: (last - r, col),
        1: (last - r, last - col),
        2: (col, last - r),
        3: (col, r),
        4: (last - col, last - r),
        5: (col, last - r),
    }[face]
    if n > 1:
        a, b = px / last * 2.0 - 1.0, py / last * 2.0 - 1.0
    else:
        a, b = np.zeros_like(px), np.zeros_like(py)
    one = np.ones_like(a)
    return np.stack({
        0: (one, a, b),
        1: (-one, a, b),
        2: (a, one, b),
        3: (a, -one, b),
        4: (a, b, one),
        5: (a, b, -one),
    }[face], axis=-1)


def gl_cube_from_exr(image: np.ndarray) -> np.ndarray:
    """OpenEXR cube image (6N, N, C) -> GL cube (6, N, N, C): each GL texel centre is looked up in the
    EXR face that holds it (CubeMap::faceAndPixelPosition and pixelPosition), bilinear within that face.

    GL texel centres never lie on a cube edge and EXR faces are corner-sampled, so every lookup stays
    inside one EXR face; as in the writer, the two grids share a plane, so it is two 1D lookups.
    A file's Inf texels make NaN where a lookup weighs them by zero: envbake info shows the file as
    it is, and read_hdri has replaced them before this.
    """
    n = image.shape[1]
    centres = (np.arange(n) + 0.5) / n
    faces = []
    for gl_face in range(6):
        # along the GL face's first row (s varies), then its first column (t varies)
        face, col_r, row_r = _exr_pixel_position(envbake_to_exr(face_direction(gl_face, centres, centres[0])), n)
        _, col_c, row_c = _exr_pixel_position(envbake_to_exr(face_direction(gl_face, centres[0], centres)), n)
        block = image[face[0] * n:(face[0] + 1) * n]
        with np.errstate(invalid="ignore"):
            if np.ptp(col_r) > 0:  # EXR columns run along GL rows
                faces.append(_separable_bilinear(block, col_r, row_c))
            else:
                faces.append(_separable_bilinear(block, col_c, row_r).transpose(1, 0, 2))
    return np.stack(faces)


def _exr_pixel_position(d: np.ndarray, n: int):
    """(face, column, row within the face's block) of directions d (..., 3) in OpenEXR's world, from
    CubeMap::faceAndPixelPosition followed by CubeMap::pixelPosition."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    major = np.where(use_x, ax, np.where(use_y, ay, az))
    face = np.where(use_x, np.where(x > 0, 0, 1), np.where(use_y, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    last = n - 1.0
    pif_x = (np.where(use_x, y, x) / major + 1.0) / 2.0 * last
    pif_y = (np.where(use_x | use_y, z, y) / major + 1.0) / 2.0 * last
    col = np.select([face == 0, face == 1, face == 4], [pif_y, last - pif_y, last - pif_x], pif_x)
    row = np.where(face == 3, pif_y, last - np.where(face <= 1, pif_x, pif_y))
    return face, col, row
