"""blosc: single-block Blosc 1 buffers (format version 2), what OpenVDB's COMPRESS_BLOSC stores each
node's values in (io::bloscToStream; the reader is c-blosc's blosc_decompress_ctx).

    frame = compress(raw, typesize=4)        # byte-shuffled, then one Zstandard frame; None if no smaller
    raw = decompress(frame, len(raw))        # also zlib; None for codecs envbake does not inflate (LZ4, ...)

A buffer: a 16-byte header (format version 2, codec format version, flags, type size, bytes,
block size, buffer size), one int32 per block (where it starts), then per block and split stream
an int32 compressed size and the bytes (a size equal to the stream's means stored as is). Flags:
0x01 byte shuffle, 0x02 the whole buffer stored as is after the header, 0x04 bit shuffle, 0x10
blocks not split by byte, bits 5-7 the codec (0 BloscLZ, 1 LZ4, 2 Snappy, 3 zlib, 4 Zstandard).
"""

from __future__ import annotations

import struct
import threading
import zlib

import numpy as np

VERSION = 2
HEADER = 16
SHUFFLE, MEMCPYED, BITSHUFFLE, DONT_SPLIT = 0x01, 0x02, 0x04, 0x10
ZLIB, ZSTD = 3, 4
CODEC_VERSION = 1           # every codec's format version in c-blosc 1.x
MAX_SPLITS, MIN_SPLIT_BLOCK = 16, 128   # c-blosc splits a block by byte only for type sizes and blocks like these
ZSTD_LEVEL = 5            # on the bunny's leaves: 9 and 12 shrink them < 1 % more, at 1.5 and 3 times the time

_local = threading.local()


def _zstd():
    if not hasattr(_local, "zstd"):
        import zstandard
        _local.zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    return _local.zstd


def shuffle(raw: bytes, typesize: int) -> bytes:
    """Byte shuffle: every element's first byte, then every second byte, ... (a tail shorter than
    an element stays as is)."""
    whole = len(raw) // typesize * typesize
    planes = np.frombuffer(raw, np.uint8, whole).reshape(-1, typesize).T
    return planes.tobytes() + raw[whole:]


def unshuffle(data: bytes, typesize: int) -> bytes:
    whole = len(data) // typesize * typesize
    elements = np.frombuffer(data, np.uint8, whole).reshape(typesize, -1).T
    return elements.tobytes() + data[whole:]


def compress(raw: bytes, typesize: int) -> bytes | None:
    """One block, not split, byte-shuffled, Zstandard-compressed; None when that is no smaller than
    `raw` (OpenVDB then stores the bytes as they are)."""
    packed = _zstd().compress(shuffle(raw, typesize))
    flags = SHUFFLE | DONT_SPLIT | ZSTD << 5
    size = HEADER + 4 + 4 + len(packed)
    if not raw or size >= len(raw):
        return None
    return struct.pack("<4B3I", VERSION, CODEC_VERSION, flags, typesize, len(raw), len(raw), size) + \
        struct.pack("<ii", HEADER + 4, len(packed)) + packed


def decompress(frame: bytes, nbytes: int) -> bytes | None:
    """The `nbytes` bytes a buffer holds; None for a codec envbake does not inflate (BloscLZ, LZ4,
    Snappy) or bit shuffle; ValueError for a buffer that breaks the format."""
    if len(frame) < HEADER:
        raise ValueError("a Blosc buffer shorter than its header")
    version, _, flags, typesize, size, blocksize, cbytes = struct.unpack_from("<4B3I", frame)
    if version != VERSION or flags & 0x08:
        raise ValueError(f"Blosc format version {version}, flags 0x{flags:02x}")
    if size != nbytes or cbytes != len(frame):
        raise ValueError(f"a Blosc buffer of {size} bytes in {cbytes} where {nbytes} in {len(frame)} were expected")
    if size == 0:
        return b""
    if flags & MEMCPYED:
        if cbytes != HEADER + size:
            raise ValueError("a plain Blosc buffer of the wrong size")
        return frame[HEADER:]
    codec = flags >> 5
    if codec not in (ZLIB, ZSTD) or flags & BITSHUFFLE:
        return None
    if not 0 < blocksize <= size or typesize == 0:
        raise ValueError(f"a Blosc block size of {blocksize} for {size} bytes of type size {typesize}")
    blocks = -(-size // blocksize)
    if HEADER + 4 * blocks > cbytes:
        raise ValueError(f"{blocks} Blosc blocks do not fit {cbytes} bytes")
    starts = struct.unpack_from(f"<{blocks}i", frame, HEADER)
    out = []
    for j, start in enumerate(starts):
        length = min(blocksize, size - j * blocksize)
        split = not flags & DONT_SPLIT and typesize <= MAX_SPLITS and blocksize // typesize >= MIN_SPLIT_BLOCK \
            and length == blocksize
        parts = typesize if split else 1
        block, pos = [], start
        for _ in range(parts):
            if not HEADER <= pos <= len(frame) - 4:
                raise ValueError("a Blosc stream outside its buffer")
            (n,) = struct.unpack_from("<i", frame, pos)
            pos += 4
            if not 0 <= n <= len(frame) - pos:
                raise ValueError(f"a Blosc stream of {n} bytes outside its buffer")
            block.append(_inflate(codec, frame[pos:pos + n], length // parts))
            pos += n
        data = b"".join(block)
        out.append(unshuffle(data, typesize) if flags & SHUFFLE and typesize > 1 else data)
    return b"".join(out)


def _inflate(codec: int, data: bytes, n: int) -> bytes:
    if len(data) == n:
        return data
    try:
        if codec == ZLIB:
            out = zlib.decompressobj().decompress(data, n)
        else:
            import zstandard
            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=n)  # never more than n
    except Exception as exc:  # zlib.error, zstandard.ZstdError
        raise ValueError(f"a Blosc stream does not inflate ({exc})") from None
    if len(out) != n:
        raise ValueError(f"a Blosc stream inflates to {len(out)} bytes, not {n}")
    return out
