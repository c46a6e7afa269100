"""containers: pick the container writer/reader for a path, write the JSON sidecar, and the pieces
the container modules share (magic bytes, reading a file whole, KTX key/value entries).

Containers, each written and read by its own module: ktx2 (envbake.ktx2), ktx1 (envbake.ktx1, the
filament preset's cube maps), dds (envbake.dds), exr (envbake.exr) and raw (envbake.raw, the sdf
stage's headerless volumes). Every reader returns an envbake.texture.TextureFile. `read` tells the
containers apart by their magic bytes, so it reads all but raw, whose size and format only its
sidecar knows.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

from . import __version__
from .errors import InputError, OptionError
from .fileio import write_json
from .options import CONTAINERS, check_choice
from .texture import Texture, TextureFile

_EXTENSIONS = {".ktx2": "ktx2", ".dds": "dds", ".exr": "exr", ".ktx": "ktx1", ".raw": "raw", ".bin": "raw",
               ".vdb": "vdb"}

CONVENTIONS = {
    "world": "right-handed, +Y up (glTF)",
    "equirect": "u = 0.5 + atan2(z, x)/(2 pi), v = acos(y)/pi, v = 0 on the top row; centre looks toward +X, u = 0.75 toward +Z",
    "cube": "faces +X, -X, +Y, -Y, +Z, -Z; OpenGL/Vulkan major-axis table; texel (i, j) at s = (i + 0.5)/N, t = (j + 0.5)/N, row 0 first; "
            "sample with texture(samplerCube, d)",
}


def container_for(path, container: str | None = None, writable=CONTAINERS) -> str:
    """The container `path`'s extension names. The extension decides, so a file's bytes always match
    its name: one that names no container in `writable` is an OptionError listing those that do, and
    so is a `container` (--container) that disagrees with it."""
    if container:
        check_choice("container", container, writable)
    ext = Path(path).suffix.lower()
    kind = _EXTENSIONS.get(ext)
    names = ", ".join(e for e, k in _EXTENSIONS.items() if k in writable)
    if kind not in writable:
        raise OptionError(f"{path}: '{ext or 'no extension'}' is not a container this command writes "
                          f"(it writes {names})")
    if container and container != kind:
        raise OptionError(f"{path}: --container {container} disagrees with the extension '{ext}' "
                          f"(name the file .{container}, or leave --container out)")
    return kind


def write(path, texture: Texture, container: str | None = None, zstd: int | None = None,
          manifest: dict | None = None, file=None) -> Path:
    """Write `texture` to `path` in its container and, with `manifest`, `path`.json beside it.
    `file`: a fileio.StreamedFile for `path` already holding some of a KTX2 file's texels."""
    path = Path(path)
    kind = container_for(path, container)
    if file is not None and kind != "ktx2":
        raise ValueError(f"only KTX2 files are written in pieces, not {kind}")
    if kind == "ktx2":
        from . import ktx2
        ktx2.write(path, texture, zstd_level=zstd, file=file)
    elif kind == "dds":
        from . import dds
        dds.write(path, texture)
    else:
        from . import exr
        exr.write(path, texture)
    if manifest is not None:
        write_json(sidecar_path(path), describe(path, texture, kind, manifest))
    return path


def sidecar_path(path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".json")


def describe(path, texture: Texture, container: str, manifest: dict) -> dict:
    from .formats import FORMATS
    fmt = FORMATS[texture.format]
    return {
        "envbake_version": __version__,
        **manifest,
        "file": Path(path).name,
        "container": container,
        "texture": {"type": texture.kind, "width": texture.width, "height": texture.height,
                    "depth": texture.depth, "faces": texture.faces, "levels": len(texture.levels),
                    "vk_format": fmt.vk_name, "dxgi_format": fmt.dxgi_format},
        "conventions": CONVENTIONS,
    }


# The first bytes of each container readable here.
MAGIC = {
    "ktx2": b"\xabKTX 20\xbb\r\n\x1a\n",
    "ktx1": b"\xabKTX 11\xbb\r\n\x1a\n",
    "dds": b"DDS ",
    "exr": b"\x76\x2f\x31\x01",
}


def read(path) -> TextureFile:
    """Read any supported container, by its magic bytes. Raises InputError if the file breaks its rules."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if not path.is_file():  # a folder, or a device or pipe whose reading might never end
        raise InputError(path, "is not a regular file")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    container = next((name for name, magic in MAGIC.items() if head.startswith(magic)), None)
    if container is None:
        raise InputError(path, "not a KTX2, KTX1, DDS or OpenEXR file")
    import importlib
    return importlib.import_module(f".{container}", __package__).read(path)


def read_bytes(path: Path) -> bytes:
    """The whole file, or InputError naming it."""
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None


# -- KTX key/value data (KTX 1.1 and 2.0 share it) ------------------------------------------------

def key_value_entry(key: str, value: bytes) -> bytes:
    """One key/value entry: keyAndValueByteLength, the key, NUL, the value, padding to 4 bytes."""
    entry = key.encode("utf-8") + b"\0" + value
    return struct.pack("<I", len(entry)) + entry + b"\0" * (-len(entry) % 4)


def key_value_entries(data: bytes, start: int, end: int, endian: str,
                      fail: Callable[[str], None]) -> tuple[list[tuple[int, bytes, bytes]], int]:
    """(byte position, key, value) of each entry of data[start:end], and where the last entry's
    padding ends (past `end` when the data stops inside it). `fail(problem)` raises for a length too
    short for a key and its NUL or running past `end`, or an entry without a key."""
    entries, pos = [], start
    while pos < end:
        if pos + 4 > end:
            fail("key/value data ends inside an entry's length")
        (n,) = struct.unpack_from(endian + "I", data, pos)
        if n < 2 or pos + 4 + n > end:
            fail(f"key/value entry at byte {pos} has a bad keyAndValueByteLength {n}")
        entry = data[pos + 4:pos + 4 + n]
        nul = entry.find(b"\0")
        if nul <= 0:
            fail(f"key/value entry at byte {pos} has no NUL-terminated key")
        entries.append((pos, entry[:nul], entry[nul + 1:]))
        pos += 4 + n + (-n % 4)
    return entries, pos


def value_text(value: bytes) -> str:
    """A key/value value as text: a NUL-terminated UTF-8 string without its NUL, else hex."""
    text = value[:-1] if value.endswith(b"\0") else value
    try:
        s = text.decode("utf-8")
        if "\0" not in s:
            return s
    except UnicodeDecodeError:
        pass
    return "0x" + value.hex()
