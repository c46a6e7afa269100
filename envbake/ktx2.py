"""ktx2: the KTX 2.0 container, written and read.

Writes 2D, cube (faceCount 6) and 3D (pixelDepth > 0) textures with full or partial mip chains,
in any envbake.formats format, with the Basic Data Format Descriptor KTX-Software's vk2dfd gives
for the vkFormat, sorted key/value data (KTXorientation, KTXwriter, and the texture's metadata)
and optional Zstandard supercompression (scheme 2, each level compressed on its own). Levels are
stored smallest first, each at a multiple of lcm(texel block size, 4) when not supercompressed;
the faces of a cube level are contiguous, +X -X +Y -Y +Z -Z. Same texture → same bytes.

    from envbake import ktx2
    ktx2.write("out/sky.ktx2", texture, zstd_level=19)
    ktx2.level_offsets(texture)            # where each level's texels go (to write some early)
    info = ktx2.read("out/sky.ktx2")      # envbake.texture.TextureFile
    info.levels[0].shape                   # (6, N, N, 4) for a cube

`read` checks every rule of the file layout and raises InputError(path, "invalid KTX2: ...") for
the first one broken. It decodes the formats envbake writes; for any other vkFormat it reports the
layout with `levels` empty and `texture` None.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from . import formats as texels
from .containers import MAGIC, key_value_entries, key_value_entry, read_bytes, value_text
from .errors import InputError
from .fileio import StreamedFile, write_bytes
from .formats import FORMATS
from .texture import Texture, TextureFile, level_shape, max_levels

WRITER = f"envbake {__version__}"
SUPERCOMPRESSION = {0: "none", 1: "basislz", 2: "zstd", 3: "zlib"}
# KTXorientation per texture kind: S to the right, T downward (row 0 first), R into the screen.
ORIENTATION = {"2d": "rd", "cube": "rd", "3d": "rdi"}


def encode(texture: Texture, zstd_level: int | None = None) -> bytes:
    """The KTX 2.0 file for `texture`, as bytes; `zstd_level` (1-22) turns on Zstandard supercompression."""
    return b"".join(_file_parts(texture, zstd_level))


def _file_parts(texture: Texture, zstd_level: int | None, held=None) -> list:
    """The KTX 2.0 file as a list of byte chunks in file order (header, index, DFD, KVD, levels).
    `held(offset, size)`: whether the file already holds those bytes; such a level (uncompressed
    only) is not encoded, and stands in the list as its size."""
    fmt = FORMATS[texture.format]
    _check_levels(texture)
    if held is not None and zstd_level is None:
        placed = zip(texture.levels, level_offsets(texture), _level_sizes(texture))
        level_data = [size if held(offset, size) else texels.encode_level(texture, level)
                      for level, offset, size in placed]
    else:
        level_data = [texels.encode_level(texture, level) for level in texture.levels]
    uncompressed = [_size(d) for d in level_data]
    scheme = 0
    if zstd_level is not None:
        import zstandard
        scheme = 2
        # A content checksum per level, so a reader can tell a corrupt level (the spec allows it).
        compressor = zstandard.ZstdCompressor(level=int(zstd_level), write_checksum=True)
        level_data = [compressor.compress(d) for d in level_data]

    dfd = _dfd_bytes(texture.format)
    kvd = _kvd_bytes(_key_values(texture, zstd_level))
    level_count = len(level_data)
    dfd_offset = _dfd_offset(level_count)
    kvd_offset = dfd_offset + len(dfd)
    end = kvd_offset + len(kvd)

    offsets = _level_offsets(end, [_size(d) for d in level_data], _alignment(fmt) if scheme == 0 else 1)
    body, position = [], end
    for i in reversed(range(level_count)):
        body.append(b"\0" * (offsets[i] - position))
        body.append(level_data[i])
        position = offsets[i] + _size(level_data[i])

    header = struct.pack("<12s9I4I2Q", MAGIC["ktx2"], fmt.vk_format, _type_size(texture.format),
                         texture.width, texture.height, texture.depth, 0, texture.faces, level_count, scheme,
                         dfd_offset, len(dfd), kvd_offset, len(kvd), 0, 0)
    index = b"".join(struct.pack("<3Q", offsets[i], _size(level_data[i]), uncompressed[i])
                     for i in range(level_count))
    return [header + index + dfd + kvd] + body


def _size(part) -> int:
    return part if isinstance(part, int) else len(part)


def _dfd_offset(level_count: int) -> int:
    return 80 + 24 * level_count  # after the header and the level index


def _alignment(fmt) -> int:
    return math.lcm(fmt.bytes_per_texel, 4)


def _level_offsets(start: int, sizes: list[int], align: int) -> list[int]:
    """Where each level goes: the mip level array from `start`, smallest level first, each at a
    multiple of `align` (only required without supercompression)."""
    offsets, position = [0] * len(sizes), start
    for i in reversed(range(len(sizes))):
        offsets[i] = position + -position % align
        position = offsets[i] + sizes[i]
    return offsets


def level_offsets(texture: Texture) -> list[int]:
    """Where write() puts each level of `texture` (without supercompression). Only the levels'
    shapes are read, so placeholders (np.broadcast_to) give the offsets before the texels exist."""
    fmt = FORMATS[texture.format]
    _check_levels(texture)
    head = _dfd_offset(len(texture.levels)) + len(_dfd_bytes(texture.format)) + \
        len(_kvd_bytes(_key_values(texture, None)))
    return _level_offsets(head, _level_sizes(texture), _alignment(fmt))


def file_size(texture: Texture) -> int:
    """The bytes write() writes for `texture` without supercompression (levels come last in a
    KTX2 file, the largest at the end); from the levels' shapes alone, as level_offsets."""
    return max(offset + size for offset, size in zip(level_offsets(texture), _level_sizes(texture)))


def _level_sizes(texture: Texture) -> list[int]:
    """Each level's bytes, uncompressed, from its shape alone."""
    return [texels.level_bytes(texture.format, level.shape) for level in texture.levels]


def write(path, texture: Texture, zstd_level: int | None = None, file: StreamedFile | None = None) -> Path:
    """Write `texture` to `path` as KTX 2.0 (atomically: temp file beside it, then rename). With
    `file`, a StreamedFile for `path` that already holds some of the texels (at level_offsets), the
    rest of the file goes into it and it is committed."""
    if file is None:
        return write_bytes(path, _file_parts(texture, zstd_level))
    position = 0
    for part in _file_parts(texture, zstd_level, held=file.holds):
        size = _size(part)
        if not file.holds(position, size):
            file.put(position, part)
        position += size
    return file.commit()


def read(path) -> TextureFile:
    """Read and validate a KTX 2.0 file: an envbake.texture.TextureFile, container "ktx2".

    Extras: vk_format (int), vk_format_name, supercompression ("none", "zstd", "zlib",
    "basislz"), orientation (KTXorientation or the spec's default), type_size, dfd (the parsed
    Basic DFD), level_byte_lengths (as stored), level_count (the header's levelCount).
    """
    path = Path(path)
    return _Ktx2Reader(path, read_bytes(path)).read()


# ------------------------------------------------------------------------------------------------
# Writing helpers

# Khronos Data Format constants (khr_df.h).
_MODEL_RGBSDA, _PRIMARIES_BT709, _TRANSFER_LINEAR = 1, 1, 1
_MODEL_BC6H, _MODEL_ASTC = 133, 162
_FLOAT, _SIGNED, _EXPONENT, _LINEAR = 0x80, 0x40, 0x20, 0x10
_RED, _GREEN, _BLUE, _ALPHA = 0, 1, 2, 15
_F32_ONE, _F32_MINUS_ONE = 0x3F800000, 0xBF800000
_VERSION_1_3 = 2


@dataclass(frozen=True)
class _Sample:
    bit_offset: int
    bit_length: int     # in bits (stored as bit_length - 1)
    channel: int        # channel id with its qualifier bits (F S E L in the top nibble)
    lower: int          # sampleLower / sampleUpper as the uint32 the DFD stores
    upper: int


def _samples(name: str) -> list[_Sample]:
    """The sample list KTX-Software's vk2dfd (createdfd.c) builds for the format."""
    if name in ("rgba16f", "rgba32f", "rg16f", "rg32f", "r16f", "r32f"):
        fmt = FORMATS[name]
        bits = 8 * fmt.bytes_per_texel // fmt.channels
        ids = (_RED, _GREEN, _BLUE, _ALPHA)[:fmt.channels]
        return [_Sample(i * bits, bits, ch | _FLOAT | _SIGNED, _F32_MINUS_ONE, _F32_ONE)
                for i, ch in enumerate(ids)]
    if name == "r8":
        return [_Sample(0, 8, _RED, 0, 255)]
    if name == "r32ui":  # UINT: sampleUpper 1 (unnormalised), as vk2dfd writes it
        return [_Sample(0, 32, _RED, 0, 1)]
    if name == "bc6h":  # createDFDCompressed: one 128-bit sample, UFLOAT bounds 0.0 .. 1.0
        return [_Sample(0, 128, 0 | _FLOAT, 0, _F32_ONE)]
    if name.startswith("astc-hdr"):  # SFLOAT: -1.0 .. 1.0
        return [_Sample(0, 128, 0 | _FLOAT | _SIGNED, _F32_MINUS_ONE, _F32_ONE)]
    if name == "b10g11r11":
        return [_Sample(0, 11, _RED | _FLOAT, 0, _F32_ONE), _Sample(11, 11, _GREEN | _FLOAT, 0, _F32_ONE),
                _Sample(22, 10, _BLUE | _FLOAT, 0, _F32_ONE)]
    if name == "rgb9e5":
        # Each channel: its 9-bit mantissa, then the shared exponent (bits 27-31, bias 15 in
        # sampleLower). 8448 is the mantissa sampleUpper KTX-Software writes (and validates against).
        out = []
        for ch, offset in ((_RED, 0), (_GREEN, 9), (_BLUE, 18)):
            out += [_Sample(offset, 9, ch, 0, 8448), _Sample(27, 5, ch | _EXPONENT, 15, 31)]
        return out
    raise KeyError(name)


def _dfd_bytes(name: str) -> bytes:
    """dfdTotalSize + one Basic Data Format Descriptor block for the format."""
    samples = _samples(name)
    block_size = 24 + 16 * len(samples)
    out = struct.pack("<I", 4 + block_size)
    out += struct.pack("<2I", 0, _VERSION_1_3 | (block_size << 16))          # vendor/type 0: Khronos basic
    out += struct.pack("<4B", _color_model(name), _PRIMARIES_BT709, _TRANSFER_LINEAR, 0)
    bw, bh = FORMATS[name].block
    out += struct.pack("<4B", bw - 1, bh - 1, 0, 0)                           # texelBlockDimension - 1
    out += struct.pack("<8B", FORMATS[name].bytes_per_texel, 0, 0, 0, 0, 0, 0, 0)
    for s in samples:
        out += struct.pack("<HBB4B2I", s.bit_offset, s.bit_length - 1, s.channel, 0, 0, 0, 0,
                           s.lower, s.upper)
    return out


def _color_model(name: str) -> int:
    if name == "bc6h":
        return _MODEL_BC6H
    return _MODEL_ASTC if name.startswith("astc") else _MODEL_RGBSDA


def _type_size(name: str) -> int:
    """typeSize: the component size for unpacked formats, 4 for the PACK32 ones, 1 for blocks."""
    fmt = FORMATS[name]
    if fmt.compressed:
        return 1
    if name in ("rgb9e5", "b10g11r11"):
        return 4
    return fmt.bytes_per_texel // fmt.channels


_SPEC_KEYS_FROM_METADATA = ("KTXswizzle", "KTXwriterScParams", "KTXmapRange")


def _key_values(texture: Texture, zstd_level: int | None) -> dict[str, bytes]:
    kv: dict[str, bytes] = {}
    for key, value in texture.metadata.items():
        key = str(key)
        if key.lower().startswith("ktx") and key not in _SPEC_KEYS_FROM_METADATA:
            raise ValueError(f"metadata key {key!r}: keys starting with KTX are reserved by the KTX spec")
        kv[key] = value if isinstance(value, bytes) else str(value).encode("utf-8") + b"\0"
    kv["KTXorientation"] = ORIENTATION[texture.kind].encode() + b"\0"
    kv["KTXwriter"] = WRITER.encode() + b"\0"
    if zstd_level is not None and "KTXwriterScParams" not in kv:
        kv["KTXwriterScParams"] = f"--zstd {int(zstd_level)}".encode() + b"\0"
    return kv


def _kvd_bytes(kv: dict[str, bytes]) -> bytes:
    """Key/value entries sorted by the keys' code points, each padded to 4 bytes."""
    return b"".join(key_value_entry(key, kv[key]) for key in sorted(kv))


def _check_levels(texture: Texture) -> None:
    """Each level must be the halved (floor, min 1) size of level 0, as the level index implies."""
    if not texture.levels:
        raise ValueError("texture has no levels")
    width, height, depth = texture.width, texture.height, texture.depth
    if len(texture.levels) > max_levels(width, height, depth):
        raise ValueError(f"{len(texture.levels)} levels is more than a {width}x{height} texture can have")
    for i, level in enumerate(texture.levels):
        want = level_shape(texture.kind, width, height, depth, i, texture.channels)
        if tuple(level.shape) != want:
            raise ValueError(f"level {i} has shape {tuple(level.shape)}, expected {want}")


# ------------------------------------------------------------------------------------------------
# Reading

_VK_BY_NUMBER = {f.vk_format: f.name for f in FORMATS.values()}


@dataclass
class _Header:
    """The header words after the identifier, in file order, and what the reader derives from them."""

    vk_format: int
    type_size: int
    width: int
    height: int
    depth: int
    layers: int
    faces: int
    level_count: int
    scheme: int
    dfd_off: int
    dfd_len: int
    kvd_off: int
    kvd_len: int
    sgd_off: int
    sgd_len: int
    kind: str = ""
    index_end: int = 0
    index: list = field(default_factory=list)  # (byteOffset, byteLength, uncompressedByteLength) per level


def _level_bytes(h: _Header, i: int, block_dims, block_bytes) -> int | None:
    """Bytes level i holds uncompressed (all faces), or None when the DFD gives no block size."""
    if not block_bytes:
        return None
    w, ht = max(1, h.width >> i), max(1, h.height >> i)
    z = max(1, h.depth >> i) if h.kind == "3d" else 1
    blocks = (-(-w // block_dims[0])) * (-(-ht // block_dims[1])) * (-(-z // block_dims[2]))
    return blocks * block_bytes * h.faces


class _Ktx2Reader:
    def __init__(self, path: Path, data: bytes):
        self.path, self.data = path, data

    def fail(self, problem: str):
        raise InputError(self.path, f"invalid KTX2: {problem}")

    def read(self) -> TextureFile:
        h = self._header()
        self._check_sections(h)
        name = _VK_BY_NUMBER.get(h.vk_format)
        dfd = self._dfd(h.dfd_off, h.dfd_len, name, h.scheme)
        key_values = self._kvd(h.kvd_off, h.kvd_len)
        orientation = key_values.get("KTXorientation", "rdi" if h.kind == "3d" else "rd")
        pattern = r"[rl][du][oi]" if h.kind == "3d" else r"[rl][du]"
        if not re.fullmatch(pattern, orientation):
            self.fail(f"KTXorientation {orientation!r} is not valid for a {h.kind} texture")
        if name is not None and h.type_size != _type_size(name):
            self.fail(f"typeSize {h.type_size} does not match {FORMATS[name].vk_name} (needs {_type_size(name)})")
        levels, byte_lengths = self._levels(h, name, dfd)

        texture = None
        if name is not None:
            metadata = {k: v for k, v in key_values.items() if not k.lower().startswith("ktx")}
            texture = Texture(h.kind, levels, name, metadata=metadata)
        extras = {"vk_format": h.vk_format, "vk_format_name": _vk_name(h.vk_format),
                  "supercompression": SUPERCOMPRESSION[h.scheme], "orientation": orientation,
                  "type_size": h.type_size, "dfd": dfd, "level_byte_lengths": byte_lengths,
                  "level_count": h.level_count}
        return TextureFile(self.path, "ktx2", h.kind, h.width, h.height, h.depth, h.faces,
                           name or _vk_name(h.vk_format), key_values, levels, texture, extras)

    def _header(self) -> _Header:
        d = self.data
        if len(d) < 12 or d[:12] != MAGIC["ktx2"]:
            self.fail("bad identifier (not a KTX 2.0 file)")
        if len(d) < 80:
            self.fail(f"truncated header ({len(d)} bytes, needs 80)")
        h = _Header(*struct.unpack_from("<9I4I2Q", d, 12))
        h.kind = self._kind(h.width, h.height, h.depth, h.layers, h.faces)
        if h.scheme not in SUPERCOMPRESSION:
            self.fail(f"unknown supercompressionScheme {h.scheme}")
        levels_n = max(1, h.level_count)
        if levels_n > max_levels(h.width, h.height, h.depth):
            self.fail(f"levelCount {h.level_count} is more than a {h.width}x{h.height}x{h.depth} texture can have")
        h.index_end = 80 + 24 * levels_n
        if h.index_end > len(d):
            self.fail(f"truncated level index (file is {len(d)} bytes)")
        h.index = [struct.unpack_from("<3Q", d, 80 + 24 * i) for i in range(levels_n)]
        return h

    def _check_sections(self, h: _Header) -> None:
        """The DFD right after the level index, key/value data after it, SGD (BasisLZ only) after that."""
        self._range("DFD", h.dfd_off, h.dfd_len)
        if h.dfd_off < h.index_end:
            self.fail(f"dfdByteOffset {h.dfd_off} overlaps the header or level index")
        if h.dfd_off % 4:
            self.fail(f"dfdByteOffset {h.dfd_off} is not 4-byte aligned")
        if h.kvd_len == 0 and h.kvd_off != 0:
            self.fail("kvdByteOffset must be 0 when kvdByteLength is 0")
        if h.kvd_len:
            self._range("key/value data", h.kvd_off, h.kvd_len)
            if h.kvd_off != h.dfd_off + h.dfd_len:
                self.fail(f"key/value data at {h.kvd_off} does not follow the DFD (ends at {h.dfd_off + h.dfd_len})")
        if h.sgd_len == 0 and h.sgd_off != 0:
            self.fail("sgdByteOffset must be 0 when sgdByteLength is 0")
        if h.sgd_len:
            if h.scheme != 1:
                self.fail(f"supercompression global data present with scheme {SUPERCOMPRESSION[h.scheme]}")
            self._range("supercompression global data", h.sgd_off, h.sgd_len)
        elif h.scheme == 1:
            self.fail("BasisLZ needs supercompression global data")

    def _levels(self, h: _Header, name: str | None, dfd: dict) -> tuple[list, list[int]]:
        """The decoded levels (none for a format envbake does not decode) and their stored byte lengths,
        each level's place and size checked against the index and the format."""
        block_bytes = FORMATS[name].bytes_per_texel if name else dfd["bytes_plane"][0]
        block_dims = [b + 1 for b in dfd["texel_block_dimension"][:3]]
        align = math.lcm(block_bytes, 4) if (h.scheme == 0 and block_bytes) else 1
        levels, byte_lengths = [], []
        previous_offset = None
        for i, (offset, length, uncompressed_len) in enumerate(h.index):
            self._range(f"level {i}", offset, length)
            if offset < h.kvd_off + h.kvd_len or offset < h.dfd_off + h.dfd_len or offset < h.index_end:
                self.fail(f"level {i} at byte {offset} overlaps the header, DFD or key/value data")
            if offset % align:
                self.fail(f"level {i} at byte {offset} is not aligned to {align} bytes")
            if previous_offset is not None and offset + length > previous_offset:
                self.fail(f"level {i} is not stored before level {i - 1} (levels go smallest first)")
            previous_offset = offset
            expected = _level_bytes(h, i, block_dims, block_bytes)
            if h.scheme == 0 and uncompressed_len != length:
                self.fail(f"level {i}: uncompressedByteLength {uncompressed_len} != byteLength {length}")
            if h.scheme != 1 and expected is not None and uncompressed_len != expected:
                self.fail(f"level {i} holds {uncompressed_len} bytes; {h.width}x{h.height} "
                          f"{_vk_name(h.vk_format)} needs {expected}")
            byte_lengths.append(length)
            if name is None:
                continue
            raw = self._inflate(i, self.data[offset:offset + length], h.scheme, uncompressed_len)
            shape = level_shape(h.kind, h.width, h.height, h.depth, i, FORMATS[name].channels)
            levels.append(texels.decode(name, raw, shape))
        return levels, byte_lengths

    # -- pieces -----------------------------------------------------------------------------------

    def _range(self, what: str, offset: int, length: int):
        if offset + length > len(self.data):
            self.fail(f"{what} (bytes {offset}..{offset + length}) runs past the end of the file "
                      f"({len(self.data)} bytes): truncated or bad offset")

    def _kind(self, width, height, depth, layers, faces) -> str:
        if width == 0:
            self.fail("pixelWidth is 0")
        if faces not in (1, 6):
            self.fail(f"faceCount {faces} (must be 1 or 6)")
        if layers:
            raise InputError(self.path, f"KTX2 array textures (layerCount {layers}) are not supported")
        if height == 0:
            raise InputError(self.path, "1D KTX2 textures are not supported")
        if faces == 6:
            if width != height or depth != 0:
                self.fail(f"a cube map needs square faces and pixelDepth 0, not {width}x{height}x{depth}")
            return "cube"
        return "3d" if depth else "2d"

    def _dfd(self, offset: int, length: int, name: str | None, scheme: int) -> dict:
        d = self.data
        if length < 4 + 24:
            self.fail(f"DFD is {length} bytes, too short for a descriptor block")
        (total,) = struct.unpack_from("<I", d, offset)
        if total != length:
            self.fail(f"dfdTotalSize {total} != dfdByteLength {length}")
        word0, word1 = struct.unpack_from("<2I", d, offset + 4)
        vendor, descriptor_type = word0 & 0x1FFFF, word0 >> 17
        version, block_size = word1 & 0xFFFF, word1 >> 16
        if vendor != 0 or descriptor_type != 0:
            self.fail(f"first DFD block is not a Khronos basic descriptor (vendor {vendor}, type {descriptor_type})")
        if block_size < 24 or (block_size - 24) % 16 or 4 + block_size > length:
            self.fail(f"DFD descriptorBlockSize {block_size} does not fit the DFD ({length} bytes)")
        model, primaries, transfer, flags = struct.unpack_from("<4B", d, offset + 12)
        block_dim = list(struct.unpack_from("<4B", d, offset + 16))
        bytes_plane = list(struct.unpack_from("<8B", d, offset + 20))
        samples = []
        for k in range((block_size - 24) // 16):
            bit_offset, bit_len, channel, *pos, lower, upper = struct.unpack_from(
                "<HBB4B2I", d, offset + 28 + 16 * k)
            samples.append(_Sample(bit_offset, bit_len + 1, channel, lower, upper))
        dfd = {"vendor_id": vendor, "descriptor_type": descriptor_type, "version": version,
               "color_model": model, "color_primaries": primaries, "transfer_function": transfer,
               "flags": flags, "texel_block_dimension": block_dim, "bytes_plane": bytes_plane,
               "samples": [s.__dict__ for s in samples]}
        if name is None:
            return dfd
        # A known vkFormat: the descriptor must describe it (KTX2 spec, "Restrictions").
        fmt = FORMATS[name]
        if model != _color_model(name):
            self.fail(f"DFD colorModel {model} is not {_color_model(name)} for {fmt.vk_name}")
        if block_dim != [fmt.block[0] - 1, fmt.block[1] - 1, 0, 0]:
            self.fail(f"DFD texelBlockDimension {block_dim} does not describe {fmt.vk_name}'s "
                      f"{fmt.block[0]}x{fmt.block[1]} blocks")
        plane0_ok = bytes_plane[0] == fmt.bytes_per_texel or (scheme != 0 and bytes_plane[0] == 0)
        if not plane0_ok or any(bytes_plane[1:]):
            self.fail(f"DFD bytesPlane {bytes_plane} does not match {fmt.vk_name}")
        if transfer not in (_TRANSFER_LINEAR, 0):
            self.fail(f"DFD transferFunction {transfer} for a linear {fmt.vk_name}")
        want = _samples(name)
        if len(samples) != len(want):
            self.fail(f"DFD has {len(samples)} samples; {fmt.vk_name} needs {len(want)}")
        for k, (got, exp) in enumerate(zip(samples, want)):
            same = (got.bit_offset, got.bit_length, got.channel & ~_LINEAR) == \
                   (exp.bit_offset, exp.bit_length, exp.channel)
            bounds = (got.lower, got.upper) == (exp.lower, exp.upper)
            if name == "rgb9e5" and not exp.channel & _EXPONENT:
                bounds = got.lower == 0 and got.upper in (256, 8448)  # the KDF spec's example writes 256
            if not (same and bounds):
                self.fail(f"DFD sample {k} (bitOffset {got.bit_offset}, bitLength {got.bit_length}, "
                          f"channelType 0x{got.channel:02x}, sampleLower 0x{got.lower:08x}, "
                          f"sampleUpper 0x{got.upper:08x}) does not describe {fmt.vk_name}")
        return dfd

    def _kvd(self, offset: int, length: int) -> dict[str, str]:
        values, keys = {}, []
        entries, end = key_value_entries(self.data, offset, offset + length, "<", self.fail)
        for pos, key, value in entries:
            try:
                keys.append(key.decode("utf-8"))
            except UnicodeDecodeError:
                self.fail(f"key/value entry at byte {pos} has a key that is not UTF-8")
            values[keys[-1]] = value_text(value)
        if end != offset + length:
            self.fail("kvdByteLength does not end on an entry boundary")
        if keys != sorted(keys) or len(set(keys)) != len(keys):
            self.fail(f"key/value data is not sorted by key with each key once: {keys}")
        return values

    def _inflate(self, i: int, raw: bytes, scheme: int, uncompressed_len: int) -> bytes:
        """The level's bytes. The output grows only as the stream yields it and stops one piece past
        uncompressedByteLength: neither that length nor a zstd frame's content size (both from the
        file) is allocated up front, so a small file claiming gigabytes fails without taking them."""
        if scheme == 0:
            return raw
        if scheme == 1:
            raise InputError(self.path, "BasisLZ supercompression is not supported")
        try:
            if scheme == 2:
                import zstandard
                out = bytearray()
                with zstandard.ZstdDecompressor().stream_reader(raw) as reader:
                    while len(out) <= uncompressed_len and (
                            piece := reader.read(min(_INFLATE_PIECE, uncompressed_len + 1 - len(out)))):
                        out += piece
            else:
                stream = zlib.decompressobj()
                out = stream.decompress(raw, uncompressed_len + 1)
                if not stream.eof:
                    self.fail(f"level {i}'s zlib stream is truncated or longer than uncompressedByteLength")
        except InputError:
            raise
        except Exception as e:  # zstandard.ZstdError, zlib.error: a corrupt stream
            self.fail(f"level {i} does not inflate ({SUPERCOMPRESSION[scheme]}): {e}")
        if len(out) != uncompressed_len:
            got = f"more than {uncompressed_len}" if len(out) > uncompressed_len else str(len(out))
            self.fail(f"level {i} inflates to {got} bytes, uncompressedByteLength says {uncompressed_len}")
        return out


_INFLATE_PIECE = 1 << 20  # bytes a supercompressed level is inflated by


def _vk_name(vk_format: int) -> str:
    name = _VK_BY_NUMBER.get(vk_format)
    return FORMATS[name].vk_name if name else f"VkFormat {vk_format}"
