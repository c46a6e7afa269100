"""imageio: reading and writing image files, the one place envbake calls OpenImageIO for them.

    with open_image("sky.exr") as image:          # UnreadableImage if OpenImageIO cannot open it
        image.width, image.channels, image.string_attribute("textureformat")
        pixels, error = image.read_rgb()          # the first three channels
    write_png(path, rgb8)                         # preview sheets
    write_hdr(target, tmp, rgb)                   # Radiance RGBE faces (the three preset)
    write_exr(target, tmp, images, ...)           # envbake.exr's scanline and mip-mapped files
    png_rgba_bytes(rgba8)                         # Babylon .env faces (through pillow, see there)

OpenImageIO is imported only when a function runs, so that importing envbake stays light.
"""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path

import numpy as np

from .errors import EnvbakeError, InputError


class UnreadableImage(Exception):
    """OpenImageIO could not open or decode an image; `reason` is its error text on one line (or "")."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def oiio_error(get_error) -> str:
    """OpenImageIO's error text (`get_error()`) on one printable line of at most 300 characters, or
    "". The text can quote a corrupt file's bytes: then the binding cannot decode it as UTF-8
    (UnicodeDecodeError), or it holds control characters."""
    try:
        text = str(get_error())
    except UnicodeDecodeError as exc:
        text = exc.object.decode("utf-8", "replace")
    line = " ".join("".join(c if c.isprintable() else " " for c in text).split())
    return line if len(line) <= 300 else line[:299] + "…"


def open_image(path) -> ImageFile:
    """The image at `path` open for reading (use it in a `with`); UnreadableImage if it cannot be."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise UnreadableImage(oiio_error(oiio.geterror))
    return ImageFile(inp)


class ImageFile:
    """An image open for reading: its first subimage's header, and its pixels on request."""

    def __init__(self, inp):
        self._inp = inp
        self._spec = inp.spec()

    def __enter__(self) -> ImageFile:
        return self

    def __exit__(self, *exc) -> None:
        self._inp.close()

    @property
    def width(self) -> int:
        return self._spec.width

    @property
    def height(self) -> int:
        return self._spec.height

    @property
    def channels(self) -> int:
        return self._spec.nchannels

    @property
    def channel_names(self) -> list[str]:
        return list(self._spec.channelnames)

    @property
    def pixel_format(self) -> str:
        """The file's pixel type as OpenImageIO names it, lower case: half, float, uint8, ..."""
        return str(self._spec.format).lower()

    @property
    def channel_formats(self) -> list[str]:
        """Each channel's pixel type where they differ, else the one pixel type."""
        return [str(f) for f in (list(self._spec.channelformats) or [self._spec.format])]

    @property
    def tile_size(self) -> tuple[int, int] | None:
        return (self._spec.tile_width, self._spec.tile_height) if self._spec.tile_width > 0 else None

    @property
    def subimages(self) -> int:
        return int(self._spec.get_int_attribute("oiio:subimages", 1))

    @property
    def attributes(self) -> dict:
        """The header's attributes beyond size and channels, by name, in the order OpenImageIO lists them."""
        return {a.name: a.value for a in self._spec.extra_attribs}

    def string_attribute(self, name: str, default: str = "") -> str:
        return self._spec.get_string_attribute(name, default)

    def read_rgb(self) -> tuple:
        """(pixels, OpenImageIO's error text) of the first three channels: half for half files (they
        stay half until the packing kernel: half the memory to fill and copy), else float."""
        pixels = self._inp.read_image(0, 0, 0, 3, "half" if self.pixel_format == "half" else "float")
        return pixels, oiio_error(self._inp.geterror)

    def mip_levels(self) -> list[np.ndarray]:
        """Every mip level of the first subimage as float32 (height, width, channels), level 0 first;
        UnreadableImage for a level that does not decode, or none at all."""
        import OpenImageIO as oiio

        levels = []
        while self._inp.seek_subimage(0, len(levels)):
            pixels = self._inp.read_image(oiio.FLOAT)
            if pixels is None:
                raise UnreadableImage(f"level {len(levels)}: {oiio_error(self._inp.geterror) or 'unreadable'}")
            spec = self._inp.spec()
            levels.append(np.ascontiguousarray(np.asarray(pixels, dtype=np.float32).reshape(
                spec.height, spec.width, spec.nchannels)))
        if not levels:
            raise UnreadableImage(oiio_error(self._inp.geterror) or "no image data")
        return levels


@contextlib.contextmanager
def threads(count: int):
    """OpenImageIO's (and OpenEXR's) decode threads set to `count` while the block runs."""
    import OpenImageIO as oiio

    saved = {name: oiio.get_int_attribute(name) for name in ("threads", "exr_threads")}
    for name in saved:
        oiio.attribute(name, count)
    try:
        yield
    finally:
        for name, value in saved.items():
            oiio.attribute(name, value)


# -- writing ----------------------------------------------------------------------------------------

def write_png(path: Path, image: np.ndarray) -> None:
    """An 8-bit RGB PNG of the (H, W, 3) uint8 `image` at `path` (not atomic: pass a temporary path)."""
    import OpenImageIO as oiio

    h, w = image.shape[:2]
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), oiio.ImageSpec(w, h, 3, "uint8")):
        raise InputError(path, f"cannot write PNG ({oiio.geterror().strip()})")
    try:
        if not out.write_image(np.ascontiguousarray(image)):
            raise InputError(path, f"cannot write PNG ({out.geterror().strip()})")
    finally:
        out.close()


def png_bytes(image: np.ndarray) -> bytes:
    """The PNG write_png writes, as bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "image.png"
        write_png(path, image)
        return path.read_bytes()


def png_rgba_bytes(rgba: np.ndarray) -> bytes:
    """A plain 8-bit RGBA PNG (zlib level 9) of an (H, W, 4) uint8 image, through pillow.

    The bytes matter here: the Babylon .env faces hold RGBD data, not colours, so the PNG must have
    no colour chunks (OpenImageIO writes sRGB, gAMA and cHRM, which a browser may act on) and its
    alpha must be stored as given (OpenImageIO treats alpha as associated unless told otherwise)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba, np.uint8), "RGBA").save(buffer, "PNG", compress_level=9)
    return buffer.getvalue()


def write_hdr(target: Path, tmp: Path, rgb: np.ndarray) -> None:
    """(H, W, 3) float RGB as a Radiance RGBE file at `tmp` ("-Y N +X N", row 0 first); errors name `target`."""
    import OpenImageIO as oiio

    h, w = rgb.shape[:2]
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise EnvbakeError(f"{target}: OpenImageIO has no Radiance HDR writer: {oiio.geterror().strip()}")
    try:
        if not (out.open(str(tmp), oiio.ImageSpec(w, h, 3, oiio.FLOAT), "create")
                and out.write_image(np.ascontiguousarray(rgb, dtype=np.float32)) and out.close()):
            raise EnvbakeError(f"{target}: cannot write a Radiance HDR file: {out.geterror().strip()}")
    finally:
        del out  # the file is complete only once the ImageOutput is gone


def write_exr(target: Path, tmp: Path, images: list[np.ndarray], half: bool, channel_names,
              attributes: list[tuple], tile_size: int) -> None:
    """`images` (H, W, C) float as an OpenEXR file at `tmp`, HALF or FLOAT, with the header
    `attributes` ((name, value), set in order). One image: a scanline file. Several: a tiled
    (`tile_size`) mip-map, one AppendMIPLevel per level. Errors name `target`."""
    import OpenImageIO as oiio

    h, w = images[0].shape[:2]
    spec = oiio.ImageSpec(w, h, len(channel_names), oiio.HALF if half else oiio.FLOAT)
    spec.channelnames = channel_names
    for name, value in attributes:
        spec.attribute(name, value)
    if len(images) > 1:
        spec.tile_width = spec.tile_height = tile_size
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


def _one_line(message: str) -> str:
    return " ".join(str(message).split()) or "unreadable"
