"""preview.options: what a preview draws (PreviewOptions) and the check of those choices."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from ..errors import OptionError

Progress = Callable[[int, int], None]  # (done, total) in rendered strips or panels


@dataclass(frozen=True)
class PreviewOptions:
    width: int = 1024
    """Width of the picture in pixels (the contact sheet, the shadow panels together, the LUT sheet)."""
    height: int = 512
    """Height of the picture in pixels."""
    columns: int = 9
    """IBL: spheres per row, roughness (i / (columns - 1)) for i = 0..columns-1 (at least 6)."""
    samples: int = 256
    """IBL: Monte Carlo samples per reference pixel (half NDF, half environment for the metal; a
    quarter NDF, half cosine, a quarter environment for the dielectric)."""
    convergence: bool = False
    """IBL: also render the reference with twice the samples and report how much it changes."""
    exposure: float = 0.0
    """Exposure in EV before the tone map (x 2^EV)."""
    albedo: float = 0.5
    """IBL: diffuse albedo of the dielectric (grey)."""
    yaw: float = 0.0
    """IBL: turn the sphere camera about +Y by this many degrees (0: looking toward -Z)."""
    dominant_direction: bool = True
    """IBL: look the prefiltered cube up along the lobe's dominant direction, mix(n, R, s (sqrt(s) + a))
    with s = 1 - a, a = r^2 (Lagarde & de Rousiers 2014), instead of the mirror direction R."""
    lut: str | None = None
    """IBL: a BRDF LUT file (envbake lut); default: bake one in memory for the IBL's NDF."""
    k: tuple[float, ...] = (2.0, 8.0, 32.0)
    """SDF: soft-shadow sharpness k of each panel (a hard-shadow panel is always added)."""
    light: tuple[float, float, float] = (-0.5, 0.8, 0.35)
    """SDF: direction toward the light (world, +Y up; normalised)."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""


PREVIEW_DEFAULTS = PreviewOptions()


def check_options(options: PreviewOptions) -> None:
    if not (16 <= options.width <= 8192 and 16 <= options.height <= 8192):
        raise OptionError(f"the picture size must be 16..8192 pixels a side, not {options.width} x {options.height}")
    if not 6 <= options.columns <= 64:
        raise OptionError(f"--columns must be between 6 and 64, not {options.columns}")
    if not 4 <= options.samples <= 1 << 16:
        raise OptionError(f"--samples must be between 4 and 65536, not {options.samples}")
    if not 0.0 <= options.albedo <= 1.0:
        raise OptionError(f"--albedo must be between 0 and 1, not {options.albedo}")
    if not options.k or any(not (k > 0 and math.isfinite(k)) for k in options.k):
        raise OptionError(f"--k must be positive numbers, not {','.join(map(str, options.k))}")
    if len(options.light) != 3 or not all(map(math.isfinite, options.light)) or options.light[1] <= 0:
        raise OptionError(f"--light must be x,y,z with y > 0 (a light above the ground), not "
                          f"{','.join(map(str, options.light))}")
    if not math.isfinite(options.exposure):
        raise OptionError("--exposure must be a finite number")
