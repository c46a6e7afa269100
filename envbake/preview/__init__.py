"""preview: pictures that prove a bake — split-sum spheres beside a Monte Carlo reference, distance-field
soft shadows for several k, and the BRDF LUT's two channels.

    import envbake.preview as pv
    result = pv.preview("sky_ibl", "sky_preview.png", pv.PreviewOptions(width=1024, height=512))
    result.figures["metal"][3]["relative_error"]     # split sum vs reference, roughness 0.375
    pv.preview("torus_sdf.ktx2", "shadows.html")     # one self-contained page (PNG + numbers)

What `path` is decides the picture:
  an IBL folder (manifest.json from `envbake prefilter`): a contact sheet of spheres, one column per
    roughness 0..1, for a metal and a dielectric, each shaded by the split sum, by a Monte Carlo
    reference over the source HDRI, and a heat map of their difference (preview.ibl);
  a distance volume (`envbake sdf`, with its .json sidecar): the object sphere-traced from the volume
    on a ground plane, one panel per soft-shadow k and one hard-shadow panel (preview.sdf);
  a BRDF LUT (`envbake lut`, with its sidecar): both channels as images with labelled axes (preview.lut).
A `.png` output gets its numbers in `<name>.json` beside it; an `.html` output is one page holding
the PNG (a base64 data URI) and the numbers (preview.page).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__, containers
from ..constants import FLOAT32_MAX, LUMINANCE
from ..errors import InputError, OptionError
from ..fileio import refuse_inputs
from ..options import PREVIEW_DEFAULTS, PreviewOptions, check_preview as check_options
from . import ibl, lut, page, sdf
from .ibl import (CAMERA_DIST, DIELECTRIC_F0, GRAZING_NV, HEAT_MAX, LUT_DISPLAY_SIZE, METAL_F0, SPHERE_FILL,
                  SPHERE_TAN_HALF, environment_distribution, heat_colour, reference_spheres, sphere_errors)
from .inputs import identify, source_path
from .page import tonemap
from .sdf import PENUMBRA, object_placement
from .sdf import read_volume as _read_sdf_volume

Progress = Callable[[int, int], None]  # (done, total) in rendered strips or panels

__all__ = ["PreviewOptions", "PreviewResult", "PREVIEW_DEFAULTS", "preview", "identify", "check_options",
           "reference_spheres", "environment_distribution", "sphere_errors", "object_placement", "tonemap",
           "heat_colour", "LUMINANCE", "FLOAT32_MAX", "CAMERA_DIST", "SPHERE_FILL", "SPHERE_TAN_HALF",
           "METAL_F0", "DIELECTRIC_F0", "GRAZING_NV", "HEAT_MAX", "LUT_DISPLAY_SIZE", "PENUMBRA", "Progress",
           "_read_sdf_volume"]

DEFAULT_OUTPUT = {"ibl": "preview.png", "sdf": "shadows.png", "lut": "lut.png"}
RENDER = {"ibl": ibl.render, "sdf": sdf.render, "lut": lut.render}


@dataclass
class PreviewResult:
    kind: str
    """ibl, sdf or lut."""
    path: Path
    """The picture written (.png or .html)."""
    image: np.ndarray
    """The picture as uint8 (height, width, 3)."""
    figures: dict
    """The numbers written beside the picture (see the JSON)."""
    layers: dict = field(default_factory=dict)
    """Linear float32 renders by name (IBL: metal_split, metal_reference, ...; SDF: k2, hard, ...),
    channels last, .w = n.v on spheres / visibility on the ground / -1 elsewhere."""


def preview(path, output=None, options: PreviewOptions = PREVIEW_DEFAULTS,
            progress: Progress | None = None) -> PreviewResult:
    """Render the preview of `path` (an IBL folder, an SDF volume or a BRDF LUT) to `output`
    (.png with a .json of the numbers beside it, or .html); default output by kind: preview.png,
    shadows.png, lut.png."""
    check_options(options)
    path = Path(path)
    kind, record = identify(path)
    if output is not None and Path(output).suffix.lower() not in (".png", ".html"):
        raise OptionError(f"{output}: the output must be a .png or .html file")
    output = Path(output) if output is not None else Path(DEFAULT_OUTPUT[kind])
    refuse_inputs([output, output.with_suffix(".json")], _inputs(path, kind, record, options))
    image, figures, layers = RENDER[kind](path, record, options, progress)
    figures = {"envbake_version": __version__, "kind": kind, "input": str(path), **figures}
    page.write(output, image, figures)
    return PreviewResult(kind, output, image, figures, layers)


def _inputs(path: Path, kind: str, record: dict, options: PreviewOptions) -> list[Path]:
    """Every file the preview reads: the folder's files or the file and its sidecar, the LUT, the HDRI."""
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path, containers.sidecar_path(path)]
    if kind == "sdf" and record.get("sparse") == "bricks" and isinstance(record.get("mips"), list):
        files += [path.with_name(m["file"]) for m in record["mips"]
                  if isinstance(m, dict) and isinstance(m.get("file"), str) and Path(m["file"]).name == m["file"]]
    if options.lut:
        files += [Path(options.lut), containers.sidecar_path(options.lut)]
    if kind == "ibl" and isinstance(record.get("source"), dict) and isinstance(record["source"].get("path"), str):
        with contextlib.suppress(InputError, ValueError):  # a missing or odd source is reported where it is read
            files.append(source_path(path, record["source"]))
    return files
