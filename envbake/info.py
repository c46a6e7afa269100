"""info: describe a texture file (KTX2, KTX1, DDS, EXR) or an OpenVDB file — what `envbake info` prints.

    report = describe_file("sky.ktx2")   # dict, JSON-ready

A brick volume's atlas (`envbake sdf --sparse`, its sidecar saying so) is described as a volume too:
its mips, bricks per mip, atlas layout, band, encoding and distance range (envbake.bricks.read,
which checks the sidecar and every texture it names).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import containers

def describe_file(path) -> dict:
    """Container facts plus per-level min/max/mean per channel (of the finite texels) and the count
    of NaN or infinite ones (an OpenVDB file: envbake.vdb_read's report of its grids). Raises
    InputError for invalid files."""
    if _is_vdb(path):
        from . import vdb_read
        return vdb_read.describe(path)
    data = containers.read(path)
    report = {"file": str(path), **{k: _jsonable(v) for k, v in data.facts().items()}}
    report["level_count"] = len(data.levels)
    report["level_stats"] = [_stats(i, level) for i, level in enumerate(data.levels)]
    bricks = _brick_volume(Path(path))
    if bricks is not None:
        report["brick_volume"] = bricks
    return report


def _is_vdb(path) -> bool:
    from .vdb import MAGIC
    try:
        with open(path, "rb") as f:
            return f.read(8) == MAGIC.to_bytes(8, "little")
    except OSError:
        return False  # containers.read names the file and the reason


def _brick_volume(path: Path) -> dict | None:
    """The brick volume whose atlas `path` is (its sidecar says so), described; None for any other file."""
    from . import bricks
    from .preview.inputs import read_json

    sidecar = containers.sidecar_path(path)
    if not sidecar.is_file():
        return None
    record = read_json(sidecar)
    if record.get("sparse") != "bricks" or not isinstance(record.get("atlas"), dict) or \
            record["atlas"].get("file") != path.name:
        return None
    volume = bricks.read(path)
    out = {"format": volume.format, "band_voxels": volume.band, "origin": list(volume.origin),
           "atlas_size": list(volume.atlas.shape[::-1]), "atlas_bricks": list(volume.atlas_bricks),
           "bricks": sum(m.count for m in volume.mips), "mips": []}
    for m in volume.mips:
        codes = m.codes
        stored = _mip_values(volume, m)
        out["mips"].append({
            "level": m.level, "voxel_size": m.grid.voxel_size, "dims": list(m.grid.dims), "cells": list(m.bricks),
            "bricks": m.count, "empty_outside": int(np.count_nonzero(codes == bricks.CODE_OUTSIDE)),
            "empty_inside": int(np.count_nonzero(codes == bricks.CODE_INSIDE)), "band_limit": m.limit,
            "scale": m.scale, "bias": m.bias,
            "min": float(stored.min()) if stored.size else None, "max": float(stored.max()) if stored.size else None})
    return out


def _mip_values(volume, mip) -> np.ndarray:
    """A mip's brick samples as distances (mesh units), from the atlas."""
    wb, hb, _ = volume.atlas_bricks
    index = np.arange(mip.first, mip.first + mip.count)
    x, y, z = index % wb, index // wb % hb, index // (wb * hb)
    blocks = volume.atlas.reshape(volume.atlas.shape[0] // 8, 8, hb, 8, wb, 8)[z, :, y, :, x, :]
    return blocks.astype(np.float64) * volume.unit * mip.scale + mip.bias


def _stats(index: int, level: np.ndarray) -> dict:
    """Per channel: min, max and mean of the finite texels (None if there are none) and how many are
    NaN or infinite, so that a file holding such texels still gets a strict JSON report."""
    flat = level.reshape(-1, level.shape[-1])
    stats = {"level": index, "shape": list(level.shape[:-1]), "min": [], "max": [], "mean": [], "non_finite": []}
    for column in flat.T:
        finite = column[np.isfinite(column)].astype(np.float64)
        stats["non_finite"].append(int(column.size - finite.size))
        for key, reduce in (("min", np.min), ("max", np.max), ("mean", np.mean)):
            stats[key].append(float(reduce(finite)) if finite.size else None)
    return stats


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def format_text(report: dict) -> str:
    """Human-readable lines for a report from describe_file()."""
    if report.get("container") == "vdb":
        from . import vdb_read
        return vdb_read.format_text(report)
    dims = f"{report.get('width')}x{report.get('height')}"
    if report.get("depth"):
        dims += f"x{report['depth']}"
    lines = [f"{report['file']}: {report.get('container')} {report.get('type')} {dims}, "
             f"format {report.get('format')}, {report['level_count']} levels, {report.get('faces', 1)} faces"]
    for key, value in report.items():
        if key in ("file", "container", "type", "width", "height", "depth", "format", "faces",
                   "level_count", "level_stats", "key_values", "brick_volume"):
            continue
        lines.append(f"  {key}: {value}")
    for key, value in (report.get("key_values") or {}).items():
        lines.append(f"  kv {key}: {value}")
    for s in report["level_stats"]:
        fmt = lambda xs: "[" + ", ".join("-" if x is None else f"{x:.6g}" for x in xs) + "]"  # noqa: E731
        lines.append(f"  level {s['level']} {'x'.join(map(str, s['shape']))}: min {fmt(s['min'])} "
                     f"max {fmt(s['max'])} mean {fmt(s['mean'])}"
                     + (f" non-finite {s['non_finite']}" if any(s["non_finite"]) else ""))
    b = report.get("brick_volume")
    if b:
        lines.append(f"  brick volume: {b['format']}, band {b['band_voxels']:g} voxels, {b['bricks']} bricks of 8^3 "
                     f"(7^3 cells) in an atlas of {'x'.join(map(str, b['atlas_bricks']))} bricks "
                     f"({'x'.join(map(str, b['atlas_size']))} texels), origin {b['origin']}")
        for m in b["mips"]:
            rng = "-" if m["min"] is None else f"[{m['min']:.6g}, {m['max']:.6g}]"
            lines.append(f"  mip {m['level']}: voxel {m['voxel_size']:.6g}, {'x'.join(map(str, m['dims']))} voxels, "
                         f"{'x'.join(map(str, m['cells']))} cells: {m['bricks']} bricks, {m['empty_outside']} empty "
                         f"outside, {m['empty_inside']} empty inside; band +-{m['band_limit']:.6g}, distances {rng}")
    return "\n".join(lines)
