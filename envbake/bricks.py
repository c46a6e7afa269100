"""bricks: a signed distance field's narrow band as a brick volume for shaders (`envbake sdf --sparse`).

    volume = envbake.bricks.bake(mesh, SdfOptions(sparse=True, format="r8", resolution=256))
    paths = envbake.bricks.write(volume, "bunny.ktx2", manifest)    # bunny.ktx2 (atlas),
                                                                      # bunny.mip0.ktx2 ... (indirection),
                                                                      # bunny.ktx2.json (sidecar)
    volume = envbake.bricks.read("bunny.ktx2")                        # checked, for info and preview
    d = envbake.bricks.sample(volume, points)                         # what the sidecar's GLSL computes

UE5's mesh distance field layout: per mip m (voxel size h * 2^m, every mip on the same origin), the
band's bricks of 8^3 samples, brick b holding the voxels 7b .. 7b + 7 (its last sample is its
neighbour's first, so a trilinear lookup inside one brick is seamless with the next), kept where
some sample lies within the band (|d| < band * h_m). All mips' bricks share ONE 3D atlas (one
texture binding and one sampler; each mip a contiguous run of bricks, so an engine can stream a
mip's run); the atlas is near-cubic in bricks so it fits the 3D texture size limits (WebGL2
guarantees only 256, desktop GPUs 2048). Per mip an indirection texture holds one uint32 per
brick cell: the brick's atlas coordinates x | y << 10 | z << 20, or one of two empty codes that
say whether that cell lies outside or inside (a shadow ray that starts in a wall knows it).
docs/bricks.md has the numbers behind these choices.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import band as bands
from .errors import InputError, OptionError
from .sdf import FLOAT_RANGE, Grid, _power_of_two_below

SAMPLES = 8              # samples along a brick's edge
CELLS = 7                # cells along a brick's edge (the stride between bricks)
DEFAULT_BAND = 4.0       # voxels, UE5's
CODE_OUTSIDE = 0xFFFFFFFF
CODE_INSIDE = 0xFFFFFFFE
FIELD_BITS = 10          # bits of each atlas brick coordinate in a code
MAX_ATLAS_BRICKS = 1 << FIELD_BITS  # per axis
FORMATS = ("r8", "r16f")
R8_TRUST = 0.99          # r8 lookups: a distance this close to the band's edge may be a clamped one

# The sidecar's shader code, verbatim (tests/web/bricks.html runs exactly this string): a world
# position -> the atlas texture coordinate of mip m, and the cell's code (>= 0xFFFFFFFEu: no brick,
# 0xFFFFFFFEu inside). Then distance = texture(atlas, uvw).r * scale + bias, or -/+ band_limit.
GLSL = (
    "vec3 envbake_brick_uvw(vec3 p, vec3 origin, float voxel_size, ivec3 bricks, highp usampler3D indirection, "
    "vec3 atlas_size, out uint code) {\n"
    "  vec3 v = (p - origin) / voxel_size - 0.5;\n"
    "  ivec3 b = clamp(ivec3(floor(v / 7.0)), ivec3(0), bricks - 1);\n"
    "  code = texelFetch(indirection, b, 0).r;\n"
    "  return (vec3(uvec3(code, code >> 10, code >> 20) & 1023u) * 8.0 + clamp(v - 7.0 * vec3(b), 0.0, 7.0) + 0.5)"
    " / atlas_size;\n"
    "}\n")
GLSL_DISTANCE = ("code < 0xFFFFFFFEu ? texture(atlas, uvw).r * scale + bias : "
                 "(code == 0xFFFFFFFEu ? -band_limit : band_limit)")


@dataclass
class Mip:
    level: int
    grid: Grid
    """Its voxels: h * 2^level, dims whole bricks (7 * bricks + 1), the volume's origin."""
    codes: np.ndarray
    """uint32 (Bz, By, Bx): the indirection texture."""
    first: int
    """Atlas index of its first brick (its bricks are first .. first + count - 1)."""
    count: int
    scale: float
    bias: float
    """distance = stored value * scale + bias (mesh units)."""
    limit: float
    """The band's edge in mesh units: band * voxel size."""
    min_value: float = 0.0
    max_value: float = 0.0

    @property
    def bricks(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.codes.shape[::-1])


@dataclass
class BrickVolume:
    mips: list[Mip]
    atlas: np.ndarray
    """(D, H, W) the stored texels, 8 samples a brick: r8 uint8 (value = texel / 255), r16f float16
    (value = texel); distance = value * scale + bias."""
    format: str
    band: float
    """Half-width in voxels of each mip's own voxels."""
    extra: dict = field(default_factory=dict)

    @property
    def atlas_bricks(self) -> tuple[int, int, int]:
        d, h, w = self.atlas.shape
        return w // SAMPLES, h // SAMPLES, d // SAMPLES

    @property
    def origin(self) -> tuple[float, float, float]:
        return self.mips[0].grid.origin

    @property
    def unit(self) -> float:
        """The value of one stored texel step (what a GPU's UNORM8 or half fetch returns per unit)."""
        return 1.0 / 255.0 if self.format == "r8" else 1.0


def mip_grids(grid: Grid, mips: int) -> list[Grid]:
    """The mips' grids over `grid` (a dense bake's): the same origin, voxel size h * 2^m, at least
    the same extent, in whole bricks. Mip 0's voxels are the dense grid's (and a few more)."""
    out = []
    for m in range(mips):
        dims = tuple(-(-n // (1 << m)) for n in grid.dims)
        out.append(replace(grid, dims=bands.padded_dims(dims, CELLS, SAMPLES), voxel_size=grid.voxel_size * 2 ** m))
    return out


def atlas_layout(count: int) -> tuple[int, int, int]:
    """(wb, hb, db) bricks: near-cubic, wb = hb = ceil(cbrt(count)), as few layers as hold them."""
    side = max(1, math.ceil(round(count ** (1.0 / 3.0), 9)))
    while side ** 3 < count:
        side += 1
    while side > 1 and (side - 1) ** 3 >= count:
        side -= 1
    layers = max(1, -(-count // (side * side)))
    if max(side, layers) > MAX_ATLAS_BRICKS:
        raise OptionError(f"{count:,} bricks need an atlas beyond {MAX_ATLAS_BRICKS} bricks a side; "
                          "lower --resolution or --band")
    return side, side, layers


def encoding_for(fmt: str, band_voxels: float, h: float, reach: float, name="mesh") -> tuple[float, float]:
    """(scale, bias) with distance = value * scale + bias. r8: the band -limit..limit onto 0..1,
    UE5-like; r16f: mesh units where they fit (envbake.sdf._encode's rule), else multiples of the
    power of two at or below the voxel size."""
    limit = band_voxels * h
    if fmt == "r8":
        return 2.0 * limit, -limit
    largest, smallest = FLOAT_RANGE["r16f"]
    if reach <= largest and h >= smallest:
        return 1.0, 0.0
    scale = _power_of_two_below(h)
    if reach / scale > largest:
        raise OptionError(f"{name}: distances up to {reach / h:.0f} voxels do not fit r16f")
    return scale, 0.0


def build(band_list, fmt: str, name="mesh") -> BrickVolume:
    """Pack the mips' bands (mip m's at voxel size h * 2^m, stride 7, size 8; any iterable, each
    band dropped once encoded) into one atlas of stored texels and an indirection per mip."""
    if fmt not in FORMATS:
        raise OptionError(f"--sparse stores --format r8 or r16f, not {fmt}")
    encoded, mips, half_width = [], [], None
    for level, b in enumerate(band_list):
        if (b.stride, b.size) != (CELLS, SAMPLES):
            raise ValueError(f"mip {level}: a band of stride {b.stride}, size {b.size} is not bricks")
        count = len(b.coords)
        lo, hi = (float(b.values.min()), float(b.values.max())) if count else (0.0, 0.0)
        scale, bias = encoding_for(fmt, b.half_width, b.grid.voxel_size, max(-lo, hi), name)
        encoded.append(_encode(b.values, fmt, scale, bias))
        first = sum(m.count for m in mips)
        mips.append(Mip(level, b.grid, _codes(b, first), first, count, scale, bias, b.limit(), lo, hi))
        half_width = b.half_width
    total = sum(m.count for m in mips)
    wb, hb, db = atlas_layout(total)
    slots = np.empty((db * hb * wb, SAMPLES, SAMPLES, SAMPLES), encoded[0].dtype)
    slots[total:] = 255 if fmt == "r8" else 0  # never referenced: no code points at them
    for mip, blocks in zip(mips, encoded):
        slots[mip.first:mip.first + mip.count] = blocks
    del encoded
    for mip in mips:  # the codes name atlas coordinates, now that the layout is known
        full = mip.codes < CODE_INSIDE
        index = mip.codes[full]
        mip.codes[full] = index % wb | (index // wb % hb) << FIELD_BITS | (index // (wb * hb)) << 2 * FIELD_BITS
    atlas = slots.reshape(db, hb, wb, SAMPLES, SAMPLES, SAMPLES).transpose(0, 3, 1, 4, 2, 5)
    atlas = np.ascontiguousarray(atlas).reshape(db * SAMPLES, hb * SAMPLES, wb * SAMPLES)
    return BrickVolume(mips, atlas, fmt, float(half_width))


def _codes(b: bands.Band, first: int) -> np.ndarray:
    """uint32 (Bz, By, Bx): the empty codes, and each band block's atlas index (first, first + 1, ...)."""
    codes = np.where(b.inside, np.uint32(CODE_INSIDE), np.uint32(CODE_OUTSIDE)).astype(np.uint32)
    cx, cy, cz = b.coords.T
    codes[cz, cy, cx] = np.arange(first, first + len(b.coords), dtype=np.uint32)
    return codes


def _encode(values: np.ndarray, fmt: str, scale: float, bias: float) -> np.ndarray:
    """The texels the file holds for distances `values`: r8 as uint8 (round((d - bias) / scale * 255),
    clamped), r16f as IEEE half (d / scale)."""
    v = (values - np.float32(bias)) / np.float32(scale) if (scale, bias) != (1.0, 0.0) else values
    if fmt == "r8":
        return np.round(np.clip(v, 0.0, 1.0) * np.float32(255.0)).astype(np.uint8)
    from .formats import HALF_MAX
    return np.clip(v, -HALF_MAX, HALF_MAX).astype(np.float16)


def bake(mesh, options, progress=None, grid: Grid | None = None) -> BrickVolume:
    """The brick volume of `mesh` (an envbake.mesh.Mesh) for `options` (sparse, band, mips, format),
    each mip's band baked alone (envbake.band.bake_band: the dense bake's values bit for bit)."""
    half_width = DEFAULT_BAND if options.band is None else float(options.band)
    grid = grid or bands.grid_for(mesh, options, CELLS, half_width)
    grids = mip_grids(grid, options.mips)
    weights = [g.dims[0] * g.dims[1] * g.dims[2] for g in grids]  # progress: voxels, mip by mip

    def bands_by_mip():  # one at a time: build() encodes each and lets it go
        for level, g in enumerate(grids):
            before = sum(weights[:level])
            step = None if progress is None else \
                (lambda d, t, before=before, w=weights[level]: progress(before + w * d // max(t, 1), sum(weights)))
            yield bands.bake_band(mesh, options, CELLS, half_width, grid=g, progress=step)

    return build(bands_by_mip(), options.format, getattr(mesh, "name", "mesh"))


# -- lookups: what a shader computes with the sidecar's GLSL, in numpy ------------------------------

def sample(volume: BrickVolume, points, chunk: int = 1 << 18) -> np.ndarray:
    """float32 distances at world `points` (..., 3), as the sidecar's `lookup` says: the finest mip
    with a brick in the point's cell (trilinear in the atlas as a GPU filters it; r8: and the
    distance inside 0.99 of its band, as r8 samples beyond it are clamped: the next mip, with twice the
    band, knows them better); else the coarsest mip's (its brick's value, or -/+ its band limit
    for an empty cell)."""
    points = np.asarray(points, np.float64)
    flat = points.reshape(-1, 3)
    out = np.empty(len(flat), np.float32)
    for start in range(0, len(flat), chunk):
        out[start:start + chunk] = _sample_chunk(volume, flat[start:start + chunk])
    return out.reshape(points.shape[:-1])


def _sample_chunk(volume: BrickVolume, p: np.ndarray) -> np.ndarray:
    out = np.empty(len(p), np.float32)
    todo = np.arange(len(p))
    atlas_size = np.array(volume.atlas.shape[::-1])
    for mip in volume.mips:
        code, local = cell_codes(mip, volume.origin, p[todo])
        d = np.where(code == CODE_INSIDE, np.float32(-mip.limit), np.float32(mip.limit))
        has = code < CODE_INSIDE
        corner = np.stack([code & 1023, (code >> 10) & 1023, code >> 20], axis=1)[has].astype(np.float64)
        t = corner * SAMPLES + local[has]  # texel space: sample k of a brick at k
        value = trilinear(volume.atlas, t, atlas_size) * np.float32(volume.unit)
        d[has] = value * np.float32(mip.scale) + np.float32(mip.bias)
        if mip is volume.mips[-1]:
            done = np.ones(len(d), bool)
        else:  # r8 bricks clamp their samples to the band: beyond it the next mip knows better
            done = has & (np.abs(d) < np.float32(R8_TRUST * mip.limit)) if volume.format == "r8" else has
        out[todo[done]] = d[done]
        todo = todo[~done]
        if not len(todo):
            break
    return out


def cell_codes(mip: Mip, origin, p: np.ndarray):
    """(codes, local) at world points p (n, 3): the indirection code of each point's brick cell and
    its position in that brick's samples (0..7 on each axis), as the sidecar's GLSL finds them."""
    v = (p - np.asarray(origin)) / mip.grid.voxel_size - 0.5
    b = np.clip(np.floor(v / CELLS).astype(np.int64), 0, np.array(mip.bricks) - 1)
    code = mip.codes[b[:, 2], b[:, 1], b[:, 0]]
    return code, np.clip(v - CELLS * b, 0.0, CELLS)


def trilinear(texture: np.ndarray, t: np.ndarray, size) -> np.ndarray:
    """A (D, H, W) texture filtered linearly at texel-space points t (n, 3) (texel k's centre at k),
    clamped to its edge, as OpenGL's LINEAR with CLAMP_TO_EDGE."""
    i0 = np.floor(t).astype(np.int64)
    f = (t - i0).astype(np.float32)
    hi = np.asarray(size) - 1
    out = np.zeros(len(t), np.float32)
    for corner in np.ndindex(2, 2, 2):
        c = np.asarray(corner)
        idx = np.clip(i0 + c, 0, hi)
        w = np.prod(np.where(c == 1, f, 1 - f), axis=1)
        out += w * texture[idx[:, 2], idx[:, 1], idx[:, 0]]
    return out


def dense(volume: BrickVolume, grid: Grid) -> np.ndarray:
    """The volume looked up at every voxel centre of `grid` (float32 (nz, ny, nx)): a dense
    stand-in for what a shader reads (the preview draws it)."""
    nx, ny, nz = grid.dims
    out = np.empty((nz, ny, nx), np.float32)
    ij = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy"), axis=-1).reshape(-1, 2)
    for z in range(nz):
        ijk = np.column_stack([ij, np.full(len(ij), z)])
        out[z] = sample(volume, grid.centres(ijk)).reshape(ny, nx)
    return out


# -- files ------------------------------------------------------------------------------------------

def file_names(output, mips: int) -> tuple[Path, list[Path], Path]:
    """(atlas, [indirection per mip], sidecar): out.ktx2, out.mip0.ktx2 ..., out.ktx2.json."""
    from .containers import sidecar_path

    output = Path(output)
    stem = output.name[:-len(".ktx2")] if output.name.lower().endswith(".ktx2") else output.name
    return output, [output.with_name(f"{stem}.mip{m}.ktx2") for m in range(mips)], sidecar_path(output)


def describe(volume: BrickVolume, atlas: Path, indirection: list[Path]) -> dict:
    """The sidecar's numbers: every one a shader needs."""
    wb, hb, db = volume.atlas_bricks
    d, h, w = volume.atlas.shape
    return {
        "kind": "sdf",
        "sparse": "bricks",
        "origin": list(volume.origin),
        "units": "mesh units",
        "format": volume.format,
        "band_voxels": volume.band,
        "brick": {"samples": SAMPLES, "cells": CELLS,
                  "layout": "brick (i, j, k) of mip m holds the voxels 7i .. 7i + 7 (and so on): its last sample "
                            "is the next brick's first; voxel n is at origin + (n + 0.5) * voxel_size"},
        "atlas": {"file": atlas.name, "format": volume.format, "size": [w, h, d], "size_bricks": [wb, hb, db],
                  "bricks": sum(m.count for m in volume.mips),
                  "order": "atlas brick i at (i % wb, i / wb % hb, i / (wb * hb)), its sample (x, y, z) at texel "
                           "8 * brick + (x, y, z); mip m's bricks are first .. first + count - 1",
                  "filter": "LINEAR, CLAMP_TO_EDGE"},
        "indirection": {"format": "r32ui", "filter": "NEAREST (texelFetch)",
                        "code": "atlas brick coordinates x | y << 10 | z << 20",
                        "empty_outside": CODE_OUTSIDE, "empty_inside": CODE_INSIDE,
                        "empty_distance": "+band_limit outside, -band_limit inside: at least that far"},
        "encoding": {"type": "unorm8" if volume.format == "r8" else "float16",
                     "decode": "distance = value * scale + bias (mesh units, per mip)",
                     "step": "r8: scale / 255 per mip; r16f: IEEE half rounding"},
        "mips": [{"level": m.level, "file": f.name, "voxel_size": m.grid.voxel_size, "dims": list(m.grid.dims),
                  "bricks": list(m.bricks), "first": m.first, "count": m.count, "scale": m.scale, "bias": m.bias,
                  "band_limit": m.limit, "min_value": m.min_value, "max_value": m.max_value}
                 for m, f in zip(volume.mips, indirection)],
        "glsl": GLSL,
        "glsl_distance": GLSL_DISTANCE,
        "lookup": "finest mip first: the first with a brick in the cell gives the distance (r8: only if "
                  "abs(distance) < 0.99 * band_limit, as r8 clamps its samples to the band); else the coarsest "
                  "mip's distance (its brick's, or -/+ its band_limit for an empty cell)",
    }


def write(volume: BrickVolume, output, manifest: dict | None = None) -> list[Path]:
    """The atlas KTX2, one r32ui KTX2 per mip and the sidecar; returns their paths."""
    from . import __version__, ktx2
    from .fileio import write_json
    from .texture import Texture

    atlas, indirection, sidecar = file_names(output, len(volume.mips))
    for mip, path in zip(volume.mips, indirection):  # a failure then takes back the small files
        ktx2.write(path, Texture("3d", [mip.codes[..., None]], "r32ui"))
    ktx2.write(atlas, Texture("3d", [volume.atlas[..., None]], volume.format))
    record = {"envbake_version": __version__, **describe(volume, atlas, indirection), **(manifest or {})}
    write_json(sidecar, record)
    return [atlas, *indirection, sidecar]


# -- reading (envbake info, preview): every number the sidecar states is checked before it is used --

def read(path) -> BrickVolume:
    """The brick volume whose atlas is `path` (its sidecar beside it names the rest). InputError,
    naming the file and the problem, for anything a shader could not use as the sidecar says."""
    from .containers import sidecar_path
    from .preview.inputs import read_json

    path = Path(path)
    sidecar = sidecar_path(path)
    record = read_json(sidecar)
    fail = lambda problem: InputError(sidecar, problem)  # noqa: E731
    if record.get("kind") != "sdf" or record.get("sparse") != "bricks":
        raise fail("is not a brick volume's sidecar (kind 'sdf', sparse 'bricks')")
    fmt = record.get("format")
    if fmt not in FORMATS:
        raise fail(f"format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    origin = _numbers(record.get("origin"), 3, fail, "origin")
    band = _numbers([record.get("band_voxels")], 1, fail, "band_voxels")[0]
    if not band > 0:
        raise fail(f"band_voxels must be positive, not {band}")
    brick = record.get("brick")
    if not (isinstance(brick, dict) and brick.get("samples") == SAMPLES and brick.get("cells") == CELLS):
        raise fail(f"brick must be {SAMPLES} samples with {CELLS} cells")
    entries = record.get("mips")
    if not (isinstance(entries, list) and 1 <= len(entries) <= 16 and all(isinstance(e, dict) for e in entries)):
        raise fail("mips must be a list of 1 to 16 tables")
    atlas_file = _read_texture(path, fmt, fail)
    level = atlas_file.levels[0][..., 0]
    if any(n % SAMPLES for n in level.shape):
        raise fail(f"the atlas {level.shape[::-1]} is not whole bricks of {SAMPLES}")
    if not np.isfinite(level).all():
        raise InputError(path, "holds NaN or infinite values")
    # the stored texels again (the reader decodes to float32: exact for both)
    atlas = np.round(level * 255.0).astype(np.uint8) if fmt == "r8" else level.astype(np.float16)
    size_bricks = [n // SAMPLES for n in atlas.shape[::-1]]
    mips, first = [], 0
    for level, entry in enumerate(entries):
        mip = _read_mip(path, entry, level, origin, band, first, size_bricks, fail)
        mips.append(mip)
        first += mip.count
    if first > size_bricks[0] * size_bricks[1] * size_bricks[2]:
        raise fail(f"the mips hold {first} bricks, more than the atlas's {size_bricks}")
    extra = {k: record[k] for k in ("sign_method", "negative_inside", "mesh", "bounds_min", "bounds_max", "dims",
                                    "voxel_size") if k in record}
    return BrickVolume(mips, atlas, fmt, band, extra)


def _read_mip(path: Path, entry: dict, level: int, origin, band, first, size_bricks, fail) -> Mip:
    where = f"mips[{level}]"
    name = entry.get("file")
    if not (isinstance(name, str) and name and Path(name).name == name and name not in (".", "..")):
        raise fail(f"{where}.file must be a file name beside the atlas, not {name!r}")
    h, scale, bias, limit, lo, hi = _numbers(
        [entry.get(k) for k in ("voxel_size", "scale", "bias", "band_limit", "min_value", "max_value")], 6, fail, where)
    if not (h > 0 and scale != 0 and limit > 0):
        raise fail(f"{where}: voxel_size, scale and band_limit must be non-zero (positive)")
    bricks = entry.get("bricks")
    if not (isinstance(bricks, list) and len(bricks) == 3 and all(_count(n) and n >= 1 for n in bricks)):
        raise fail(f"{where}.bricks must be three brick counts, not {bricks!r}")
    if not (_count(entry.get("first")) and _count(entry.get("count")) and entry["first"] == first):
        raise fail(f"{where}: first must be {first} (the bricks before it) and count a brick count")
    count = entry["count"]
    file = _read_texture(path.with_name(name), "r32ui", fail)
    codes = np.ascontiguousarray(file.levels[0][..., 0], np.uint32)
    if codes.shape != tuple(bricks[::-1]):
        raise InputError(path.with_name(name), f"is {codes.shape[::-1]} cells, the sidecar says {bricks}")
    full = codes < CODE_INSIDE
    x, y, z = codes & 1023, (codes >> 10) & 1023, codes >> 20
    index = x.astype(np.int64) + size_bricks[0] * (y + size_bricks[1] * z.astype(np.int64))
    inside = (x < size_bricks[0]) & (y < size_bricks[1]) & (z < size_bricks[2])
    if not np.all(~full | (inside & (index >= first) & (index < first + count))):
        raise InputError(path.with_name(name), f"names an atlas brick outside mip {level}'s {first} .. "
                                               f"{first + count - 1}")
    grid = Grid(tuple(CELLS * n + SAMPLES - CELLS for n in bricks), tuple(origin), h, tuple(origin), tuple(origin))
    return Mip(level, grid, codes, first, count, scale, bias, limit, lo, hi)


def _read_texture(path: Path, fmt: str, fail):
    from . import containers

    if not os.path.isfile(path):  # False, not OSError, for a name too long for the file system
        raise fail(f"names {path.name}, which is missing")
    data = containers.read(path)
    if data.kind != "3d" or data.format != fmt or not data.levels:
        raise InputError(path, f"is a {data.kind} {data.format} texture; the sidecar needs a 3d {fmt} one")
    return data


def _count(n) -> bool:
    return isinstance(n, int) and not isinstance(n, bool) and 0 <= n < 1 << 31


def _numbers(values, n: int, fail, what: str) -> list[float]:
    from .preview.inputs import is_float32

    if not (isinstance(values, list) and len(values) == n and all(map(is_float32, values))):
        raise fail(f"{what} must hold {n} finite number{'s' if n > 1 else ''}, not {values!r}")
    return [float(v) for v in values]
