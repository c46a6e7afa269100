"""hdri: read an HDR environment (equirect, cube cross or strip) through OpenImageIO.

    source = read_hdri("sky.exr")          # Environment with .equirect or .faces, RGBA float32

Layouts, detected by aspect ratio (override with `layout=`):
  equirect 2:1 · hcross 4:3 · vcross 3:4 · hstrip 6:1 · vstrip 1:6
and `cube`, OpenEXR's cube environment map (N x 6N, what `exrenvmap -c` writes), taken from the
file's envmap = cube attribute (OpenImageIO's textureformat "CubeFace Environment") before the
aspect ratio: its corner-sampled faces in OpenEXR's world are resampled into GL faces (envbake.cube).
Cross and strip faces are GL cube faces as stored (envbake.cube); the horizontal cross is
      +Y
  -X  +Z  +X  -Z
      -Y
the vertical cross has +Y / -X +Z +X / -Y / -Z, with -Z turned 180 degrees; strips run +X -X +Y -Y +Z -Z.

`read_early(path)` starts the decode on a thread before the caller's heavy imports; numpy and
OpenImageIO (envbake.imageio) load only when this module reads, so that the command line can start
it first.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("envbake")

LAYOUTS = ("equirect", "hcross", "vcross", "hstrip", "vstrip", "cube")
_ASPECTS = {(2, 1): "equirect", (4, 3): "hcross", (3, 4): "vcross", (6, 1): "hstrip", (1, 6): "vstrip"}
# (column, row) of each face in the cross grids, in face order +X -X +Y -Y +Z -Z.
_HCROSS = ((2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (3, 1))
_VCROSS = ((2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (1, 3))


@dataclass
class Environment:
    path: str
    sha256: str
    width: int
    height: int
    layout: str
    equirect: np.ndarray | None = None  # (H, W, 4) float32
    faces: np.ndarray | None = None     # (6, N, N, 4) float32

    @property
    def face_size_hint(self) -> int:
        """Default cube face size: width / 4 (equirect) or the face size, as a power of two."""
        n = self.width / 4 if self.layout == "equirect" else self.faces.shape[1]
        return max(1, 1 << int(round(math.log2(max(n, 1)))))


def read_hdri(path, layout: str | None = None, inf_value: float = 65504.0,
              device: str | None = None, warn: bool = True) -> Environment:
    """Read an HDR image. NaN and negative texels become 0 and +Inf becomes `inf_value`, with a
    warning (unless `warn` is false: a second read of a source already reported); the RGBA packing
    runs on the OpenCL `device` the bake will use."""
    from . import runtime

    path = Path(path)
    early = _early.pop(str(path), None)  # a decode read_early started, taken whatever happens next
    data = _source_bytes(path)
    pixels, w, h, basetype, envmap_cube, colorspace = _read_rgb(path, early)
    layout = layout or ("cube" if envmap_cube else _detect_layout(path, w, h))
    if layout not in LAYOUTS:
        raise InputError(path, f"unknown layout '{layout}' (choose from {', '.join(LAYOUTS)})")
    if layout == "cube" and h != 6 * w:
        raise InputError(path, f"{w}x{h} is not an OpenEXR cube map (N x 6N, faces +X -X +Y -Y +Z -Z)")
    pixels = pixels.reshape(h, w, 3)
    if basetype in ("uint8", "int8", "uint16", "int16"):
        import numpy as np

        log.warning("%s: %s image is not HDR; decoding sRGB to linear", path, basetype)
        if "linear" not in colorspace:
            pixels = np.where(pixels <= 0.04045, pixels / 12.92, ((pixels + 0.055) / 1.055) ** 2.4)
    rgba, counts = pack_rgba(runtime.get(device), pixels, inf_value)
    if warn and any(counts):
        log.warning("%s: %s", path, cleaning_report(*counts, inf_value))
    env = Environment(str(path), hashlib.sha256(data).hexdigest(), w, h, layout)
    if layout == "equirect":
        env.equirect = rgba
    elif layout == "cube":
        from .cube import gl_cube_from_exr

        env.faces = gl_cube_from_exr(rgba)
    else:
        env.faces = _unfold(rgba, layout, path)
    return env


def _source_bytes(path: Path) -> bytes:
    """The file's bytes (for its digest), or InputError for a missing, folder, unreadable or empty one."""
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a folder, not an image")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror}") from None
    if not data:
        raise InputError(path, "empty file")
    return data


def _read_rgb(path: Path, early) -> tuple:
    """(RGB pixels, width, height, pixel type, whether it is an OpenEXR cube envmap, colour space in
    lower case) of an image with at least three channels; its decode taken from `early` if that has one."""
    from . import imageio

    try:
        image = imageio.open_image(path)
    except imageio.UnreadableImage as e:
        raise InputError(path, f"not a readable image ({e.reason or 'unknown format'})") from None
    with image:
        w, h, nch = image.width, image.height, image.channels
        if w <= 0 or h <= 0:
            raise InputError(path, "image has zero size")
        if nch < 3:
            raise InputError(path, f"has {nch} channel{'s' if nch != 1 else ''}; an environment needs RGB "
                                   f"(a {'single' if nch == 1 else 'two'}-channel image is not an HDRI)")
        envmap_cube = image.string_attribute("textureformat").lower() == "cubeface environment"
        colorspace = image.string_attribute("oiio:ColorSpace").lower()
        decoded = _take_early(early)
        pixels, err = decoded if decoded is not None else _decode(image)
        basetype = image.pixel_format
    if pixels is None or err or pixels.shape[:2] != (h, w):
        raise InputError(path, f"truncated or corrupt image ({err or 'short read'})")
    return pixels, w, h, basetype, envmap_cube, colorspace


def cleaning_report(nan: int, negative: int, pinf: int, inf_value: float) -> str:
    """What the packing replaced, naming only what it found: 'replaced 3 negative values with 0'."""
    def count(n, one, many):
        return f"{n} {one if n == 1 else many}"

    zeroed = " and ".join(c for c in (nan and count(nan, "NaN", "NaN"),
                                      negative and count(negative, "negative value", "negative values")) if c)
    parts = ([f"{zeroed} with 0"] if zeroed else []) + ([f"{count(pinf, '+Inf', '+Inf')} with {inf_value:g}"]
                                                        if pinf else [])
    return "replaced " + " and ".join(parts)


def _decode(image) -> tuple:
    """(pixels, OpenImageIO's error text) of an open envbake.imageio.ImageFile's first three channels."""
    return image.read_rgb()


_early: dict[str, tuple[threading.Thread, list]] = {}  # path -> (the thread decoding it, what it got)


def read_early(path) -> None:
    """Start decoding `path` on a thread, for read_hdri(path) to take. OpenImageIO lets go of the
    GIL while it decodes, so the decode overlaps the imports and set-up that follow. Any problem is
    left for read_hdri to find and report."""
    key = str(path)
    if key in _early:
        return
    got = []

    def work():
        from . import imageio

        # Leave a core to the set-up that runs meanwhile (imports, device): it holds the GIL, so it
        # runs on one core at most, and takes about as long as the decode of a large image.
        with imageio.threads(max(1, _cores() - 1)), contextlib.suppress(Exception):
            with imageio.open_image(key) as image:  # UnreadableImage: read_hdri reports it
                if image.channels >= 3:
                    got.append(_decode(image))

    # not a daemon: an early exit (a bad option) waits for OpenEXR instead of killing it mid-call
    thread = threading.Thread(target=work, name="envbake-read")
    _early[key] = (thread, got)
    thread.start()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _take_early(job) -> tuple | None:
    if job is None:
        return None
    thread, got = job
    thread.join()
    return got[0] if got else None


def _detect_layout(path, w: int, h: int) -> str:
    for (a, b), name in _ASPECTS.items():
        if w * b == h * a:
            return name
    raise InputError(path, f"unsupported aspect ratio {w}x{h}: need 2:1 equirect, 4:3 or 3:4 cross, "
                           "6:1 or 1:6 strip (or pass --layout)")


PACK_RUNS = 64  # work-items per image row in hdri.cl's pack_rgb, each one contiguous run


def pack_rgba(rt, rgb: np.ndarray, inf_value: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """(h, w, 3) half or float RGB → (h, w, 4) float32 RGBA with alpha 1, NaN and negatives (with
    -Inf) → 0, +Inf → `inf_value`; also the counts (NaN, negative, +Inf) it replaced."""
    import numpy as np

    h, w = rgb.shape[:2]
    half_src = rgb.dtype == np.float16
    src = np.ascontiguousarray(rgb, np.float16 if half_src else np.float32)
    rgba = np.empty((h, w, 4), np.float32)
    counts = np.zeros((h, PACK_RUNS, 4), np.int32)
    if rgba.size:
        dst, dst_counts = rt.wrap(rgba, writable=True), rt.wrap(counts, writable=True)
        rt.run("pack_rgb", (PACK_RUNS, h), rt.wrap(src), np.int32(half_src), np.int32(w),
               np.float32(inf_value), dst, dst_counts)
        rt.to_host(dst, out=rgba)
        rt.to_host(dst_counts, out=counts)
    total = counts.reshape(-1, 4).sum(axis=0, dtype=np.int64)
    return rgba, (int(total[0]), int(total[1]), int(total[2]))


def _tiles(layout: str):
    """Grid (columns, rows) and, per face, (column, row, turned 180 degrees)."""
    if layout == "hstrip":
        return (6, 1), [(f, 0, False) for f in range(6)]
    if layout == "vstrip":
        return (1, 6), [(0, f, False) for f in range(6)]
    cells = _HCROSS if layout == "hcross" else _VCROSS
    grid = (4, 3) if layout == "hcross" else (3, 4)
    return grid, [(c, r, layout == "vcross" and f == 5) for f, (c, r) in enumerate(cells)]


def _unfold(rgba: np.ndarray, layout: str, path) -> np.ndarray:
    import numpy as np

    h, w = rgba.shape[:2]
    grid, tiles = _tiles(layout)
    n = w // grid[0]
    if n < 1 or n * grid[0] != w or n * grid[1] != h:
        raise InputError(path, f"{w}x{h} does not divide into a {layout} of square faces")
    faces = np.empty((6, n, n, 4), np.float32)
    for f, (col, row, turned) in enumerate(tiles):
        tile = rgba[row * n:(row + 1) * n, col * n:(col + 1) * n]
        faces[f] = tile[::-1, ::-1] if turned else tile
    return faces


def fold(faces: np.ndarray, layout: str) -> np.ndarray:
    """The inverse of reading: lay cube faces (6, N, N, C) out as a cross or strip image."""
    import numpy as np

    n, c = faces.shape[1], faces.shape[3]
    grid, tiles = _tiles(layout)
    out = np.zeros((grid[1] * n, grid[0] * n, c), faces.dtype)
    for f, (col, row, turned) in enumerate(tiles):
        out[row * n:(row + 1) * n, col * n:(col + 1) * n] = faces[f][::-1, ::-1] if turned else faces[f]
    return out
