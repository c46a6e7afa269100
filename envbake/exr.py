"""exr: OpenEXR container, written and read through OpenImageIO.

A 2D texture with one level becomes a scanline file; with mips it becomes a tiled mip-mapped file
(ROUND_DOWN) holding every level OpenEXR expects down to 1 x 1 (levels the texture lacks are
box-filtered from the last one it has).

A cube becomes OpenEXR's cube environment map (envmap = cube): one N x 6N image, faces stacked +X
-X +Y -Y +Z -Z in OpenEXR's own orientation (ImfEnvmap.h / ImfEnvmap.cpp). OpenEXR's world is
envbake's turned a quarter turn about +Y: its lat-long map (LatLongMap::direction) looks toward +Z
at the image centre and -X at u = 0.75, where envbake's equirect looks toward +X and +Z, and the
same lat-long pixel is the same direction in both. So OpenEXR's (x, y, z) is envbake's (z, y, -x),
and OpenEXR's +X, -X, +Z, -Z faces show GL's -Z, +Z, +X, -X faces (+-Y stay). OpenEXR's faces are
also corner-sampled: a face's first and last texel centres lie on the cube's edges. So the faces
are not copied but resampled: every EXR texel is evaluated at OpenEXR's direction for it (turned
into envbake's world) by seamless bilinear lookup of the GL cube level; the reader does the
inverse. envbake's cube EXR of an equirect and `exrenvmap -li -c` of it agree to a median luminance
error of 0.3-1.6 % at 64^2 faces (4 % on a leafy forest): the two filters differ, not the
directions. A cube with one level is a scanline file; with mips it is tiled and holds every
ROUND_DOWN level of the N x 6N image: level k from the texture's level k (or its faces box-filtered
from the finest level it has), and past face size 1 the image keeps halving (1x6, 1x3, 1x1), those
levels box-filtered from the level above.

Pixel types: *16f -> HALF (clamped to +-65504), *32f -> FLOAT. Packed formats and r8 raise
OptionError. Channels follow OpenEXR's naming: R, G, B, A (4 channels), R, G (2), and Y (1: the
one-channel "luminance" image every EXR viewer shows as grey; the reader accepts R too).

Files are deterministic: OIIO's automatic capDate is suppressed, compression is zip.

Usage:
    from envbake import exr
    from envbake.texture import Texture
    exr.write("sky.exr", Texture("cube", levels, "rgba16f"))
    info = exr.read("sky.exr")      # info["levels"][0].shape == (6 * N, N, 4)
    faces = exr.gl_cube_from_exr(info["levels"][0])   # (6, N, N, 4), envbake's GL cube
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .cube import direction_to_face, face_direction, sample_cube_bilinear
from .errors import EnvbakeError, InputError, OptionError
from .fileio import atomic_path, check_space
from .formats import FORMATS, HALF_MAX
from .hdri import oiio_error
from .texture import Texture


@dataclass(frozen=True)
class ExrOptions:
    """How the EXR file is laid out (the texel values are fixed by the texture)."""

    tile_size: int = 64
    """Tile width and height of mip-mapped files (OpenEXR's own sample cube maps use 64)."""

    compression: str = "zip"
    """OpenEXR compression, lossless: none, rle, zips, zip, piz."""


EXR_DEFAULTS = ExrOptions()

_PIXEL_TYPES = {"rgba16f": "half", "rg16f": "half", "r16f": "half",
                "rgba32f": "float", "rg32f": "float", "r32f": "float"}
_CHANNEL_NAMES = {4: ("R", "G", "B", "A"), 2: ("R", "G"), 1: ("Y",)}
_LOSSLESS = ("none", "rle", "zips", "zip", "piz")
EXR_OVERHEAD = 1 << 16  # headers and tile offset tables: a few kB at the sizes envbake writes


def write(path, texture: Texture, options: ExrOptions = EXR_DEFAULTS) -> Path:
    """Write a 2D or cube `texture` to `path` as OpenEXR; returns the path.

    Raises OptionError for formats EXR cannot store (packed, r8) and for 3D textures.
    The file appears only when complete (temp file beside it, then renamed).
    """
    path = Path(path)
    if texture.format not in _PIXEL_TYPES:
        raise OptionError(f"{path}: EXR stores half or float texels; format '{texture.format}' cannot be "
                          f"written (use rgba16f, rgba32f, rg16f, rg32f, r16f or r32f, or a .ktx2/.dds output)")
    if texture.kind == "3d":
        raise OptionError(f"{path}: EXR holds 2D images and cube maps, not 3D textures (use .ktx2 or .dds)")
    if options.compression not in _LOSSLESS:
        raise OptionError(f"EXR compression must be one of {', '.join(_LOSSLESS)}, not '{options.compression}'")
    pixel_type = _PIXEL_TYPES[texture.format]
    if texture.kind == "cube":
        images = [_exr_cube_face_image(texture.levels[0])] if len(texture.levels) == 1 \
            else _cube_mip_chain(texture.levels)
    else:
        images = list(texture.levels[:1]) if len(texture.levels) == 1 else _mip_chain(texture.levels)
    if pixel_type == "half":  # beyond 65504 a half is Inf
        images = [np.clip(img, -HALF_MAX, HALF_MAX) for img in images]
    # OpenImageIO 3.1 hangs for good when a tiled (mip-mapped) EXR write meets a full disk, so the
    # disk must hold the texels uncompressed (OpenEXR stores a block that does not shrink as it is)
    # plus the headers and tile tables before the write starts.
    raw = sum(img.shape[0] * img.shape[1] * len(_CHANNEL_NAMES[texture.channels]) for img in images)
    check_space(path, raw * (2 if pixel_type == "half" else 4) + EXR_OVERHEAD)
    with atomic_path(path) as tmp:
        _write_images(path, tmp, images, pixel_type, _CHANNEL_NAMES[texture.channels],
                      texture.kind == "cube", texture.metadata, options)
    return path


def read(path) -> dict:
    """Read an OpenEXR file (contract: envbake.containers.read). An EXR cube keeps its N x 6N levels in
    "levels"; "texture" holds it resampled back into envbake's GL cube layout.
    """
    import OpenImageIO as oiio

    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(path, f"invalid EXR: {oiio_error(oiio.geterror) or 'unreadable'}")
    try:
        spec = inp.spec()
        nparts = int(spec.get_int_attribute("oiio:subimages", 1))
        names = list(spec.channelnames)
        pixel_type = _pixel_type_name(spec)
        attrs = {a.name: a.value for a in spec.extra_attribs}
        tiled = spec.tile_width > 0
        tile_size = (spec.tile_width, spec.tile_height) if tiled else None
        levels = []
        while inp.seek_subimage(0, len(levels)):
            pixels = inp.read_image(oiio.FLOAT)
            if pixels is None:
                raise InputError(path, f"invalid EXR: level {len(levels)}: {oiio_error(inp.geterror) or 'unreadable'}")
            levels.append(np.ascontiguousarray(np.asarray(pixels, dtype=np.float32).reshape(
                inp.spec().height, inp.spec().width, inp.spec().nchannels)))
        if not levels:
            raise InputError(path, f"invalid EXR: {oiio_error(inp.geterror) or 'no image data'}")
    finally:
        inp.close()

    order = _canonical_order(names)
    if order is not None:
        levels = [lvl[..., order] for lvl in levels]
        names = [names[i] for i in order]
    fmt = _format_name(names, pixel_type)
    textureformat = str(attrs.get("textureformat", ""))
    envmap = {"cubeface environment": "cube", "latlong environment": "latlong"}.get(textureformat.lower())
    h0, w0 = levels[0].shape[:2]
    kind = "cube" if envmap == "cube" else "2d"
    if kind == "cube" and h0 != 6 * w0:
        raise InputError(path, f"invalid EXR: a cube envmap must be N x 6N pixels, not {w0} x {h0}")

    texture = None
    if fmt in FORMATS:
        if kind == "cube":
            gl = [gl_cube_from_exr(img) for img in levels if img.shape[0] == 6 * img.shape[1]]
            texture = Texture("cube", gl, fmt)
        else:
            texture = Texture("2d", levels, fmt)
    return {
        "container": "exr",
        "type": kind,
        "width": w0,
        "height": w0 if kind == "cube" else h0,
        "depth": 0,
        "faces": 6 if kind == "cube" else 1,
        "format": fmt,
        "key_values": {k: str(v) for k, v in attrs.items() if not k.startswith("oiio:")},
        "levels": levels,
        "texture": texture,
        # EXR specifics
        "envmap": envmap,
        "pixel_type": pixel_type,
        "channel_names": names,
        "tiled": tiled,
        "tile_size": tile_size,
        "level_sizes": [(int(img.shape[1]), int(img.shape[0])) for img in levels],
        "compression": str(attrs.get("compression", "")),
        "parts": nparts,
    }


# -- helpers ---------------------------------------------------------------------------------------

def _write_images(target: Path, tmp: Path, images, pixel_type, channel_names, is_cube, metadata, options):
    """One image: a scanline file. Several: a tiled ROUND_DOWN mip-map, one AppendMIPLevel per level."""
    import OpenImageIO as oiio

    h, w = images[0].shape[:2]
    spec = oiio.ImageSpec(w, h, len(channel_names), oiio.HALF if pixel_type == "half" else oiio.FLOAT)
    spec.channelnames = channel_names
    spec.attribute("compression", options.compression)
    spec.attribute("DateTime", "")  # OIIO stamps the wall clock otherwise: files would differ per run
    spec.attribute("Software", f"envbake {__version__}")
    for key, value in sorted((metadata or {}).items()):
        spec.attribute(str(key), str(value))
    mipmapped = len(images) > 1
    if mipmapped:
        spec.tile_width = spec.tile_height = options.tile_size
        spec.attribute("openexr:roundingmode", 0)  # ROUND_DOWN
    if is_cube:  # OIIO writes the envmap = cube attribute for this texture format
        spec.attribute("textureformat", "CubeFace Environment")
    elif mipmapped:
        spec.attribute("textureformat", "Plain Texture")

    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise EnvbakeError(f"{target}: OpenImageIO has no EXR writer: {_one_line(oiio.geterror())}")
    try:
        if not out.open(str(tmp), spec, "create"):
            raise EnvbakeError(f"{target}: cannot write EXR: {_one_line(out.geterror())}")
        for level, img in enumerate(images):
            if level > 0:
                lh, lw = img.shape[:2]
                level_spec = oiio.ImageSpec(spec)
                level_spec.width, level_spec.height = lw, lh
                level_spec.full_width, level_spec.full_height = lw, lh
                if not out.open(str(tmp), level_spec, "AppendMIPLevel"):
                    raise EnvbakeError(f"{target}: cannot write EXR level {level}: {_one_line(out.geterror())}")
            if not out.write_image(np.ascontiguousarray(img, dtype=np.float32)):
                raise EnvbakeError(f"{target}: cannot write EXR level {level}: {_one_line(out.geterror())}")
        if not out.close():
            raise EnvbakeError(f"{target}: cannot write EXR: {_one_line(out.geterror())}")
    finally:
        del out  # the file is complete only once the ImageOutput is gone


def _mip_level_sizes(width: int, height: int):
    """OpenEXR's MIPMAP_LEVELS / ROUND_DOWN level sizes: both halve (floor, at least 1) until 1 x 1."""
    sizes = [(width, height)]
    while sizes[-1] != (1, 1):
        w, h = sizes[-1]
        sizes.append((max(1, w // 2), max(1, h // 2)))
    return sizes


def _mip_chain(levels):
    """Every level a ROUND_DOWN mip-map of levels[0] has: the texture's own where it has them, else
    box-filtered from the level above."""
    h0, w0 = levels[0].shape[:2]
    images = []
    for k, (w, h) in enumerate(_mip_level_sizes(w0, h0)):
        if k < len(levels):
            if levels[k].shape[:2] != (h, w):
                raise ValueError(f"level {k} is {levels[k].shape[1]} x {levels[k].shape[0]}; "
                                 f"an EXR mip-map needs {w} x {h}")
            images.append(levels[k])
        else:
            images.append(_box_resize(images[-1], h, w))
    return images


def _cube_mip_chain(levels):
    """The N x 6N mip chain of an EXR cube: face levels resampled from the GL cube levels (or box-
    filtered GL faces where the texture has no such level), then the 1x3, 1x1 tail box-filtered."""
    n = levels[0].shape[1]
    images = []
    gl = levels[0]
    for k, (w, h) in enumerate(_mip_level_sizes(n, 6 * n)):
        if h == 6 * w:
            if k < len(levels) and levels[k].shape[1] == w:
                gl = levels[k]
            elif gl.shape[1] != w:
                gl = np.stack([_box_resize(face, w, w) for face in gl])
            images.append(_exr_cube_face_image(gl))
        else:
            images.append(_box_resize(images[-1], h, w))
    return images


def exr_to_envbake(d: np.ndarray) -> np.ndarray:
    """Directions (..., 3) in OpenEXR's world -> envbake's: (x, y, z) -> (z, y, -x), a quarter turn
    about +Y (cube.rotate_y by +90 degrees): OpenEXR's lat-long centre, +Z, is envbake's, +X."""
    return np.stack([d[..., 2], d[..., 1], -d[..., 0]], axis=-1)


def envbake_to_exr(d: np.ndarray) -> np.ndarray:
    """The inverse of exr_to_envbake: (x, y, z) -> (-z, y, x)."""
    return np.stack([-d[..., 2], d[..., 1], d[..., 0]], axis=-1)


def _exr_cube_face_image(gl_faces: np.ndarray) -> np.ndarray:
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


def _box_resize(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-weighted box filter of (H, W, C) to (height, width): each output texel averages the input
    area it covers (energy preserving, any ratio)."""
    out = _box_axis(np.asarray(image, dtype=np.float64), height, axis=0)
    return _box_axis(out, width, axis=1).astype(np.float32)


def _box_axis(a: np.ndarray, n_out: int, axis: int) -> np.ndarray:
    n_in = a.shape[axis]
    if n_out == n_in:
        return a
    a = np.moveaxis(a, axis, 0)
    if n_in == 2 * n_out:
        out = 0.5 * (a[0::2] + a[1::2])
    else:
        scale = n_in / n_out
        lo = np.arange(n_out) * scale
        hi = lo + scale
        taps = int(np.ceil(scale)) + 1
        first = np.floor(lo).astype(np.int64)
        out = 0.0
        for k in range(taps):
            i = first + k
            weight = np.clip(np.minimum(hi, i + 1) - np.maximum(lo, i), 0.0, None) / scale
            weight = weight.reshape((-1,) + (1,) * (a.ndim - 1))
            out = out + weight * a[np.minimum(i, n_in - 1)]
    return np.moveaxis(out, 0, axis)


def _pixel_type_name(spec) -> str:
    names = {str(f) for f in (list(spec.channelformats) or [spec.format])}
    return names.pop() if len(names) == 1 else "mixed"


def _canonical_order(names):
    """Indices that put the channels in envbake's order (R, G, B, A / R, G / one channel), or None."""
    for wanted in (("R", "G", "B", "A"), ("R", "G", "B"), ("R", "G")):
        if sorted(names) == sorted(wanted):
            return [names.index(c) for c in wanted]
    return None


def _format_name(names, pixel_type: str) -> str:
    """envbake's format name where the layout is one of envbake's, else a descriptive name."""
    bits = {"half": "16f", "float": "32f"}.get(pixel_type)
    if bits is None:
        return f"{'/'.join(names)} {pixel_type}"
    if len(names) == 1:
        return f"r{bits}"
    layout = "".join(names).lower()
    if layout in ("rgba", "rg", "rgb"):
        return layout + bits
    return f"{'/'.join(names)} {pixel_type}"


def _one_line(message: str) -> str:
    return " ".join(str(message).split()) or "unreadable"
