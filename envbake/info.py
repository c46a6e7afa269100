"""info: describe a texture file (KTX2, KTX1, DDS, EXR) or an OpenVDB file — what `envbake info` prints.

    report = describe_file("sky.ktx2")   # dict, JSON-ready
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
    return report


def _is_vdb(path) -> bool:
    from .vdb import MAGIC
    try:
        with open(path, "rb") as f:
            return f.read(8) == MAGIC.to_bytes(8, "little")
    except OSError:
        return False  # containers.read names the file and the reason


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
                   "level_count", "level_stats", "key_values"):
            continue
        lines.append(f"  {key}: {value}")
    for key, value in (report.get("key_values") or {}).items():
        lines.append(f"  kv {key}: {value}")
    for s in report["level_stats"]:
        fmt = lambda xs: "[" + ", ".join("-" if x is None else f"{x:.6g}" for x in xs) + "]"  # noqa: E731
        lines.append(f"  level {s['level']} {'x'.join(map(str, s['shape']))}: min {fmt(s['min'])} "
                     f"max {fmt(s['max'])} mean {fmt(s['mean'])}"
                     + (f" non-finite {s['non_finite']}" if any(s["non_finite"]) else ""))
    return "\n".join(lines)
