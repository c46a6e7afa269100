"""raw: the headerless container of the sdf stage's volumes: one channel of r16f, r32f or r8
texels, little-endian, x fastest, then y, then z, one level. Nothing in the file says its size or
format, so the JSON sidecar beside it does, and the reader is given both.

    from envbake import raw
    raw.write("bunny.raw", Texture("3d", [volume[..., None]], "r16f"))
    raw.read("bunny.raw", "r16f", (nx, ny, nz)).levels[0]      # (nz, ny, nx, 1) float32
"""

from __future__ import annotations

from pathlib import Path

from . import formats
from .containers import read_bytes
from .errors import InputError
from .fileio import write_bytes
from .texture import Texture, TextureFile

FORMATS = ("r16f", "r32f", "r8")


def write(path, texture: Texture) -> Path:
    """Write the one level of a one-channel 3D `texture` to `path`, atomically."""
    if texture.kind != "3d" or texture.format not in FORMATS or len(texture.levels) != 1:
        raise ValueError(f"raw holds one level of a 3d {', '.join(FORMATS)} texture, not "
                         f"{len(texture.levels)} of a {texture.kind} {texture.format} one")
    return write_bytes(path, formats.encode(texture.format, texture.levels[0]))


def read(path, format: str, dims) -> TextureFile:
    """The volume at `path`, of `format` (one of FORMATS) and `dims` (nx, ny, nz) voxels, as a
    TextureFile (container "raw"); InputError when the file's size disagrees with them."""
    path = Path(path)
    if format not in FORMATS:
        raise ValueError(f"raw holds {', '.join(FORMATS)}, not {format!r}")
    nx, ny, nz = dims
    value_bytes = formats.FORMATS[format].bytes_per_texel
    size = path.stat().st_size
    if size != nx * ny * nz * value_bytes:
        raise InputError(path, f"holds {size} bytes, the sidecar says {nx} x {ny} x {nz} {format} values "
                               f"({nx * ny * nz * value_bytes} bytes)")
    level = formats.decode(format, read_bytes(path), (nz, ny, nx, 1))
    return TextureFile(path, "raw", "3d", nx, ny, nz, 1, format, {}, [level], Texture("3d", [level], format))
