"""Texel encoders against independent references.

- B10G11R11: every finite 11-bit and 10-bit code is decoded with the Vulkan spec's formula (written
  here), and the encoder must pick the nearest of them for values across the whole range.
- E5B9G9R9: the EXT_texture_shared_exponent / Vulkan "shared exponent" algorithm, written here
  independently (scalar Python floats), must give the same words; plus the format's error bound.
- Half / float / r8 paths: clamping to the finite range, round to nearest.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envbake import formats

# -- reference: unsigned 11/10-bit floats (Vulkan spec, "Unsigned 11-Bit/10-Bit Floating-Point Numbers")


def ufloat_value(code: int, mantissa_bits: int) -> float:
    """Value of an unsigned float code with a 5-bit exponent E and an M-bit mantissa."""
    e, m = code >> mantissa_bits, code & ((1 << mantissa_bits) - 1)
    if e == 0:
        return 2.0 ** -14 * (m / 2 ** mantissa_bits)
    if e == 31:
        return math.inf if m == 0 else math.nan
    return 2.0 ** (e - 15) * (1 + m / 2 ** mantissa_bits)


def finite_table(mantissa_bits: int) -> np.ndarray:
    """All finite values of the format, in code order (which is value order)."""
    return np.array([ufloat_value(c, mantissa_bits) for c in range(31 << mantissa_bits)])


def sample_values(table: np.ndarray, rng) -> np.ndarray:
    """Exact codes, midpoints, values just around midpoints, random log-uniform values, and beyond max."""
    mids = (table[1:] + table[:-1]) / 2
    below = np.nextafter(mids.astype(np.float32), np.float32(0))
    above = np.nextafter(mids.astype(np.float32), np.float32(np.inf))
    rand = 2.0 ** rng.uniform(-26, 16.5, 20000)
    extra = [0.0, 1e-30, 2.0 ** -25, table[-1], table[-1] * 1.001, 1e9, 3.4e38]
    return np.concatenate([table, below, above, rand, extra]).astype(np.float32)


@pytest.mark.parametrize("channel,mantissa_bits,shift,mask", [(0, 6, 0, 0x7FF), (1, 6, 11, 0x7FF),
                                                              (2, 5, 22, 0x3FF)])
def test_b10g11r11_picks_the_nearest_code(channel, mantissa_bits, shift, mask):
    table = finite_table(mantissa_bits)
    x = sample_values(table, np.random.default_rng(1))
    rgb = np.zeros((x.size, 3), np.float32)
    rgb[:, channel] = x
    words = formats.encode_b10g11r11(rgb)
    codes = (words >> shift) & mask
    others = words & ~np.uint32(mask << shift)
    assert not others.any(), "zero channels must encode as 0"
    got = table[codes]  # also proves every code is finite (< 31 << m)
    assert codes.max() <= (31 << mantissa_bits) - 1
    # The nearest finite value (values above the max map to the max): the table is increasing, so
    # it is one of the two neighbours searchsorted finds.
    assert (np.diff(table) > 0).all()
    xc = np.minimum(x.astype(np.float64), table[-1])
    hi = np.clip(np.searchsorted(table, xc), 1, table.size - 1)
    best = np.minimum(np.abs(table[hi] - xc), np.abs(table[hi - 1] - xc))
    np.testing.assert_array_equal(np.abs(got - xc), best)
    # Exact ties go to the even code (round to nearest even, like IEEE).
    mids = (table[1:] + table[:-1]) / 2
    exact_mid = np.isin(x.astype(np.float64), mids)
    assert (codes[exact_mid] % 2 == 0).all()


def test_b10g11r11_decode_matches_the_spec_formula_for_every_code():
    codes = np.arange(1 << 11, dtype=np.uint32)
    words = codes | ((codes & 0x7FF) << 11) | ((codes & 0x3FF) << 22)
    dec = formats.decode_b10g11r11(words)
    want_r = np.array([ufloat_value(int(c), 6) for c in codes], np.float32)
    want_b = np.array([ufloat_value(int(c) & 0x3FF, 5) for c in codes], np.float32)
    np.testing.assert_array_equal(dec[:, 0], want_r)
    np.testing.assert_array_equal(dec[:, 1], want_r)
    np.testing.assert_array_equal(dec[:, 2], want_b)


def test_b10g11r11_special_values():
    rgb = np.array([[np.nan, -1.0, np.inf], [-0.0, -np.inf, 1e30], [65024.0, 65024.0, 64512.0]], np.float32)
    dec = formats.decode_b10g11r11(formats.encode_b10g11r11(rgb))
    np.testing.assert_array_equal(dec, [[0, 0, 64512], [0, 0, 64512], [65024, 65024, 64512]])
    assert np.isfinite(dec).all()


# -- reference: shared exponent (EXT_texture_shared_exponent, Vulkan "Shared Exponent Format")

N, B, EMAX = 9, 15, 31
SHAREDEXP_MAX = (2 ** N - 1) / 2 ** N * 2 ** (EMAX - B)


def rgb9e5_reference(r: float, g: float, b: float) -> int:
    def clamp(c):
        return 0.0 if (math.isnan(c) or c <= 0) else min(c, SHAREDEXP_MAX)
    rc, gc, bc = clamp(r), clamp(g), clamp(b)
    maxc = max(rc, gc, bc)
    log2_floor = math.floor(math.log2(maxc)) if maxc > 0 else -math.inf
    exp_p = max(-B - 1, log2_floor) + 1 + B
    max_s = math.floor(maxc / 2 ** (exp_p - B - N) + 0.5)
    exp_s = exp_p if max_s < 2 ** N else exp_p + 1
    scale = 2 ** (exp_s - B - N)
    rs, gs, bs = (math.floor(c / scale + 0.5) for c in (rc, gc, bc))
    return int(rs | (gs << 9) | (bs << 18) | (int(exp_s) << 27))


def rgb9e5_inputs(rng) -> np.ndarray:
    n = 6000
    big = 2.0 ** rng.uniform(-30, 17, (n, 1))
    rel = rng.uniform(0, 1, (n, 3)) ** 3          # spread: some components far below the max
    rand = (big * rel).astype(np.float32)
    # Values at rounding boundaries: mantissa .5 steps at many exponents, and just under powers of two.
    e = np.arange(-25, 17, dtype=np.float64)
    boundary = np.stack([(511.5 * 2.0 ** (e - 9)), 2.0 ** e, np.nextafter(2.0 ** e, 0)], axis=-1)
    special = np.array([[0, 0, 0], [np.nan, 1, 2], [-1, 0.5, 0.25], [np.inf, 1, 0], [65408, 65408, 65408],
                        [65535, 1, 1], [1e-9, 1e-9, 1e-9], [2 ** -16, 2 ** -24, 0]], np.float64)
    return np.concatenate([rand, boundary.astype(np.float32), special.astype(np.float32)])


def test_rgb9e5_matches_the_spec_algorithm():
    x = rgb9e5_inputs(np.random.default_rng(2))
    got = formats.encode_rgb9e5(x)
    want = np.array([rgb9e5_reference(*map(float, row)) for row in x], np.uint32)
    bad = np.nonzero(got != want)[0]
    assert bad.size == 0, f"{bad.size} words differ, first: {x[bad[0]]} -> {got[bad[0]]:#x} != {want[bad[0]]:#x}"


def test_rgb9e5_error_bound_and_range():
    x = rgb9e5_inputs(np.random.default_rng(3)).astype(np.float64)
    words = formats.encode_rgb9e5(x)
    dec = formats.decode_rgb9e5(words).astype(np.float64)
    clamped = np.clip(np.nan_to_num(x, nan=0.0, posinf=SHAREDEXP_MAX), 0, SHAREDEXP_MAX)
    exponent = (words >> 27).astype(np.int64)
    half_step = 0.5 * 2.0 ** (exponent - B - N)
    assert (np.abs(dec - clamped) <= half_step[:, None] * (1 + 1e-12)).all()
    # Above the smallest exponent the error is at most 2^-9 of the largest component (its mantissa
    # is normalised to >= 256); below it, at most half the smallest step, 2^-25.
    maxc = clamped.max(axis=1)
    err = np.abs(dec - clamped).max(axis=1)
    normal = maxc >= 2.0 ** -B
    assert normal.sum() > 1000 and (~normal).sum() > 100
    assert (err[normal] <= maxc[normal] * 2.0 ** -9).all()
    assert (err[~normal] <= 2.0 ** -25).all()
    assert dec.max() == SHAREDEXP_MAX == 65408.0 and np.isfinite(dec).all() and (dec >= 0).all()


def test_rgb9e5_exact_values_round_trip():
    rng = np.random.default_rng(4)
    e = rng.integers(0, 32, 500)
    m = rng.integers(0, 512, (500, 3))
    m[:, 0] = np.maximum(m[:, 0], 256)   # a normalised max component, so the exponent is unique
    x = (m * 2.0 ** (e - B - N)[:, None]).astype(np.float32)
    dec = formats.decode_rgb9e5(formats.encode_rgb9e5(x))
    np.testing.assert_array_equal(dec, x)


# -- half / float / r8 paths

def test_half_paths_clamp_to_the_finite_max_and_round_to_nearest():
    x = np.array([[1e6, -1e6, 65519.0, 65520.0], [1.0, 1.0 + 2 ** -11, 1.0 + 3 * 2 ** -11, 2 ** -25]],
                 np.float32)
    dec = formats.decode("rgba16f", formats.encode("rgba16f", x), x.shape)
    assert np.isfinite(dec).all()
    # Half spacing at 1.0 is 2^-10: 1 + 2^-11 is a tie → even (1.0); 1 + 3·2^-11 → 1 + 2^-9.
    np.testing.assert_array_equal(dec, [[65504, -65504, 65504, 65504], [1.0, 1.0, 1.0 + 2 ** -9, 0.0]])
    for name, ch in (("rg16f", 2), ("r16f", 1)):
        v = np.full((3, ch), 7e4, np.float32)
        assert (formats.decode(name, formats.encode(name, v), v.shape) == 65504).all()


def test_half_kernel_matches_numpy_bit_for_bit():
    """Large arrays convert on the OpenCL device once a runtime is open: the same bits as numpy's
    astype (round to nearest even, subnormals, signed zero, ties) for every float16 rounding case."""
    from envbake import runtime

    runtime.get()
    rng = np.random.default_rng(9)
    halves = np.arange(1 << 16, dtype=np.uint16).view(np.float16)
    halves = halves[np.isfinite(halves)].astype(np.float32)
    ties = (halves[:-1].astype(np.float64) + halves[1:]) / 2  # midpoints between neighbouring halves
    ties = ties[np.isfinite(ties) & (np.abs(ties) <= formats.HALF_MAX)].astype(np.float32)
    near = np.concatenate([np.nextafter(ties, np.float32(-np.inf)), np.nextafter(ties, np.float32(np.inf))])
    rand = (rng.standard_normal(formats.HALF_KERNEL_MIN) * np.exp2(rng.uniform(-26, 16, formats.HALF_KERNEL_MIN)))
    x = np.concatenate([[0.0, -0.0, 65504.0, -65504.0], halves, ties, near, rand.astype(np.float32)])
    x = np.clip(x, -formats.HALF_MAX, formats.HALF_MAX).astype(np.float32)
    x = x[:x.size - (x.size - 3) % 4]
    assert x.size >= formats.HALF_KERNEL_MIN and x.size % 4 == 3  # the kernel path, with a remainder
    got = formats.to_half(x)
    np.testing.assert_array_equal(got.view(np.uint16), x.astype("<f2").view(np.uint16))
    # out of range, in the kernel and in the numpy remainder: NaN -> 0, beyond ±65504 -> ±65504
    bad = np.array([np.nan, np.inf, -np.inf, 1e6, -1e6, 65520.0, -np.nan], np.float32)
    x[:bad.size], x[-3:] = bad, bad[:3]
    want = x.astype(np.float64)
    want[np.isnan(want)] = 0.0
    want = np.clip(want, -65504.0, 65504.0).astype("<f2")
    np.testing.assert_array_equal(formats.to_half(x).view(np.uint16), want.view(np.uint16))


def test_float_paths_keep_finite_values_exactly():
    rng = np.random.default_rng(5)
    for name, ch in (("rgba32f", 4), ("rg32f", 2), ("r32f", 1)):
        v = (rng.standard_normal((5, 7, ch)) * 1e30).astype(np.float32)
        v[0, 0, 0] = np.finfo(np.float32).max
        data = formats.encode(name, v)
        assert len(data) == v.size * 4
        np.testing.assert_array_equal(np.frombuffer(data, "<f4").reshape(v.shape), v)


def test_r8_rounds_to_nearest_and_clamps():
    x = np.array([[-1.0], [0.0], [0.5 / 255 - 1e-6], [0.5 / 255 + 1e-6], [0.5], [1.0], [7.0]], np.float32)
    b = np.frombuffer(formats.encode("r8", x), np.uint8)
    np.testing.assert_array_equal(b, [0, 0, 0, 1, 128, 255, 255])


def test_packed_words_are_little_endian():
    x = np.array([[1.0, 0.5, 0.25]], np.float32)
    # rgb9e5 of (1, .5, .25): exponent 16, mantissas 256, 128, 64.
    want = 256 | (128 << 9) | (64 << 18) | (16 << 27)
    assert formats.encode("rgb9e5", x) == want.to_bytes(4, "little")
    # b10g11r11 of (1, .5, .25): 11-bit 1.0 = exp 15 → 0x3C0; 0.5 → 0x380; 10-bit 0.25 = exp 13 → 0x1A0.
    want = 0x3C0 | (0x380 << 11) | (0x1A0 << 22)
    assert formats.encode("b10g11r11", x) == want.to_bytes(4, "little")
