"""babylon_env: Babylon.js's .env environment, as EnvironmentTextureTools.CreateEnvTextureAsync writes it.

Layout (Misc/environmentTextureTools): 8 magic bytes 86 16 87 96 f6 d6 96 36, a NUL-terminated ASCII
JSON manifest ({version: 2, width, imageType: "image/png", irradiance: the spherical polynomial,
specular: {mipmaps: [{length, position}] per level per face, lodGenerationScale}}), then the images:
for each level (face size width >> level, down to 1) the faces +X -X +Y -Y +Z -Z, each a PNG in RGBD.

RGBD (Shaders/ShadersInclude/helperFunctions toRGBD): D = clamp(floor(max(255 / max(r, g, b), 1)) / 255),
rgb = (colour · D)^(1/2.2) clamped to [0, 1], all four in 8 bits; Babylon decodes (rgb)^2.2 / D.
Each face image is stored bottom row first relative to the GL face layout (the loader uploads it with
invertY). The irradiance is Babylon's spherical polynomial (see `polynomial`), in the cube frame.
"""

from __future__ import annotations

import json

import numpy as np

from .fileio import write_bytes
from .imageio import png_rgba_bytes
from .sh import IRRADIANCE_POLY_SCALE
from .texture import Texture

MAGIC = bytes([0x86, 0x16, 0x87, 0x96, 0xF6, 0xD6, 0x96, 0x36])
LOD_GENERATION_SCALE = 0.8


def rgbd(rgb: np.ndarray) -> np.ndarray:
    """float RGB (..., 3) → RGBD uint8 (..., 4), Babylon's toRGBD in float32."""
    c = np.nan_to_num(np.asarray(rgb, np.float32), nan=0.0, posinf=6.5e4, neginf=0.0).clip(0.0, None)
    peak = np.maximum(c.max(axis=-1), np.float32(1e-8))
    d = np.clip(np.floor(np.maximum(np.float32(255.0) / peak, 1.0)) / 255.0, 0.0, 1.0).astype(np.float32)
    enc = np.clip((c * d[..., None]) ** np.float32(1 / 2.2), 0.0, 1.0)
    out = np.concatenate([enc, d[..., None]], -1)
    return np.round(out * 255.0).astype(np.uint8)


def polynomial(irradiance_sh) -> dict:
    """Babylon's spherical polynomial of an SH9 irradiance (envbake's basis, E/π, in the cube frame), as
    SphericalPolynomial.FromHarmonics makes it from Babylon's harmonics of E/π (Maths/sphericalPolynomial):
    its basis carries the Condon-Shortley signs (l1-1, l11, l2-1, l21 negated), and FromHarmonics folds in
    the cosine lobe's band factors (π, 2π/3, π/4) and 1/π. Babylon's renderer turns it back into those
    harmonics (FromPolynomial) and evaluates them, so its diffuse is E/π."""
    c = np.asarray(irradiance_sh, np.float64)
    h00, h1m1, h10, h11, h2m2, h2m1, h20, h21, h22 = c[0], -c[1], c[2], -c[3], c[4], -c[5], c[6], -c[7], c[8]
    k = IRRADIANCE_POLY_SCALE  # π cosine_band(l) Y_lm's constant; 3z² - 1 = 2z² - x² - y² on the sphere
    terms = {
        "x": -k[3] * h11, "y": -k[1] * h1m1, "z": k[2] * h10,
        "xx": k[0] * h00 - k[6] * h20 + k[8] * h22,
        "yy": k[0] * h00 - k[6] * h20 - k[8] * h22,
        "zz": k[0] * h00 + 2 * k[6] * h20,
        "yz": -k[5] * h2m1, "zx": -k[7] * h21, "xy": k[4] * h2m2,
    }
    return {k: [float(v / np.pi) for v in vals] for k, vals in terms.items()}


def encode_env(texture: Texture, irradiance_sh) -> list[bytes]:
    """The .env file's bytes, as chunks: `texture` a cube in the Babylon frame, level 0 first, down to 1²."""
    images = []
    for level in texture.levels:
        for face in level:
            images.append(png_rgba_bytes(rgbd(face[::-1, :, :3])))  # bottom row first
    mipmaps, position = [], 0
    for image in images:
        mipmaps.append({"length": len(image), "position": position})
        position += len(image)
    manifest = {"version": 2, "width": texture.width, "imageType": "image/png",
                "irradiance": polynomial(irradiance_sh),
                "specular": {"mipmaps": mipmaps, "lodGenerationScale": LOD_GENERATION_SCALE}}
    text = json.dumps(manifest, separators=(",", ":"), allow_nan=False).encode("ascii")
    return [MAGIC + text + b"\0", *images]


def write(path, texture: Texture, irradiance_sh):
    """Write `texture` and its irradiance as a Babylon .env file at `path`, atomically."""
    return write_bytes(path, encode_env(texture, irradiance_sh))
