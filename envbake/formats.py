"""formats: texel formats by their command-line names, with their Vulkan/DXGI numbers and encoders.

`encode(name, array)` turns float32 texels (channels last) into the format's bytes, little-endian,
rounding to nearest and clamping to the format's finite range (never Inf, never above its maximum);
a half format also takes float16 texels that are already encoded that way (to_half's output), r8
its uint8 texels.
`decode(name, data, shape)` is the inverse, for readers and tests. r32ui is the exception: its
texels are uint32 both ways (integer codes, not colours).

The block-compressed formats (bc6h, astc-hdr-4x4, astc-hdr-6x6) take float32 RGB too: their
encoders are OpenCL kernels (envbake.bc6h, envbake.astc) that `encode` runs with a quality
(fast | normal | best), and their `bytes_per_texel` is the bytes of one texel block.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

HALF_MAX = 65504.0


@dataclass(frozen=True)
class Format:
    name: str
    channels: int
    bytes_per_texel: int
    vk_format: int      # VkFormat enum value (KTX2 header)
    dxgi_format: int    # DXGI_FORMAT enum value (DDS DX10 header)
    vk_name: str
    max_value: float    # largest finite value the format stores
    signed: bool = True
    block: tuple[int, int] = (1, 1)  # texel block width, height (compressed formats: > 1)

    @property
    def compressed(self) -> bool:
        return self.block != (1, 1)


FORMATS = {f.name: f for f in [
    Format("rgba16f", 4, 8, 97, 10, "VK_FORMAT_R16G16B16A16_SFLOAT", HALF_MAX),
    Format("rgba32f", 4, 16, 109, 2, "VK_FORMAT_R32G32B32A32_SFLOAT", float(np.finfo(np.float32).max)),
    Format("rg16f", 2, 4, 83, 34, "VK_FORMAT_R16G16_SFLOAT", HALF_MAX),
    Format("rg32f", 2, 8, 103, 16, "VK_FORMAT_R32G32_SFLOAT", float(np.finfo(np.float32).max)),
    Format("r16f", 1, 2, 76, 54, "VK_FORMAT_R16_SFLOAT", HALF_MAX),
    Format("r32f", 1, 4, 100, 41, "VK_FORMAT_R32_SFLOAT", float(np.finfo(np.float32).max)),
    # Packed unsigned floats: encoded from RGB (alpha ignored); 3 channels in memory order R, G, B.
    Format("rgb9e5", 3, 4, 123, 67, "VK_FORMAT_E5B9G9R9_UFLOAT_PACK32", 65408.0, signed=False),
    Format("b10g11r11", 3, 4, 122, 26, "VK_FORMAT_B10G11R11_UFLOAT_PACK32", 65024.0, signed=False),
    Format("r8", 1, 1, 9, 61, "VK_FORMAT_R8_UNORM", 1.0, signed=False),
    # Unsigned integers (brick volumes' indirection codes): levels are uint32 arrays, stored as they are.
    Format("r32ui", 1, 4, 98, 42, "VK_FORMAT_R32_UINT", float(2 ** 32 - 1), signed=False),
    # Block-compressed HDR RGB, 16 bytes a block. BC6H UF16's largest value is half 0x7BFF; ASTC
    # HDR has no DXGI format (0), and decodes RGB with alpha 1.
    Format("bc6h", 3, 16, 143, 95, "VK_FORMAT_BC6H_UFLOAT_BLOCK", HALF_MAX, signed=False, block=(4, 4)),
    Format("astc-hdr-4x4", 3, 16, 1000066000, 0, "VK_FORMAT_ASTC_4x4_SFLOAT_BLOCK", HALF_MAX,
           signed=False, block=(4, 4)),
    Format("astc-hdr-6x6", 3, 16, 1000066004, 0, "VK_FORMAT_ASTC_6x6_SFLOAT_BLOCK", HALF_MAX,
           signed=False, block=(6, 6)),
]}

COMPRESSED = tuple(name for name, f in FORMATS.items() if f.compressed)
QUALITIES = ("fast", "normal", "best")


def level_bytes(name: str, shape) -> int:
    """Bytes of a level of `shape` (..., height, width, channels) in format `name`."""
    fmt = FORMATS[name]
    *lead, height, width, _ = shape
    bw, bh = fmt.block
    return int(np.prod(lead, dtype=np.int64)) * (-(-height // bh)) * (-(-width // bw)) * fmt.bytes_per_texel


def encode(name: str, array: np.ndarray, quality: str = "normal", cube: bool = False) -> memoryview:
    """float32 texels (..., channels) → the format's bytes (a memoryview over them, not a copy).
    `quality` is the block encoders' (fast | normal | best); other formats have one encoding. With
    `cube`, the array holds cube faces (..., N, N, channels), whose light a block encoder keeps
    weighted by each texel's solid angle."""
    fmt = FORMATS[name]
    if array.shape[-1] != fmt.channels:
        raise ValueError(f"{name} needs {fmt.channels} channels, got {array.shape[-1]}")
    if fmt.compressed:
        return _bytes(_block_encode(name, np.asarray(array, dtype=np.float32), quality, cube))
    if name in ("rgba16f", "rg16f", "r16f"):
        if array.dtype == np.float16:  # already encoded, by to_half or a kernel that does the same
            return _bytes(array.astype("<f2", copy=False))
        return _bytes(to_half(np.asarray(array, dtype=np.float32)))
    if name == "r32ui":
        if array.dtype.kind != "u":
            raise ValueError(f"r32ui takes unsigned integers, not {array.dtype}")
        return _bytes(array.astype("<u4"))
    if name == "r8" and array.dtype == np.uint8:  # already encoded (a brick atlas's texels)
        return _bytes(array)
    a = np.asarray(array, dtype=np.float32)
    # A NaN or Inf must never reach a file: NaN -> 0, ±Inf -> ± the format's largest finite value.
    # Two reductions find the common case (all finite, NaN propagates into both) without a pass per rule.
    lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 0.0)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        a = np.nan_to_num(a, nan=0.0, posinf=fmt.max_value, neginf=-fmt.max_value)
    if name in ("rgba32f", "rg32f", "r32f"):
        return _bytes(a.astype("<f4"))
    if name == "r8":
        return _bytes(np.round(np.clip(a, 0.0, 1.0) * 255.0).astype(np.uint8))
    if name in ("rgb9e5", "b10g11r11"):
        return _bytes(_packed_in_slabs(encode_rgb9e5 if name == "rgb9e5" else encode_b10g11r11, a))
    raise KeyError(name)


PACKED_SLAB = 1 << 18  # texels a packed encoder takes at once: its float64 temporaries (~100 B a texel) stay small


def _packed_in_slabs(encoder, rgb: np.ndarray) -> np.ndarray:
    """encoder(rgb) as '<u4' words, a slab of texels at a time (the words are the same; a 1024²
    cube's rgb9e5 encode peaked at 140 B a texel in one piece)."""
    flat = rgb.reshape(-1, 3)
    words = np.empty(len(flat), "<u4")
    for start in range(0, len(flat), PACKED_SLAB):
        words[start:start + PACKED_SLAB] = encoder(flat[start:start + PACKED_SLAB])
    return words.reshape(rgb.shape[:-1])


def _bytes(a: np.ndarray) -> memoryview:
    return memoryview(np.ascontiguousarray(a)).cast("B")


HALF_KERNEL_MIN = 1 << 18  # values; below this numpy is as quick as a kernel launch


def to_half(a: np.ndarray) -> np.ndarray:
    """float32 → IEEE half '<f2', round to nearest even, NaN → 0 and anything beyond ±HALF_MAX
    (±Inf too) → ±HALF_MAX, so no file gets an Inf. Large arrays go to the OpenCL device this
    process baked on, if any (numpy's astype converts in scalar code); the bits are the same
    either way."""
    from . import runtime

    rt = runtime.active()
    flat = np.ascontiguousarray(a, dtype=np.float32).reshape(-1)
    if rt is None or flat.size < HALF_KERNEL_MIN:
        return _half_numpy(flat).reshape(a.shape)
    quads = flat.size // 4
    out = np.empty(flat.size, "<f2")
    head = out[:4 * quads]
    dst = rt.wrap(head, writable=True)
    rt.run("float_to_half", (quads,), rt.wrap(flat[:4 * quads]), dst)
    rt.to_host(dst, out=head)
    out[4 * quads:] = _half_numpy(flat[4 * quads:])
    return out.reshape(a.shape)


def _half_numpy(x: np.ndarray) -> np.ndarray:
    return np.clip(np.where(np.isnan(x), np.float32(0.0), x), -HALF_MAX, HALF_MAX).astype("<f2")


def decode(name: str, data: bytes, shape) -> np.ndarray:
    """The format's bytes → float32 texels of `shape` (..., channels)."""
    fmt = FORMATS[name]
    if fmt.compressed:
        *lead, height, width, _ = shape
        bw, bh = fmt.block
        blocks = np.frombuffer(data, np.uint8).reshape(*lead, -(-height // bh), -(-width // bw), 16)
        return _block_decode(name, blocks, height, width)
    if name in ("rgba16f", "rg16f", "r16f"):
        return np.frombuffer(data, "<f2").astype(np.float32).reshape(shape)
    if name in ("rgba32f", "rg32f", "r32f"):
        return np.frombuffer(data, "<f4").astype(np.float32).reshape(shape)
    if name == "r8":
        return (np.frombuffer(data, np.uint8).astype(np.float32) / 255.0).reshape(shape)
    if name == "r32ui":  # integers: uint32, not float32 (which holds only 24 bits exactly)
        return np.frombuffer(data, "<u4").astype(np.uint32).reshape(shape)
    words = np.frombuffer(data, "<u4").reshape(tuple(shape[:-1]))
    if name == "rgb9e5":
        return decode_rgb9e5(words)
    if name == "b10g11r11":
        return decode_b10g11r11(words)
    raise KeyError(fmt.name)


def encode_level(texture, level: np.ndarray) -> memoryview:
    """encode() of one level of an envbake.texture.Texture (a cube's faces: the whole level or one)."""
    return encode(texture.format, level, texture.quality, cube=texture.kind == "cube")


def _block_encode(name: str, rgb: np.ndarray, quality: str, cube: bool) -> np.ndarray:
    """RGB (..., H, W, 3) → uint8 blocks (..., ceil(H/bh), ceil(W/bw), 16), by the format's kernels."""
    if name == "bc6h":
        from . import bc6h
        from .cube import texel_solid_angles
        weights = texel_solid_angles(rgb.shape[-2]) if cube else None
        return bc6h.encode(rgb, quality=quality, energy_weights=weights)
    from . import astc
    return astc.encode(rgb, block=FORMATS[name].block, quality=quality)


def _block_decode(name: str, blocks: np.ndarray, height: int, width: int) -> np.ndarray:
    if name == "bc6h":
        from . import bc6h
        return bc6h.decode(blocks, height, width)
    from . import astc_decode
    return astc_decode.decode(blocks, FORMATS[name].block, height, width)[..., :3]


# -- packed unsigned floats ----------------------------------------------------------------------
# Filled in with the KTX2 writer (issue 2): correct rounding per the Vulkan spec's
# "Shared exponent" and "Unsigned 11/10-bit floating-point" sections.

def encode_rgb9e5(rgb: np.ndarray) -> np.ndarray:
    """float RGB (..., 3) → uint32 E5B9G9R9 words (R in bits 0-8, G 9-17, B 18-26, exponent 27-31).

    The shared-exponent algorithm of the Vulkan spec (EXT_texture_shared_exponent): clamp to
    [0, 65408], pick the exponent from the largest component, round each mantissa to nearest.
    NaN and negatives become 0, +Inf the largest finite value.
    """
    c = _clamp_unsigned(rgb, 3, 65408.0)                            # float64, exact copies of float32
    max_c = c.max(axis=-1)
    # floor(log2(max_c)) exactly, from the binary exponent; 0 (and tiny values) give the minimum.
    floor_log2 = np.where(max_c > 0.0, np.frexp(max_c)[1] - 1, -_E5_BIAS - 1)
    exp_shared = np.maximum(-_E5_BIAS - 1, floor_log2) + 1 + _E5_BIAS
    max_s = np.floor(np.ldexp(max_c, -(exp_shared - _E5_BIAS - 9)) + 0.5)
    exp_shared = np.where(max_s >= 512.0, exp_shared + 1, exp_shared)  # rounding carried into bit 9
    mant = np.floor(np.ldexp(c, -(exp_shared[..., None] - _E5_BIAS - 9)) + 0.5).astype(np.uint32)
    return (mant[..., 0] | (mant[..., 1] << 9) | (mant[..., 2] << 18)
            | (exp_shared.astype(np.uint32) << 27)).astype(np.uint32)


def decode_rgb9e5(words: np.ndarray) -> np.ndarray:
    """uint32 E5B9G9R9 words → float32 RGB (..., 3): mantissa × 2^(exponent − 15 − 9)."""
    w = np.asarray(words, dtype=np.uint32)
    mant = np.stack([w & 0x1FF, (w >> 9) & 0x1FF, (w >> 18) & 0x1FF], axis=-1).astype(np.float64)
    exponent = ((w >> 27) & 0x1F).astype(np.int64) - _E5_BIAS - 9
    return np.ldexp(mant, exponent[..., None]).astype(np.float32)


def encode_b10g11r11(rgb: np.ndarray) -> np.ndarray:
    """float RGB (..., 3) → uint32 words: R 11-bit float in bits 0-10, G 11-bit in 11-21, B 10-bit in 22-31.

    Unsigned 5-bit-exponent floats (bias 15, no sign, denormals below 2^-14), rounded to the nearest
    representable value (ties to even), clamped to the largest finite one (65024 for R/G, 64512 for
    B): never Inf. NaN and negatives become 0.
    """
    c = _clamp_unsigned(rgb, 3, 65024.0)
    r = _encode_ufloat(c[..., 0], 6)
    g = _encode_ufloat(c[..., 1], 6)
    b = _encode_ufloat(c[..., 2], 5)
    return (r | (g << 11) | (b << 22)).astype(np.uint32)


def decode_b10g11r11(words: np.ndarray) -> np.ndarray:
    """uint32 B10G11R11 words → float32 RGB (..., 3)."""
    w = np.asarray(words, dtype=np.uint32)
    return np.stack([_decode_ufloat(w & 0x7FF, 6), _decode_ufloat((w >> 11) & 0x7FF, 6),
                     _decode_ufloat((w >> 22) & 0x3FF, 5)], axis=-1).astype(np.float32)


_E5_BIAS = 15


def _clamp_unsigned(rgb: np.ndarray, channels: int, max_value: float) -> np.ndarray:
    """float64 copy of the first `channels` channels with NaN/negative → 0 and everything ≤ max_value."""
    a = np.asarray(rgb, dtype=np.float32)[..., :channels].astype(np.float64)
    a = np.where(np.isnan(a), 0.0, a)
    return np.clip(a, 0.0, max_value)


def _encode_ufloat(x: np.ndarray, mantissa_bits: int) -> np.ndarray:
    """Non-negative finite float64 → unsigned float code with a 5-bit exponent (bias 15).

    Within a binade [2^e, 2^(e+1)) the representable values are n·2^(e−m), n = 2^m..2^(m+1), and the
    code is (e + 14)·2^m + n; below 2^-14 (denormals) e is held at −14 and the same formula gives
    the code n. So rounding x / 2^(e−m) to the nearest integer picks the nearest code, and a carry
    to n = 2^(m+1) lands on the next binade's first code by itself.
    """
    e = np.where(x > 0.0, np.frexp(x)[1] - 1, -14)
    e = np.maximum(e, -14)
    n = np.rint(np.ldexp(x, -(e - mantissa_bits)))                  # exact scaling, ties to even
    code = (e + 14).astype(np.int64) * (1 << mantissa_bits) + n.astype(np.int64)
    max_code = (30 << mantissa_bits) | ((1 << mantissa_bits) - 1)   # exponent 31 is Inf/NaN
    return np.minimum(code, max_code).astype(np.uint32)


def _decode_ufloat(code: np.ndarray, mantissa_bits: int) -> np.ndarray:
    code = code.astype(np.int64)
    exponent = code >> mantissa_bits
    mantissa = (code & ((1 << mantissa_bits) - 1)).astype(np.float64)
    denormal = np.ldexp(mantissa, -14 - mantissa_bits)
    normal = np.ldexp(mantissa + (1 << mantissa_bits), exponent - _E5_BIAS - mantissa_bits)
    value = np.where(exponent == 0, denormal, normal)
    # exponent 31 is Inf (mantissa 0) or NaN; we never write it, but decode it faithfully.
    value = np.where(exponent == 31, np.where(mantissa == 0, np.inf, np.nan), value)
    return value
