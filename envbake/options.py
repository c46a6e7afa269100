"""options: every stage's options dataclass and its checks, importable without numpy or OpenCL.

`envbake build` reads a manifest of bakes on every run, and most runs bake nothing (every output is
up to date or in the cache), so parsing and checking options must not pay for numpy and pyopencl
(most of a no-op build's time). The stage modules re-export these names: `envbake.cubemap.CubemapOptions`
is `envbake.options.CubemapOptions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import OptionError

# cube texel formats (envbake.formats); the last three are block-compressed, encoded by kernels
COLOR_FORMATS = ("rgba16f", "rgba32f", "rgb9e5", "b10g11r11", "bc6h", "astc-hdr-4x4", "astc-hdr-6x6")
BLOCK_FORMATS = COLOR_FORMATS[4:]
QUALITIES = ("fast", "normal", "best")  # block encoders' effort
CONTAINERS = ("ktx2", "dds", "exr")    # texture containers (envbake.containers)
NDFS = ("ggx", "beckmann")             # normal distributions of prefilter and lut
METHODS = ("auto", "fis")              # prefilter methods
GEOMETRIES = ("correlated", "schlick")  # lut masking-shadowing terms
LUT_FORMATS = ("rg16f", "rg32f")
SDF_FORMATS = ("r16f", "r32f", "r8")
SIGN_METHODS = ("winding", "parity", "none")
SDF_CONTAINERS = ("ktx2", "dds", "raw", "vdb")  # vdb: an OpenVDB level set (envbake.vdb)
SDF_MAX_BAND = 32.0  # voxels: a wider band is a dense volume
SDF_MAX_MIPS = 8


def check_choice(flag: str, value, choices) -> None:
    """OptionError naming --flag and its choices unless `value` is one of them."""
    if value not in choices:
        raise OptionError(f"--{flag} must be one of {', '.join(choices)}, not '{value}'")


def check_format_container(fmt: str, container: str | None) -> None:
    """Block formats live in KTX2 (all) and DDS (BC6H only: ASTC has no DXGI format); OpenEXR
    stores no block-compressed texels."""
    if fmt not in BLOCK_FORMATS or container is None:
        return
    if container == "exr" or (container == "dds" and fmt != "bc6h"):
        holds = "KTX2 or DDS" if fmt == "bc6h" else "KTX2 (ASTC has no DXGI format)"
        what = "OpenEXR" if container == "exr" else "DDS"
        raise OptionError(f"--format {fmt} cannot be stored in {what} (it goes in {holds})")


# -- cubemap --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CubemapOptions:
    face_size: int | None = None
    """Face size N of level 0; default: source width / 4 rounded to a power of two."""
    format: str = "rgba16f"
    """Texel format: rgba16f, rgba32f, rgb9e5, b10g11r11, or block-compressed bc6h, astc-hdr-4x4, astc-hdr-6x6."""
    quality: str = "normal"
    """Block encoders' effort (bc6h, astc-hdr-*): fast, normal or best."""
    mips: bool = True
    """Write the full mip chain down to 1 × 1 (False: level 0 only)."""
    rotate: float = 0.0
    """Turn the environment about +Y by this many degrees (right-handed: +X toward -Z)."""
    layout: str | None = None
    """Source layout (equirect, hcross, vcross, hstrip, vstrip, or cube: OpenEXR's N x 6N cube map);
    default: an EXR's envmap = cube attribute, else the aspect ratio."""
    container: str | None = None
    """ktx2, dds or exr; default: from the output's extension."""
    zstd: int | None = None
    """KTX2 Zstandard supercompression level (None: uncompressed)."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""
    max_memory: int | None = None
    """Refuse the bake (MemoryLimitError) when its estimated peak exceeds this many bytes (None:
    ENVBAKE_MAX_MEMORY, else the memory available; envbake.memory)."""
    preset: str | None = None
    """Engine preset (three; envbake.presets.CUBEMAP_PRESETS): the engine's own files (three: a folder
    of six Radiance faces px.hdr ... nz.hdr, level 0) in its cube frame; format, mips, container and
    zstd are then the preset's."""


CUBEMAP_DEFAULTS = CubemapOptions()


def check_max_memory(max_memory) -> None:
    if max_memory is not None and not (isinstance(max_memory, int) and max_memory > 0):
        raise OptionError(f"--max-memory must be a positive number of bytes, not {max_memory}")


def check_rotate(degrees: float) -> None:
    if not math.isfinite(degrees):  # a TOML manifest (nan, inf) or --rotate nan
        raise OptionError(f"--rotate must be a finite number of degrees, not {degrees}")


def check_cubemap(options: CubemapOptions) -> None:
    check_choice("format", options.format, COLOR_FORMATS)
    check_choice("quality", options.quality, QUALITIES)
    check_format_container(options.format, options.container)
    n = options.face_size
    if n is not None and (n < 1 or n & (n - 1)):
        raise OptionError(f"--size must be a power of two, not {n}")
    check_rotate(options.rotate)
    check_max_memory(options.max_memory)
    if options.preset is not None:
        from .presets import CUBEMAP_PRESETS

        check_choice("preset", options.preset, tuple(CUBEMAP_PRESETS))


# -- prefilter ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PrefilterOptions:
    ndf: str = "ggx"
    """Normal distribution function of the specular lobe: ggx or beckmann."""
    face_size: int = 256
    """Face size N of the specular cube's level 0 (a power of two >= 8)."""
    levels: int | None = None
    """Number of specular levels L (roughness k / (L - 1)); default floor(log2 N), smallest face 2 x 2."""
    method: str = "auto"
    """auto: per level the cheaper of an exact whole-sphere sum and a multi-scale (cascade) sum, both
    noise-free; fis: filtered importance sampling where it is cheaper (faster, but noisy on
    high-contrast HDRIs such as courtyard.exr it misses the error bars)."""
    samples: int = 64
    """FIS (method fis): NDF samples per texel on the first filtered level, doubling per level (it
    has a quarter of the texels, and levels with r >= 0.25 have twice tighter error bars)."""
    format: str = "rgba16f"
    """Texel format: rgba16f, rgba32f, rgb9e5, b10g11r11, or block-compressed bc6h, astc-hdr-4x4, astc-hdr-6x6."""
    quality: str = "normal"
    """Block encoders' effort (bc6h, astc-hdr-*): fast, normal or best."""
    container: str = "ktx2"
    """Container of the cube files: ktx2, dds or exr."""
    zstd: int | None = None
    """KTX2 Zstandard supercompression level (None: uncompressed)."""
    rotate: float = 0.0
    """Turn the environment about +Y by this many degrees (right-handed: +X toward -Z)."""
    irradiance: bool = True
    """Write the diffuse irradiance cube (E/π, 32 x 32 faces)."""
    skybox: bool = False
    """Also write the unfiltered cube map with its mip chain (skybox.<ext>)."""
    layout: str | None = None
    """Source layout (equirect, hcross, vcross, hstrip, vstrip, or cube: OpenEXR's N x 6N cube map);
    default: an EXR's envmap = cube attribute, else the aspect ratio."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""
    max_memory: int | None = None
    """Refuse the bake (MemoryLimitError) when its estimated peak exceeds this many bytes (None:
    ENVBAKE_MAX_MEMORY, else the memory available; envbake.memory)."""
    preset: str | None = None
    """Engine preset (filament, babylon; envbake.presets): the engine's own files, texel encoding,
    level roughness and cube frame; levels, format, container, irradiance and skybox are then the
    preset's."""


PREFILTER_DEFAULTS = PrefilterOptions()


def check_prefilter(options: PrefilterOptions) -> int:
    """Validate `options`; returns the level count L."""
    check_choice("method", options.method, METHODS)
    check_choice("ndf", options.ndf, NDFS)
    check_choice("format", options.format, COLOR_FORMATS)
    check_choice("quality", options.quality, QUALITIES)
    check_choice("container", options.container, CONTAINERS)
    check_format_container(options.format, options.container)
    n = options.face_size
    if n < 8 or n & (n - 1):
        raise OptionError(f"--size must be a power of two >= 8, not {n}")
    most = int(math.log2(n))
    levels = options.levels if options.levels is not None else most
    if not 2 <= levels <= most:
        raise OptionError(f"--levels must be between 2 and {most} for --size {n} (smallest face 2 x 2), not {levels}")
    if options.samples < 1:
        raise OptionError(f"--samples must be at least 1, not {options.samples}")
    check_rotate(options.rotate)
    check_max_memory(options.max_memory)
    if options.preset is not None:
        from .presets import PRESETS

        check_choice("preset", options.preset, tuple(PRESETS))
        engine = PRESETS[options.preset]
        if options.format not in (PREFILTER_DEFAULTS.format, engine.format, *engine.block_formats):
            # the API's and a manifest's way to the CLI's refusal: the preset writes its own encoding
            choices = ", ".join((engine.format, *engine.block_formats))
            raise OptionError(f"--format {options.format} is not one --preset {options.preset} writes ({choices})")
        levels = engine.level_count(n)
        if levels < 2:
            raise OptionError(f"--preset {options.preset} needs --size of at least 32 (its levels end at 16 x 16), "
                              f"not {n}")
    return levels


# -- lut ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LutOptions:
    size: int = 512
    """Table size N (N x N texels)."""
    ndf: str = "ggx"
    """Normal distribution: ggx (Trowbridge-Reitz) or beckmann."""
    geometry: str = "correlated"
    """Masking-shadowing: correlated (height-correlated Smith G2 of the NDF) or schlick (UE4's
    Schlick-GGX, k = alpha/2)."""
    samples: int = 8
    """Gauss–Legendre nodes per theta_h panel; the azimuth, an even function, gets samples/2
    evaluations (at least 2) of a rule twice that size."""
    format: str = "rg16f"
    """Texel format: rg16f (R16G16_SFLOAT) or rg32f."""
    multiscatter: bool = False
    """Write Filament's DFG pair (R = Int Fc V, G = Int V) for multiple-scattering compensation."""
    container: str | None = None
    """ktx2, dds or exr; default: from the output's extension."""
    zstd: int | None = None
    """KTX2 Zstandard supercompression level (None: uncompressed)."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""
    max_memory: int | None = None
    """Refuse the bake (MemoryLimitError) when its estimated peak exceeds this many bytes (None:
    ENVBAKE_MAX_MEMORY, else the memory available; envbake.memory)."""


LUT_DEFAULTS = LutOptions()


def check_lut(options: LutOptions) -> None:
    if not 1 <= options.size <= 8192:
        raise OptionError(f"--size must be between 1 and 8192, not {options.size}")
    check_choice("ndf", options.ndf, NDFS)
    check_choice("geometry", options.geometry, GEOMETRIES)
    if not 2 <= options.samples <= 64:
        raise OptionError(f"--samples must be between 2 and 64, not {options.samples}")
    check_choice("format", options.format, LUT_FORMATS)
    check_max_memory(options.max_memory)


# -- sdf ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SdfOptions:
    resolution: int = 64
    """N: voxels along the longest axis of the padded bounds (ignored when voxel_size is set)."""
    voxel_size: float | None = None
    """H: voxel edge in mesh units; overrides resolution."""
    padding: int = 2
    """P: empty voxels added on every side of the mesh's bounds."""
    format: str = "r16f"
    """r16f, r32f, or r8 (a ±4-voxel band remapped to 0..1; scale and bias in the sidecar); a .vdb
    holds r32f (float) or r16f (OpenVDB's half floats); without --format the CLI and build manifests
    give a .vdb r32f (sdf_format_for)."""
    sign: str = "winding"
    """winding (generalised winding number, robust to holes), parity (ray crossings) or none."""
    container: str | None = None
    """ktx2, dds, raw (little-endian array) or vdb (OpenVDB level set); default: from the output's
    extension (else ktx2)."""
    max_voxels: int = 512 ** 3
    """Refuse grids with more voxels than this (an OptionError naming the memory needed)."""
    beta: float = 2.0
    """Winding-number accuracy: a BVH node is summed by its expansion beyond beta × its radius."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""
    max_memory: int | None = None
    """Refuse the bake (MemoryLimitError) when its estimated peak exceeds this many bytes (None:
    ENVBAKE_MAX_MEMORY, else the memory available; envbake.memory)."""
    sparse: bool = False
    """Write a narrow-band brick volume (atlas + indirection per mip) instead of a dense volume."""
    band: float | None = None
    """Sparse outputs: the band's half-width in voxels (None: 4 for brick volumes, 3 for .vdb, OpenVDB's)."""
    mips: int = 3
    """Brick volumes: mip levels, each at twice the voxel size of the one before."""


SDF_DEFAULTS = SdfOptions()


def sdf_format_for(output) -> str:
    """The --format an sdf output gets when none is given: r32f for a .vdb (OpenVDB's FloatGrid;
    r16f there means half floats), else r16f. The CLI and build manifests both ask."""
    return "r32f" if str(output).lower().endswith(".vdb") else SDF_DEFAULTS.format


def check_sdf(options: SdfOptions) -> None:
    check_choice("format", options.format, SDF_FORMATS)
    check_choice("sign", options.sign, SIGN_METHODS)
    if options.container is not None:
        check_choice("container", options.container, SDF_CONTAINERS)
    if options.padding < 0:
        raise OptionError(f"--padding must be 0 or more, not {options.padding}")
    if options.voxel_size is not None:
        if not (options.voxel_size > 0 and math.isfinite(options.voxel_size)):
            raise OptionError(f"--voxel-size must be a positive number, not {options.voxel_size}")
    elif options.resolution <= 2 * options.padding:
        raise OptionError(f"--resolution ({options.resolution}) must exceed twice the padding ({options.padding})")
    elif options.resolution * (1 + 2 * options.padding) ** 2 > options.max_voxels:  # even for a flat mesh
        raise OptionError(f"--resolution {options.resolution} makes a grid of at least {options.resolution} x "
                          f"{1 + 2 * options.padding} x {1 + 2 * options.padding} voxels, over --max-voxels "
                          f"{options.max_voxels:,}")
    check_max_memory(options.max_memory)
    if not (options.beta > 1.0 and math.isfinite(options.beta)):
        raise OptionError(f"beta must be a finite number above 1, not {options.beta}")
    if options.band is not None and not (1.0 <= options.band <= SDF_MAX_BAND):
        raise OptionError(f"--band must be between 1 and {SDF_MAX_BAND:g} voxels, not {options.band}")
    if not 1 <= options.mips <= SDF_MAX_MIPS:
        raise OptionError(f"--mips must be between 1 and {SDF_MAX_MIPS}, not {options.mips}")


# -- preview --------------------------------------------------------------------------------------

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


def check_preview(options: PreviewOptions) -> None:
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


def prefilter_files(folder, container: str) -> list:
    """Every path a prefilter into `folder` may write: the folder, manifest.json, and each cube
    (specular, irradiance, skybox) as NAME.<container> with its sidecar."""
    from pathlib import Path

    folder = Path(folder)
    cubes = [folder / f"{name}.{container}" for name in ("specular", "irradiance", "skybox")]
    return [folder, folder / "manifest.json", *cubes, *(cube.with_name(cube.name + ".json") for cube in cubes)]
