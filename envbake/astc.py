"""astc: ASTC HDR encoding (2D blocks of 4x4 or 6x6 texels, the HDR profile) on the OpenCL device.

    blocks = envbake.astc.encode(rgb, block=(4, 4), quality="normal", device=None)  # uint8 (..., by, bx, 16)

Texels are float32 RGB (..., H, W, 3); NaN and negatives become 0 and values above 65504 (the
largest half float) 65504. Every block uses an HDR endpoint mode without alpha (11: HDR RGB direct,
7: HDR RGB base+scale), so decoders return alpha 1.0. Edge blocks replicate the last row and column;
the replicated texels carry no weight in the error. The tables the kernels need (integer sequence
encoding, unquantization, weight infill, the block modes each quality tries) are built here from the
Khronos Data Format Specification's ASTC chapter; kernels/astc_hdr.cl does the search (docs/astc.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import runtime
from .astc_decode import infill_taps as infill  # the spec's weight infill, one copy for both

QUALITIES = ("fast", "normal", "best")
BLOCKS = ((4, 4), (6, 6))
HALF_MAX = 65504.0

# The 21 value ranges of integer sequence encoding, as level counts; an index into this tuple is a
# "range index" below (colour ranges start at 6 levels, index 4; weight ranges end at 32, index 11).
LEVELS = (2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 24, 32, 40, 48, 64, 80, 96, 128, 160, 192, 256)
WEIGHT_RANGES = LEVELS[:12]
MIN_COLOR_RANGE = 4
CEM_VALUES = {7: 4, 11: 6}  # endpoint values a partition of each mode stores


def range_form(levels: int) -> tuple[int, int, int]:
    """(trits, quints, bits) of a value in 0..levels-1: levels = 3·2^bits, 5·2^bits or 2^bits."""
    for base, form in ((3, (1, 0)), (5, (0, 1)), (1, (0, 0))):
        if levels % base == 0 and (levels // base) & (levels // base - 1) == 0:
            return (*form, (levels // base).bit_length() - 1)
    raise ValueError(levels)


def ise_bits(count: int, levels: int) -> int:
    """Bits of `count` values of `levels` levels in integer sequence encoding (spec: Data Size Determination)."""
    trits, quints, bits = range_form(levels)
    return count * bits + (8 * count * trits + 4) // 5 + (7 * count * quints + 2) // 3


def color_range(remaining_bits: int, values: int) -> int:
    """The range index a decoder derives for `values` endpoint values in `remaining_bits`: the
    largest that fits; -1 where not even 6 levels fit (an illegal block)."""
    for index in range(len(LEVELS) - 1, MIN_COLOR_RANGE - 1, -1):
        if ise_bits(values, LEVELS[index]) <= remaining_bits:
            return index
    return -1


# -- unquantization (spec: Endpoint Unquantization, Weight Unquantization) ----------------------
# B's bit patterns, most significant first; letters name the value's low bits (a = bit 0).
_COLOR_TQ = {6: ("000000000", 204), 10: ("000000000", 113), 12: ("b000b0bb0", 93), 20: ("b0000bb00", 54),
             24: ("cb000cbcb", 44), 40: ("cb0000cbc", 26), 48: ("dcb000dcb", 22), 80: ("dcb0000dc", 13),
             96: ("edcb000ed", 11), 160: ("edcb0000e", 6), 192: ("fedcb000f", 5)}
_WEIGHT_TQ = {6: ("0000000", 50), 10: ("0000000", 28), 12: ("b000b0b", 23), 20: ("b0000b0", 13),
              24: ("cb000cb", 11)}


def _pattern(pattern: str, m: int) -> int:
    out = 0
    for ch in pattern:
        out = (out << 1) | (0 if ch == "0" else (m >> (ord(ch) - ord("a"))) & 1)
    return out


def _replicate(value: int, bits: int, width: int) -> int:
    out, have = 0, 0
    while have < width:
        out, have = (out << bits) | value, have + bits
    return out >> (have - width)


def _tq_unquant(code: int, bits: int, pattern: str, c: int, width: int) -> int:
    d, m = code >> bits, code & ((1 << bits) - 1)
    a = ((1 << width) - 1) if m & 1 else 0
    unq = (d * c + _pattern(pattern, m)) ^ a
    return (a & (1 << (width - 2))) | (unq >> 2)


@lru_cache(maxsize=None)
def color_unquant(levels: int) -> tuple[int, ...]:
    """Code -> the 0..255 value a decoder reconstructs, for a colour range of `levels`."""
    trits, quints, bits = range_form(levels)
    if not (trits or quints):
        return tuple(_replicate(code, bits, 8) for code in range(levels))
    pattern, c = _COLOR_TQ[levels]
    return tuple(_tq_unquant(code, bits, pattern, c, 9) for code in range(levels))


@lru_cache(maxsize=None)
def weight_unquant(levels: int) -> tuple[int, ...]:
    """Code -> the 0..64 weight a decoder reconstructs, for a weight range of `levels`."""
    trits, quints, bits = range_form(levels)
    if levels == 3:
        raw = (0, 32, 63)
    elif levels == 5:
        raw = (0, 16, 32, 47, 63)
    elif not (trits or quints):
        raw = tuple(_replicate(code, bits, 6) for code in range(levels))
    else:
        pattern, c = _WEIGHT_TQ[levels]
        raw = tuple(_tq_unquant(code, bits, pattern, c, 7) for code in range(levels))
    return tuple(v + 1 if v > 32 else v for v in raw)


# -- integer sequence encoding: the inverse of the spec's trit and quint unpacking --------------

def decode_trits(t: int) -> tuple[int, ...]:
    """The five trits of the 8 bits T (spec: Integer Sequence Encoding)."""
    bit = lambda v, i: (v >> i) & 1  # noqa: E731
    if (t >> 2) & 7 == 7:
        c, t4, t3 = ((t >> 5) << 2) | (t & 3), 2, 2
    else:
        c = t & 0x1F
        if (t >> 5) & 3 == 3:
            t4, t3 = 2, bit(t, 7)
        else:
            t4, t3 = bit(t, 7), (t >> 5) & 3
    if c & 3 == 3:
        t2, t1, t0 = 2, bit(c, 4), (bit(c, 3) << 1) | (bit(c, 2) & (1 - bit(c, 3)))
    elif (c >> 2) & 3 == 3:
        t2, t1, t0 = 2, 2, c & 3
    else:
        t2, t1, t0 = bit(c, 4), (c >> 2) & 3, (bit(c, 1) << 1) | (bit(c, 0) & (1 - bit(c, 1)))
    return t0, t1, t2, t3, t4


def decode_quints(q: int) -> tuple[int, ...]:
    """The three quints of the 7 bits Q."""
    bit = lambda v, i: (v >> i) & 1  # noqa: E731
    if (q >> 1) & 3 == 3 and (q >> 5) & 3 == 0:
        return 4, 4, (bit(q, 0) << 2) | ((bit(q, 4) & (1 - bit(q, 0))) << 1) | (bit(q, 3) & (1 - bit(q, 0)))
    if (q >> 1) & 3 == 3:
        q2, c = 4, (((q >> 3) & 3) << 3) | ((~(q >> 5) & 3) << 1) | (q & 1)
    else:
        q2, c = (q >> 5) & 3, q & 0x1F
    if c & 7 == 5:
        q1, q0 = 4, (c >> 3) & 3
    else:
        q1, q0 = (c >> 3) & 3, c & 7
    return q0, q1, q2


@lru_cache(maxsize=None)
def trit_encode() -> tuple[int, ...]:
    """(t0 + 3 t1 + 9 t2 + 27 t3 + 81 t4) -> the smallest T that decodes to those trits. The smallest
    has zeros above the bits a shorter final group keeps (tests check it)."""
    table = [-1] * 243
    for t in range(255, -1, -1):
        digits = decode_trits(t)
        table[sum(d * 3 ** i for i, d in enumerate(digits))] = t
    return tuple(table)


@lru_cache(maxsize=None)
def quint_encode() -> tuple[int, ...]:
    """(q0 + 5 q1 + 25 q2) -> the smallest Q that decodes to those quints."""
    table = [-1] * 125
    for q in range(127, -1, -1):
        digits = decode_quints(q)
        table[sum(d * 5 ** i for i, d in enumerate(digits))] = q
    return tuple(table)


# -- block modes (spec: Block Mode, 2D layout) ------------------------------------------------

def block_mode(width: int, height: int, levels: int, planes: int = 1) -> int:
    """The 11-bit block mode of a width x height weight grid of `levels` levels, one or two planes."""
    index = WEIGHT_RANGES.index(levels)
    high, rho = divmod(index, 6)
    high |= (planes - 1) << 1                   # bit 10 (D) sits above bit 9 (P) in every row that has it
    rho += 2
    r0, r1, r2 = rho & 1, (rho >> 1) & 1, (rho >> 2) & 1
    low = (r0 << 4) | (r2 << 1) | r1            # rho in bits 4, 1, 0 (rows with bits 1..0 non-zero)
    if 4 <= width <= 7 and 2 <= height <= 5:
        return (high << 9) | ((width - 4) << 7) | ((height - 2) << 5) | low
    if 8 <= width <= 11 and 2 <= height <= 5:
        return (high << 9) | ((width - 8) << 7) | ((height - 2) << 5) | (1 << 2) | low
    if 2 <= width <= 5 and 8 <= height <= 11:
        return (high << 9) | ((height - 8) << 7) | ((width - 2) << 5) | (2 << 2) | low
    if 2 <= width <= 5 and 6 <= height <= 7:
        return (high << 9) | ((height - 6) << 7) | ((width - 2) << 5) | (3 << 2) | low
    if 2 <= width <= 3 and 2 <= height <= 5:
        return (high << 9) | (1 << 8) | ((width - 2) << 7) | ((height - 2) << 5) | (3 << 2) | low
    low = (r0 << 4) | (r2 << 3) | (r1 << 2)    # rho in bits 4, 3, 2 (bits 1..0 zero)
    if width == 12 and 2 <= height <= 5:
        return (high << 9) | ((height - 2) << 5) | low
    if height == 12 and 2 <= width <= 5:
        return (high << 9) | (1 << 7) | ((width - 2) << 5) | low
    if 6 <= width <= 9 and 6 <= height <= 9 and not high:
        return ((height - 6) << 9) | (1 << 8) | ((width - 6) << 5) | low
    raise ValueError(f"no 2D block mode for a {width}x{height} grid of {levels} levels, {planes} plane(s)")


def has_block_mode(width: int, height: int, levels: int, planes: int = 1) -> bool:
    try:
        block_mode(width, height, levels, planes)
    except ValueError:
        return False
    return True


REACH_STRIDE = 37  # kernels/astc_fit.h: a count, then up to 36 texels


def reach(block: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """uint16 (grid points, REACH_STRIDE): how many texels each grid weight reaches, then those
    texels as texel | factor << 8 (the transpose of infill)."""
    fill = infill(block, grid)
    out = np.zeros((grid[0] * grid[1], REACH_STRIDE), np.uint16)
    for t, (idx, fac) in enumerate(fill):
        for j, f in zip(idx, fac):
            if f:
                out[j, 0] += 1
                out[j, out[j, 0]] = t | (int(f) << 8)
    return out


# -- the kernels' tables ----------------------------------------------------------------------
_MASKS = (0x00, 0x80, 0xC0, 0xE0, 0xF0)  # kernels/astc_cem.h: MASK_NONE .. MASK_F0


@lru_cache(maxsize=None)
def color_quant_table() -> np.ndarray:
    """uint16 (17 ranges, 5 masks, 256 targets): code | value << 8 of the representable value nearest
    the target among those sharing its masked bits (the nearest of all where none does)."""
    table = np.zeros((len(LEVELS) - MIN_COLOR_RANGE, len(_MASKS), 256), np.uint16)
    target = np.arange(256)
    for r, levels in enumerate(LEVELS[MIN_COLOR_RANGE:]):
        values = np.array(color_unquant(levels))
        for k, mask in enumerate(_MASKS):
            distance = np.abs(values[None, :] - target[:, None]).astype(np.int64)
            mismatch = (values[None, :] & mask) != (target[:, None] & mask)
            code = np.argmin(distance + (mismatch.all(axis=1, keepdims=True) == 0) * mismatch * 1024, axis=1)
            table[r, k] = code | (values[code] << 8)
    return table


@lru_cache(maxsize=None)
def weight_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """uint8 (12, 65) nearest rank of each weight 0..64, (12, 32) rank -> weight, (12, 32) rank -> code,
    per weight range; ranks order a range's levels by the weight they decode to."""
    rank_of = np.zeros((12, 65), np.uint8)
    value = np.zeros((12, 32), np.uint8)
    code = np.zeros((12, 32), np.uint8)
    for r, levels in enumerate(WEIGHT_RANGES):
        unq = np.array(weight_unquant(levels))
        order = np.argsort(unq, kind="stable")
        value[r, :levels], code[r, :levels] = unq[order], order
        rank_of[r] = np.argmin(np.abs(unq[order][None, :] - np.arange(65)[:, None]), axis=1)
    return rank_of, value, code


MIN_CEM_RANGE = {7: 5, 11: 8}  # the coarsest colour ranges each mode's quantization keeps its mode bits at


def config_bits(cems: tuple[int, ...], planes: int = 1) -> int:
    """Bits before the colour data, with those below the weights (mixed modes' extra bits, the
    second plane's channel)."""
    base = 17 if len(cems) == 1 else (29 if len(set(cems)) == 1 else 25 + 3 * len(cems))
    return base + 2 * (planes - 1)


def legal_grids(block: tuple[int, int], cems: tuple[int, ...], planes: int = 1):
    """(grid width, grid height, weight levels) of every legal mode of `planes` weight planes for
    partitions of endpoint modes `cems` whose colour range keeps the modes' bits."""
    values = sum(CEM_VALUES[c] for c in cems)
    min_color = max(MIN_CEM_RANGE[c] for c in cems)
    out = []
    for gw in range(2, block[0] + 1):
        for gh in range(2, block[1] + 1):
            for levels in WEIGHT_RANGES:
                wbits = ise_bits(planes * gw * gh, levels)
                if 24 <= wbits <= 96 and planes * gw * gh <= 64 and has_block_mode(gw, gh, levels, planes) and \
                        color_range(128 - config_bits(cems, planes) - wbits, values) >= min_color:
                    out.append((gw, gh, levels))
    return out


def all_candidates(block: tuple[int, int]) -> list[tuple]:
    """Every legal (grid width, grid height, weight levels, endpoint mode per partition[, 2 planes])
    of one partition (one or two planes) or two (one plane), of modes 7 and 11: the space the
    quality settings were chosen from."""
    one = [g + ((c,),) for c in (11, 7) for g in legal_grids(block, (c,))]
    dual = [g + ((c,), 2) for c in (11, 7) for g in legal_grids(block, (c,), 2)]
    two = [g + (c,) for c in ((7, 7), (7, 11), (11, 7), (11, 11)) for g in legal_grids(block, c)]
    return one + dual + two


@dataclass(frozen=True)
class Search:
    """What one quality tries for one block size (kernels/astc_hdr.cl encode_block)."""
    candidates: tuple      # (grid w, grid h, weight levels, endpoint modes): each tried once, unrefined
    refits: int = 0        # rounds of endpoint and weight refinement for the two best
    patterns: int = 0      # two-partition patterns tried (the best matches of a two-means split)
    skip: float = 0.0      # no partition search where one leaves at most this squared LNS error a texel


# Chosen greedily (docs/astc.md): each the candidate that most lowered the error of a set of crops
# (the synthetic sky's sun, horizon, clouds and plain sky; courtyard, forest, studio, sunset), each
# crop's summed mPSNR error counted relative to the best any candidate reaches on it, given those
# before it, every legal candidate measured alone on those crops.
_GREEDY_4X4 = ((4, 4, 12, (11,)), (4, 4, 8, (7, 7)), (2, 3, 32, (11,), 2), (4, 3, 32, (11,)),
               (4, 4, 32, (7,)), (4, 4, 5, (11, 11)), (4, 2, 16, (11,), 2), (4, 4, 16, (11,)),
               (3, 4, 8, (11,), 2), (3, 4, 32, (11,)), (4, 3, 4, (7, 11)), (4, 4, 5, (11,), 2),
               (3, 2, 32, (11,), 2), (4, 4, 20, (11,)), (2, 4, 16, (7, 11)), (4, 4, 10, (7, 7)),
               (2, 4, 12, (11,), 2), (4, 4, 24, (11,)), (4, 2, 10, (11, 11)), (2, 4, 24, (7,), 2))
_GREEDY_6X6 = ((4, 6, 6, (11,)), (6, 2, 32, (11,)), (6, 6, 4, (11,)), (6, 5, 3, (7, 7)),
               (3, 4, 32, (11,)), (5, 6, 8, (7,)), (6, 3, 12, (11,)), (3, 6, 16, (11,)),
               (6, 6, 5, (7,)), (3, 5, 3, (7, 11)), (5, 5, 10, (7,)), (4, 3, 32, (11,)),
               (6, 6, 4, (7, 7)), (6, 6, 2, (11, 7)), (6, 3, 8, (7, 7)), (2, 6, 32, (11,)),
               (5, 6, 6, (11,)), (4, 6, 10, (11,)), (6, 5, 8, (7,)), (6, 6, 4, (7,)),
               (4, 5, 3, (7, 11)), (5, 3, 20, (11,)), (4, 6, 6, (7, 7)), (6, 4, 10, (11,)))
# best at 4x4: the real HDRIs' cube faces (bench/bench_compress.py) lost most to astcenc -thorough in
# dual-plane blocks on 3x3 and 4x3 grids of 6 to 12 levels, which the crops above never chose; those
# replace two two-partition candidates on decimated grids, the dearest (4.4 us a block each on this
# machine's CPU) for what they gave (docs/astc.md).
_DUAL_4X4 = ((3, 3, 10, (11,), 2), (4, 3, 6, (11,), 2), (4, 3, 8, (11,), 2), (4, 3, 10, (7,), 2),
             (3, 3, 12, (11,), 2), (4, 3, 8, (7,), 2))
_BEST_4X4 = tuple(c for c in _GREEDY_4X4 if c not in ((4, 3, 4, (7, 11)), (2, 4, 16, (7, 11)))) + _DUAL_4X4
SEARCH = {
    ((4, 4), "fast"): Search(tuple(c for c in _GREEDY_4X4[:12] if len(c[3]) == 1)[:4]),
    ((4, 4), "normal"): Search(_GREEDY_4X4[:10], refits=1, patterns=1, skip=4096.0),
    ((4, 4), "best"): Search(_BEST_4X4, refits=1, patterns=2, skip=4096.0),
    ((6, 6), "fast"): Search(tuple(c for c in _GREEDY_6X6[:8] if len(c[3]) == 1)[:4] + _GREEDY_6X6[3:4],
                             patterns=1, skip=4096.0),
    ((6, 6), "normal"): Search(_GREEDY_6X6[:12], refits=1, patterns=1, skip=4096.0),
    ((6, 6), "best"): Search(_GREEDY_6X6, refits=1, patterns=2, skip=4096.0),
}


def candidates(block: tuple[int, int], quality: str) -> list[tuple[int, int, int, tuple[int, ...]]]:
    """The candidates a quality tries for a block size."""
    return list(SEARCH[(tuple(block), quality)].candidates)


@lru_cache(maxsize=None)
def candidate_table(block: tuple[int, int], quality: str) -> tuple[np.ndarray, int, np.ndarray]:
    """int32 (C, 8) candidate records (kernels/astc_hdr.cl try_candidate), one-partition ones first,
    how many of them, the uint32 (T, 2) infill entries and uint16 (G, REACH_STRIDE) reach rows they
    point into."""
    records, fills, reaches, offsets = [], [], [], {}
    for gw, gh, levels, cems, *more in sorted(candidates(block, quality), key=lambda c: len(c[3])):
        planes = more[0] if more else 1
        wbits = ise_bits(planes * gw * gh, levels)
        crange = color_range(128 - config_bits(cems, planes) - wbits, sum(CEM_VALUES[c] for c in cems))
        if not (24 <= wbits <= 96 and gw <= block[0] and gh <= block[1] and crange >= 0 and
                (planes == 1 or len(cems) == 1)):
            raise ValueError(f"illegal candidate {gw}x{gh} of {levels} levels, {planes} plane(s), for {block}")
        if (gw, gh) not in offsets:
            offsets[(gw, gh)] = (sum(len(f) for f in fills), sum(len(r) for r in reaches))
            reaches.append(reach(block, (gw, gh)))
            f = infill(block, (gw, gh)).astype(np.uint32)
            shifts = np.array([0, 8, 16, 24], np.uint32)
            fills.append(np.stack([(f[:, 0] << shifts).sum(axis=1), (f[:, 1] << shifts).sum(axis=1)], axis=1))
        modes = cems[0] | (cems[-1] << 4) | (len(cems) << 8) | ((planes - 1) << 12)
        records.append([block_mode(gw, gh, levels, planes), gw, gh, WEIGHT_RANGES.index(levels), crange, modes,
                        *offsets[(gw, gh)]])
    ones = sum(1 for c in candidates(block, quality) if len(c[3]) == 1)
    return (np.array(records, np.int32), ones, np.concatenate(fills).astype(np.uint32),
            np.concatenate(reaches))


def encode(rgb: np.ndarray, block: tuple[int, int] = (4, 4), quality: str = "normal",
           device: str | None = None) -> np.ndarray:
    """float32 RGB (..., H, W, 3) -> ASTC HDR blocks, uint8 (..., ceil(H/bh), ceil(W/bw), 16), on the
    OpenCL device `device` names (runtime.current: None is the device this process baked on, else the default)."""
    block = tuple(block)
    if block not in BLOCKS:
        raise ValueError(f"ASTC HDR block {block}: envbake encodes {' and '.join('x'.join(map(str, b)) for b in BLOCKS)}")
    if quality not in QUALITIES:
        raise ValueError(f"quality {quality!r}: one of {', '.join(QUALITIES)}")
    rgb = np.ascontiguousarray(rgb, dtype=np.float32)
    if rgb.ndim < 3 or rgb.shape[-1] != 3:
        raise ValueError(f"ASTC HDR encodes (..., H, W, 3) float RGB, got shape {rgb.shape}")
    *lead, height, width, _ = rgb.shape
    bw, bh = block
    bx, by = -(-width // bw), -(-height // bh)
    images = int(np.prod(lead, dtype=np.int64))
    count = images * bx * by
    out = np.zeros((count, 16), np.uint8)
    if count:
        _run(runtime.current(device), rgb, block, quality, width, height, bx, by, count, out)
    return out.reshape(*lead, by, bx, 16)


def _run(rt, rgb, block, quality, width, height, bx, by, count, out):
    """Encode every block; then, in each image (cube face) whose decoded light misses its own by more
    than LIGHT_TOLERANCE, encode the blocks that carry light again aimed brighter (or darker) by
    multiples of what is missing, and keep for each the version that together bring the image
    closest (light_choice)."""
    search = SEARCH[(block, quality)]
    cands, ones, fills, reaches = candidate_table(block, quality)
    rank_of, value, code = weight_tables()
    ise = np.array(trit_encode() + quint_encode(), np.uint8)
    patterns = partition_table(block)
    tables = [cands, ise, rank_of, value, code, color_quant_table(), fills, reaches, patterns]
    bufs = [rt.wrap(np.ascontiguousarray(a)) for a in tables]  # the arrays stay alive while the kernel runs
    lum = _luminance(rgb)
    mean_lum = max(float(lum.mean()) if lum.size else 0.0, 1e-30)  # the level's light, for the energy term
    total = mean_lum * lum.size
    light = np.zeros((count, 3), np.float32)
    source, dst, light_buf = rt.wrap(rgb), rt.wrap(out, writable=True), rt.wrap(light, writable=True)

    def launch(blocks: np.ndarray, bias: float, energy_mu: float = ENERGY_MU) -> None:
        n = len(blocks) if blocks[0] >= 0 else count
        rt.run_items(f"astc_hdr_encode_{block[0]}x{block[1]}", n, source, np.int32(width), np.int32(height),
                     np.int32(bx), np.int32(by), np.int32(n), bufs[0], np.int32(ones), np.int32(len(cands)),
                     *bufs[1:], np.int32(len(patterns)), np.int32(search.patterns), np.int32(search.refits),
                     np.float32(search.skip), np.float32(mean_lum), np.float32(total), np.float32(bias),
                     np.float32(energy_mu), rt.wrap(blocks), dst, light_buf)
        rt.to_host(light_buf, out=light)
        rt.to_host(dst, out=out)

    launch(np.array([-1], np.int32), 0.0)
    # each image (a cube face) keeps its own light: the light stays where it is
    image = np.arange(count) // (bx * by)
    images = image[-1] + 1
    face_light = lum.reshape(images, -1).sum(axis=1)
    miss = np.bincount(image, weights=light[:, 1].astype(np.float64), minlength=images)
    held = np.bincount(image, weights=light[:, 0].astype(np.float64), minlength=images)
    # a 4x4 face of few blocks may have none above ENERGY_SHARE: all of its blocks carry its light
    # (not a face of one block, whose aimed versions step too coarsely; at 6x6 it measured mixed)
    small = block == (4, 4) and 1 < bx * by <= SMALL_FACE_BLOCKS
    if small:
        held = face_light
    off = (np.abs(miss) > LIGHT_TOLERANCE * face_light) & (held > 0)
    carriers = np.flatnonzero(((light[:, 0] > 0) | small) & off[image]).astype(np.int32)
    if not len(carriers):
        return
    share = float(np.max(np.abs(miss[off]) / held[off])) * (1.0 if miss[off].sum() < 0 else -1.0)
    versions = [(out[carriers].copy(), light[carriers, 1:].astype(np.float64))]
    for bias in share * np.array(LIGHT_BIASES):
        launch(carriers, float(np.clip(bias, -0.5, 0.5)), AIMED_MU)
        versions.append((out[carriers].copy(), light[carriers, 1:].astype(np.float64)))
    options = np.stack([v[1] for v in versions])
    chosen = np.stack([v[0] for v in versions])
    for face in np.flatnonzero(off):
        mine = np.flatnonzero(image[carriers] == face)
        pick = light_choice(options[:, mine], LIGHT_TOLERANCE * face_light[face])
        out[carriers[mine]] = chosen[pick, mine]


LUMINANCE_SLAB = 1 << 18  # texels at a time: a 1024² cube level in one piece took 350 MB of temporaries


def _luminance(rgb: np.ndarray) -> np.ndarray:
    """float64 Rec.709 luminance of each texel as the encoder sees it (NaN 0, clamped to 0 ... HALF_MAX)."""
    flat = rgb.reshape(-1, 3)
    out = np.empty(len(flat), np.float64)
    weights = np.array([0.2126, 0.7152, 0.0722], np.float32)
    for start in range(0, len(flat), LUMINANCE_SLAB):
        piece = np.clip(np.nan_to_num(flat[start:start + LUMINANCE_SLAB], nan=0.0), 0.0, HALF_MAX)
        out[start:start + LUMINANCE_SLAB] = piece.astype(np.float64) @ weights.astype(np.float64)
    return out


def light_choice(options: np.ndarray, tolerance: float) -> np.ndarray:
    """options (versions, blocks, 2): each block version's light error and squared LNS error. The
    version per block, starting from the first, switched greedily where that brings the summed light
    error closest to 0 for the least added LNS error, until within tolerance."""
    versions, blocks, _ = options.shape
    pick = np.zeros(blocks, np.int64)
    cols = np.arange(blocks)
    for _ in range(4 * blocks):
        miss = options[pick, cols, 0].sum()
        if abs(miss) <= tolerance:
            break
        gain = abs(miss) - np.abs(miss - options[pick, cols, 0][None, :] + options[:, :, 0])  # (versions, blocks)
        cost = np.maximum(options[:, :, 1] - options[pick, cols, 1][None, :], 0.0) + 1.0
        score = np.where(gain > 0, gain / cost, -np.inf)
        v, b = np.unravel_index(np.argmax(score), score.shape)
        if not np.isfinite(score[v, b]):
            break
        pick[b] = v
    return pick


ENERGY_MU = 1e10  # squared LNS error a block may spend to keep all of the level's light (1e6 for 1 %)
AIMED_MU = 1e12   # the same when blocks are aimed brighter or darker for their image's sake
LIGHT_TOLERANCE = 0.002  # of the image's light, before the blocks that carry it are encoded again
SMALL_FACE_BLOCKS = 16  # blocks a face (image) may have for every one to be aimed (levels of 16x16 at 4x4)
LIGHT_BIASES = (1.0, 2.0, 4.0, 8.0, 16.0)  # times the missing share of their light (a block's endpoints
                                          # move in steps of a few %: small aims are lost in them)


def astc_file(blocks: np.ndarray, block: tuple[int, int], width: int, height: int) -> bytes:
    """A .astc file (astcenc's container: magic, block size, 24-bit sizes) of one image's blocks."""
    header = (0x5CA1AB13).to_bytes(4, "little") + bytes([block[0], block[1], 1])
    for size in (width, height, 1):
        header += size.to_bytes(3, "little")
    return header + np.ascontiguousarray(blocks, np.uint8).tobytes()


# -- partitions (spec: Partition Pattern Generation) --------------------------------------------

def _hash52(p: int) -> int:
    m = 0xFFFFFFFF
    p ^= p >> 15
    p = (p - (p << 17)) & m
    p = (p + (p << 7)) & m
    p = (p + (p << 4)) & m
    p ^= p >> 5
    p = (p + (p << 16)) & m
    p ^= p >> 7
    p ^= p >> 3
    p = (p ^ (p << 6)) & m
    p ^= p >> 17
    return p


def select_partition(seed: int, x: int, y: int, partitions: int, small_block: bool) -> int:
    """The partition of texel (x, y) under partition index `seed` (2D: z = 0)."""
    if small_block:
        x, y = x << 1, y << 1
    seed += (partitions - 1) * 1024
    rnum = _hash52(seed)
    s = [(rnum >> sh) & 0xF for sh in (0, 4, 8, 12, 16, 20, 24, 28, 18, 22, 26)]
    s.append(((rnum >> 30) | (rnum << 2)) & 0xF)
    s = [v * v for v in s]
    if seed & 1:
        sh1, sh2 = (4 if seed & 2 else 5), (6 if partitions == 3 else 5)
    else:
        sh1, sh2 = (6 if partitions == 3 else 5), (4 if seed & 2 else 5)
    sh3 = sh1 if seed & 0x10 else sh2
    shifts = [sh1, sh2, sh1, sh2, sh1, sh2, sh1, sh2, sh3, sh3, sh3, sh3]
    s = [v >> k for v, k in zip(s, shifts)]
    a = (s[0] * x + s[1] * y + (rnum >> 14)) & 0x3F
    b = (s[2] * x + s[3] * y + (rnum >> 10)) & 0x3F
    c = (s[4] * x + s[5] * y + (rnum >> 6)) & 0x3F if partitions >= 3 else 0
    d = (s[6] * x + s[7] * y + (rnum >> 2)) & 0x3F if partitions >= 4 else 0
    if a >= b and a >= c and a >= d:
        return 0
    if b >= c and b >= d:
        return 1
    return 2 if c >= d else 3


@lru_cache(maxsize=None)
def partition_table(block: tuple[int, int]) -> np.ndarray:
    """uint32 (P, 3): seed, and the texels of partition 1 as a 64-bit mask (low, high word), of every
    distinct two-partition pattern of the block with both partitions non-empty, first seed kept."""
    bw, bh = block
    seen, rows = set(), []
    for seed in range(1024):
        mask = 0
        for t in range(bw * bh):
            mask |= select_partition(seed, t % bw, t // bw, 2, bw * bh < 31) << t
        if mask and mask != (1 << (bw * bh)) - 1 and mask not in seen:
            seen.add(mask)
            rows.append((seed, mask & 0xFFFFFFFF, mask >> 32))
    return np.array(rows, np.uint32)
