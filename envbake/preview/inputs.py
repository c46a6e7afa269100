"""preview.inputs: what the preview reads, checked: the kind of a path (IBL folder, SDF volume, BRDF
LUT), strict JSON, decoded texture levels and the sidecar numbers a kernel takes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import containers
from ..constants import FLOAT32_MAX
from ..errors import InputError


def identify(path: Path) -> tuple[str, dict]:
    """(kind, manifest) of an IBL folder (manifest.json) or a file with an envbake .json sidecar."""
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_dir():
        manifest_path = path / "manifest.json"
        if not manifest_path.is_file():
            raise InputError(path, "is a folder without manifest.json (not an envbake prefilter output)")
        record = read_json(manifest_path)
        if record.get("kind") != "ibl" or "specular" not in record:
            raise InputError(manifest_path, "is not an IBL manifest (kind 'ibl' with a specular entry)")
        return "ibl", record
    sidecar = containers.sidecar_path(path)
    if not sidecar.is_file():
        raise InputError(path, f"has no sidecar {sidecar.name} (preview reads envbake sdf and lut outputs)")
    record = read_json(sidecar)
    kind = record.get("kind")
    kind = {"sdf": "sdf", "brdf_lut": "lut"}.get(kind) if isinstance(kind, str) else None  # a list: no kind
    if kind is None:
        raise InputError(sidecar, f"kind '{record.get('kind')}' is neither 'sdf' nor 'brdf_lut'")
    return kind, record


def read_levels(path: Path, kind: str) -> list[np.ndarray]:
    """The texture's levels in envbake's layout (an EXR cube resampled from its N x 6N strip), all finite."""
    data = containers.read(path)
    if data.kind != kind:
        raise InputError(path, f"is a {data.kind} texture, the preview needs a {kind} texture")
    if data.texture is None:
        raise InputError(path, f"holds {data.format} texels, which envbake does not decode")
    levels = [np.asarray(level, np.float32) for level in data.texture.levels]
    bad = sum(int(np.count_nonzero(~np.isfinite(level))) for level in levels)
    if bad:
        raise InputError(path, f"holds {bad} NaN or infinite values")
    return levels


def rgba(level: np.ndarray) -> np.ndarray:
    if level.shape[-1] == 4:
        return np.ascontiguousarray(level, np.float32)
    out = np.zeros(level.shape[:-1] + (4,), np.float32)
    out[..., :level.shape[-1]] = level
    return out


def is_float32(value) -> bool:
    """Whether a JSON value is a number (not a bool) that a float32 holds finitely, as the kernels take it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return abs(float(value)) <= FLOAT32_MAX
    except OverflowError:  # an int beyond float range
        return False


def source_path(folder: Path, source: dict) -> Path:
    """The HDRI the IBL was baked from: as recorded, else relative to the IBL folder."""
    recorded = Path(source["path"])
    for candidate in (recorded, folder / recorded, folder / recorded.name):
        if candidate.is_file():
            return candidate
    raise InputError(folder / "manifest.json", f"names the source HDRI {str(recorded)!r}, which is missing "
                     "(the reference renders from it)")


def read_json(path: Path) -> dict:
    """The JSON object in `path`, strictly: NaN, Infinity and numbers beyond float range are refused."""
    try:
        record = json.loads(path.read_text(), parse_constant=_refuse_constant, parse_float=_finite_float)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not readable JSON ({exc})") from None
    except ValueError as exc:  # from the two hooks, or an integer of more than 4300 digits
        raise InputError(path, f"is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise InputError(path, "is not a JSON object")
    return record


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is beyond float range")
    return value
