"""preview.sdf: a distance volume sphere-traced on a ground plane, one panel per soft-shadow k
(min(k SDF(p) / |p - o|, 1) over the shadow ray's steps) and one hard-shadow panel."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from .. import containers, raw, runtime
from ..errors import InputError
from .inputs import is_float32, read_levels
from ..options import PreviewOptions
from .page import label, srgb8

log = logging.getLogger("envbake")

PENUMBRA = (0.05, 0.95)   # visibility strictly between these counts as partial shadow


def render(path: Path, record: dict, options: PreviewOptions, progress):
    rt = runtime.get(options.device)
    volume = read_volume(path, record)
    nz, ny, nx = volume.shape
    h = float(record["voxel_size"])
    lo = np.asarray(record["origin"], np.float64)
    hi = lo + np.array([nx, ny, nz]) * h
    ground, centre, radius = object_placement(volume, lo, h)
    light = np.asarray(options.light, np.float64)
    light /= np.linalg.norm(light)

    panels = [(f"k{k:g}", float(k)) for k in options.k] + [("hard", 0.0)]
    grid_cols = 2 if len(panels) > 1 else 1
    grid_rows = -(-len(panels) // grid_cols)
    pw, ph = options.width // grid_cols, options.height // grid_rows
    eye, axes, tan_half = camera(centre, radius, ground, pw / ph)
    vol_buf = rt.to_device(np.ascontiguousarray(volume, np.float32))
    f4 = lambda v: np.array([*v, 0.0], np.float32)  # noqa: E731
    layers, figures = {}, {"light": light.tolist(), "ground_y": ground, "k": list(options.k),
                           "penumbra_range": list(PENUMBRA), "panels": {}}
    for done, (name, k) in enumerate(panels, 1):
        out = rt.empty(pw * ph * 16)
        rt.run("preview_sdf", (pw, ph), np.int32(pw), np.int32(ph), vol_buf, np.int32(nx), np.int32(ny),
               np.int32(nz), f4(lo), f4(hi), np.float32(h), np.float32(ground), f4(light), np.float32(k),
               f4(eye), f4(axes[0]), f4(axes[1]), f4(axes[2]), np.float32(tan_half), out)
        layers[name] = rt.to_host(out, (ph, pw, 4))
        if progress:
            progress(done, len(panels))
    hard = layers["hard"][..., 3]
    ground_px = hard >= 0
    for name, k in panels:
        vis = layers[name][..., 3][ground_px]
        entry = {"k": k if k > 0 else None,
                 "penumbra_fraction": float(np.mean((vis > PENUMBRA[0]) & (vis < PENUMBRA[1]))),
                 "shadow_fraction": float(np.mean(vis <= PENUMBRA[0])),
                 "differs_from_hard": float(np.mean(np.abs(vis - hard[ground_px]) > PENUMBRA[0]))}
        figures["panels"][name] = entry
    figures["ground_pixels"] = int(ground_px.sum())
    log.info("preview: partial-shadow fraction of the ground: " +
             " ".join(f"{n}:{100 * e['penumbra_fraction']:.1f}%" for n, e in figures["panels"].items()))
    image = np.zeros((grid_rows * ph, grid_cols * pw, 3), np.uint8)
    for i, (name, k) in enumerate(panels):
        r, c = divmod(i, grid_cols)
        image[r * ph:(r + 1) * ph, c * pw:(c + 1) * pw] = srgb8(np.clip(layers[name][..., :3] * 2 ** options.exposure, 0, 1))
        label(image, c * pw + 4, r * ph + 3, f"soft shadow k = {k:g}" if k > 0 else "hard shadow")
    return image, figures, layers


def _brick_volume(path: Path, record: dict) -> np.ndarray:
    from .. import bricks
    from ..sdf import Grid

    volume = bricks.read(path)
    sidecar = containers.sidecar_path(path)
    dims, h = record.get("dims"), volume.mips[0].grid.voxel_size
    if not (isinstance(dims, list) and len(dims) == 3 and
            all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= m for n, m in
                zip(dims, volume.mips[0].grid.dims))):
        raise InputError(sidecar, f"dims must be three voxel counts within mip 0's, not {dims!r}")
    record.update(voxel_size=h, origin=list(volume.origin))  # what render() reads beside the volume
    grid = Grid(tuple(dims), volume.origin, h, volume.origin, volume.origin)
    out = bricks.dense(volume, grid)
    if not (out <= h).any():
        raise InputError(path, "has no surface (no distance at or below one voxel)")
    return out


def object_placement(volume: np.ndarray, origin: np.ndarray, h: float):
    """(ground_y, centre, radius): the plane under the object's lowest surface point (the first
    zero crossing of each vertical column, interpolated) and the object's bounding sphere."""
    inside = volume <= 0
    if not inside.any():
        inside = np.abs(volume) <= h  # an unsigned field: the shell around the surface
    if not inside.any():
        raise InputError("volume", "has no surface (no value at or below zero)")
    nz, ny, nx = volume.shape
    zs, ys, xs = np.nonzero(inside)
    centres = origin + (np.stack([xs, ys, zs], axis=1) + 0.5) * h
    lo, hi = centres.min(axis=0) - 0.5 * h, centres.max(axis=0) + 0.5 * h
    first = np.argmax(inside, axis=1)               # (nz, nx): first inside row of each column
    has = inside.any(axis=1)
    j = first[has]
    zi, xi = np.nonzero(has)
    above = np.maximum(j - 1, 0)
    v0, v1 = volume[zi, above, xi].astype(np.float64), volume[zi, j, xi].astype(np.float64)
    frac = np.where((j > 0) & (v0 > v1), v0 / np.maximum(v0 - v1, 1e-30), 0.5)
    ground = float(np.min(origin[1] + (above + 0.5 + frac * (j > 0)) * h))
    return ground, 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))


def camera(centre, radius, ground, aspect):
    """A camera 25 degrees above the ground, 35 degrees round from +Z, framing the object and its shadow."""
    target = np.array([centre[0], ground + 0.8 * (centre[1] - ground), centre[2]])
    el, az = math.radians(25.0), math.radians(35.0)
    back = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    tan_half = 0.5
    eye = target + back * (2.2 * radius / tan_half)
    fwd = -back
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return eye, (right, up, fwd), tan_half


def read_volume(path: Path, record: dict) -> np.ndarray:
    """The (nz, ny, nx) float32 distances of an envbake sdf output (KTX2, DDS or raw), decoded, after
    checking what the sidecar says of them (a damaged sidecar fails here, naming itself). A brick
    volume (--sparse) is looked up through its bricks at the dense grid's voxel centres, as a shader
    reads it (envbake.bricks.sample: the finest mip holding the point, else the band's edge)."""
    sidecar = containers.sidecar_path(path)
    if record.get("sparse") == "bricks":
        return _brick_volume(path, record)
    dims, h, origin = record.get("dims"), record.get("voxel_size"), record.get("origin")
    if not (isinstance(dims, list) and len(dims) == 3 and
            all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in dims)):
        raise InputError(sidecar, f"dims must be three voxel counts, not {dims!r}")
    if not (is_float32(h) and h > 0):
        raise InputError(sidecar, f"voxel_size must be a positive number, not {h!r}")
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(is_float32, origin))):
        raise InputError(sidecar, f"origin must be three numbers, not {origin!r}")
    encoding = record.get("encoding", {})
    if not (isinstance(encoding, dict) and all(is_float32(encoding.get(k, 0.0)) for k in ("scale", "bias"))):
        raise InputError(sidecar, "encoding must be a table with numbers for scale and bias")
    nx, ny, nz = dims
    if record.get("container") == "raw":
        fmt = record.get("format")
        if fmt not in raw.FORMATS:
            raise InputError(sidecar, f"unknown raw format {fmt!r}")
        volume = raw.read(path, fmt, dims).levels[0][..., 0]
    else:
        level = read_levels(path, "3d")[0]
        if level.shape[:3] != (nz, ny, nx):
            raise InputError(path, f"is {level.shape[:3]} voxels (z, y, x), the sidecar says {(nz, ny, nx)}")
        volume = np.asarray(level[..., 0], np.float32)
    if encoding.get("type") == "unorm8":
        log.warning(f"preview: {path}: an r8 volume holds distances only within its narrow band; "
                    "soft shadows from farther away come out darker than with r16f")
    volume = volume * np.float32(encoding.get("scale", 1.0)) + np.float32(encoding.get("bias", 0.0))
    if not np.isfinite(volume).all():
        raise InputError(path, "holds NaN or infinite distances (after the sidecar's scale and bias)")
    if not (volume <= h).any():
        raise InputError(path, "has no surface (no distance at or below one voxel)")
    return volume
