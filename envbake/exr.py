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
inverse (both in envbake.cube: exr_cube_image, gl_cube_from_exr). envbake's cube EXR of an
equirect and `exrenvmap -li -c` of it differ by their filters only, not in the directions
(tests/test_exr.py compares them). A cube with one level is a scanline file; with mips it is tiled
and holds every ROUND_DOWN level of the N x 6N image: level k from the texture's level k (or its
faces box-filtered from the finest level it has), and past face size 1 the image keeps halving
(1x6, 1x3, 1x1), those levels box-filtered from the level above.

Pixel types: *16f -> HALF (clamped to +-65504), *32f -> FLOAT. Packed formats and r8 raise
OptionError. Channels follow OpenEXR's naming: R, G, B, A (4 channels), R, G (2), and Y (1: the
one-channel "luminance" image every EXR viewer shows as grey; the reader accepts R too).

Files are deterministic: OIIO's automatic capDate is suppressed, compression is zip.

Usage:
    from envbake import exr
    from envbake.texture import Texture
    exr.write("sky.exr", Texture("cube", levels, "rgba16f"))
    info = exr.read("sky.exr")      # info.levels[0].shape == (6 * N, N, 4)
    info.texture.levels[0].shape    # (6, N, N, 4), envbake's GL cube (cube.gl_cube_from_exr)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__, imageio
from .cube import exr_cube_image, gl_cube_from_exr
from .errors import InputError, OptionError
from .fileio import atomic_path, check_space
from .formats import FORMATS, HALF_MAX
from .texture import Texture, TextureFile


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
        images = [exr_cube_image(texture.levels[0])] if len(texture.levels) == 1 \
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
        imageio.write_exr(path, tmp, images, pixel_type == "half", _CHANNEL_NAMES[texture.channels],
                          _attributes(texture, len(images) > 1, options), options.tile_size)
    return path


def read(path) -> TextureFile:
    """Read an OpenEXR file: an envbake.texture.TextureFile, container "exr". An EXR cube keeps its
    N x 6N levels in `levels`; `texture` holds it resampled back into envbake's GL cube layout.
    Extras: envmap, pixel_type, channel_names, tiled, tile_size, level_sizes, compression, parts.
    """
    path = Path(path)
    try:
        with imageio.open_image(path) as image:
            names, attrs = image.channel_names, image.attributes
            pixel_type = _pixel_type_name(image.channel_formats)
            tile_size, parts = image.tile_size, image.subimages
            levels = image.mip_levels()
    except imageio.UnreadableImage as e:
        raise InputError(path, f"invalid EXR: {e.reason or 'unreadable'}") from None

    order = _canonical_order(names)
    if order is not None:
        levels = [lvl[..., order] for lvl in levels]
        names = [names[i] for i in order]
    fmt = _format_name(names, pixel_type)
    envmap = {"cubeface environment": "cube", "latlong environment": "latlong"}.get(
        str(attrs.get("textureformat", "")).lower())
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
    extras = {"envmap": envmap, "pixel_type": pixel_type, "channel_names": names,
              "tiled": tile_size is not None, "tile_size": tile_size,
              "level_sizes": [(int(img.shape[1]), int(img.shape[0])) for img in levels],
              "compression": str(attrs.get("compression", "")), "parts": parts}
    key_values = {k: str(v) for k, v in attrs.items() if not k.startswith("oiio:")}
    return TextureFile(path, "exr", kind, w0, w0 if kind == "cube" else h0, 0, 6 if kind == "cube" else 1,
                       fmt, key_values, levels, texture, extras)


# -- helpers ---------------------------------------------------------------------------------------

def _attributes(texture: Texture, mipmapped: bool, options: ExrOptions) -> list[tuple]:
    """The header attributes envbake writes, in the order it sets them."""
    attributes = [("compression", options.compression),
                  ("DateTime", ""),  # OIIO stamps the wall clock otherwise: files would differ per run
                  ("Software", f"envbake {__version__}")]
    attributes += [(str(key), str(value)) for key, value in sorted((texture.metadata or {}).items())]
    if mipmapped:
        attributes.append(("openexr:roundingmode", 0))  # ROUND_DOWN
    if texture.kind == "cube":  # OIIO writes the envmap = cube attribute for this texture format
        attributes.append(("textureformat", "CubeFace Environment"))
    elif mipmapped:
        attributes.append(("textureformat", "Plain Texture"))
    return attributes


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
            images.append(exr_cube_image(gl))
        else:
            images.append(_box_resize(images[-1], h, w))
    return images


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


def _pixel_type_name(channel_formats: list[str]) -> str:
    names = set(channel_formats)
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

