"""constants: numbers more than one stage uses, defined once (the spherical-harmonics ones: envbake.sh)."""

from __future__ import annotations

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722], np.float32)
"""Relative luminance Y of linear Rec. 709 / sRGB primaries (ITU-R BT.709)."""

FLOAT32_MAX = float(np.finfo(np.float32).max)
"""The largest finite float32: the largest number a float kernel argument (or an r32f texel) holds."""

NDF_IDS = {"ggx": 0, "beckmann": 1}
"""The int a kernel takes for each normal distribution (kernels/microfacet.h: NDF_GGX, NDF_BECKMANN)."""
