"""preview.lut: the BRDF LUT sheet, its two channels as grey images with labelled axes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import containers
from ..errors import InputError, OptionError
from .inputs import read_levels
from ..options import PreviewOptions
from .page import label


def render(path: Path, record: dict, options: PreviewOptions, progress):
    table = read_levels(path, "2d")[0]
    if table.ndim != 3 or table.shape[2] < 2:
        raise InputError(path, f"a LUT has two channels, not shape {table.shape}")
    w, hgt = options.width, options.height
    margin_l, margin_t, margin_b = 56, 24, 36
    size = min(hgt - margin_t - margin_b, w // 2 - margin_l - 8)
    if size < 8:  # two labelled panels of at least 8 x 8
        raise OptionError(f"--size {w}x{hgt} is too small for a LUT preview (at least "
                          f"{2 * (margin_l + 16)}x{margin_t + margin_b + 8})")
    image = np.full((hgt, w, 3), 24, np.uint8)
    channels = record.get("channels") or ["R", "G"]
    if not (isinstance(channels, list) and len(channels) >= 2 and all(isinstance(c, str) for c in channels)):
        raise InputError(containers.sidecar_path(path), f"channels must be a list of two names, not {channels!r}")
    figures = {"size": int(table.shape[0]), "ndf": record.get("ndf"), "geometry": record.get("geometry"),
               "axes": record.get("axes"), "channels": {}}
    for c in range(2):
        rows = ((np.arange(size) + 0.5) * table.shape[0] / size).astype(int)
        cols = ((np.arange(size) + 0.5) * table.shape[1] / size).astype(int)
        values = np.clip(table[rows][:, cols, c], 0.0, 1.0)
        x0 = c * (w // 2) + margin_l
        image[margin_t:margin_t + size, x0:x0 + size] = np.round(values * 255).astype(np.uint8)[..., None]
        label(image, x0, 4, channels[c].split(";")[0])
        label(image, x0, margin_t + size + 4, "n.v: 0")
        label(image, x0 + size - 30, margin_t + size + 4, "1")
        label(image, x0 + size // 2 - 20, margin_t + size + 18, "n.v ->")
        label(image, x0 - 52, margin_t, "r: 0")
        label(image, x0 - 52, margin_t + size - 14, "r: 1")
        label(image, x0 - 52, margin_t + size // 2 - 7, "rough")
        ch = table[..., c]
        figures["channels"]["RG"[c]] = {"meaning": channels[c], "min": float(ch.min()), "max": float(ch.max()),
                                        "mean": float(ch.mean(dtype=np.float64))}
    if progress:
        progress(1, 1)
    return image, figures, {"table": np.ascontiguousarray(table[..., :2], np.float32)}
