"""memory: each bake's peak memory, estimated before any work, and the one-line refusal when it cannot fit.

    estimate = memory.cubemap_estimate(header, options, "ktx2")   # an Estimate: named parts in bytes
    memory.check(estimate, "sky.exr", options.max_memory, at)   # MemoryLimitError (exit 1) if it cannot fit

envbake.stages names each stage's estimate and the option that sizes it, and runs the check.

An estimate is a small model of the process's peak resident memory: a baseline (the interpreter,
numpy, OpenImageIO, pyopencl and the PoCL device) plus named buffers, each so many bytes per texel,
voxel or triangle. The coefficients were measured on today's code (the peak `ru_maxrss` of a child
process; docs/limits.md has the table): when a stage's buffers change, re-measure with
`tests/test_memory.py`'s figures and update its constants here.

What a bake may use is the memory available (/proc/meminfo MemAvailable, a cgroup's limit, the
address-space limit RLIMIT_AS), or `--max-memory` / ENVBAKE_MAX_MEMORY when set. The refusal names
the largest size that fits. Importing this module loads no numpy (envbake build reads its manifest
with it); reading an image's header goes through envbake.imageio.
"""

from __future__ import annotations

import math
import os
import resource
from dataclasses import dataclass, field
from pathlib import Path

from .errors import EnvbakeError, OptionError
from .options import BLOCK_FORMATS

KiB, MiB, GiB = 1 << 10, 1 << 20, 1 << 30
MAX_MEMORY_ENV = "ENVBAKE_MAX_MEMORY"

# -- the model's constants (measured; see docs/limits.md) ---------------------------------------

BASELINE = 160 * MiB        # python, numpy, pyopencl and the PoCL CPU devices, doing nothing (lut --size 8)
IMAGE_LIBRARIES = 40 * MiB  # OpenImageIO and OpenEXR, loaded by the HDRI stages
MESH_LIBRARIES = 2 * MiB    # what the mesh readers add (sdf of spot.obj, 5856 triangles, at N = 64)
# Address space a process reserves beyond its resident peak (libraries mapped but not read, thread
# stacks, malloc arenas; the CLI's command thread has its own arena): RLIMIT_AS counts it
# (VmPeak - VmHWM, docs/limits.md).
ADDRESS_SLACK = 800 * MiB

# HDRI source, per source pixel: the file's bytes (hashed), the decoded RGB (half or float), the
# RGBA float32 copy the bake reads.
SOURCE_RGBA = 16
SOURCE_DECODED = {"half": 6, "float": 12}

# Cube map, per texel of level 0 (6 n² texels).
LEVEL0 = {"half": 8, "float": 16}  # level 0 as the kernel makes it: half for an rgba16f KTX2/DDS file
MIPS = 16 / 3                       # float32 mip chain: 1/4 + 1/16 + ... of level 0
# What writing the file adds, per level-0 texel: encoded copies and encoder temporaries.
CUBE_WRITE = {
    "ktx2-streamed": 2.0,   # rgba16f KTX2: level 0 goes to the file as baked; level 1 also in half
    "rgba16f": 1.0,         # DDS (level 0 is already half): the mips' half copies, partly freed
    "zstd": 6.5,            # the compressed file in memory (zstd level 3 on sunset.exr)
    "rgba32f": 21.3,        # the file's float32 copy of every level
    "packed": 23.5,         # rgb9e5, b10g11r11: RGB copies and the 4-byte words, encoded in slabs
    "exr": 41.5,            # OpenEXR: half/float copies and its line buffers
    "blocks": 14.0,         # bc6h, astc-hdr-*: the RGB copy the encoder reads, its blocks and the file
}
ENGINE_FRAME = 113.0        # cubemap --preset three: level 0 turned into three's frame, six Radiance files
# Prefilter, per texel of the specular level 0 (the cube chain, the rest split off it and its
# chain on the device, the cascade's partial sums, the specular levels, the encoded files).
PREFILTER_AUTO = 225.0
PREFILTER_FIS = 136.0
PREFILTER_FIXED = 5 * MiB   # irradiance rows (6 · 257² · 48 B at 256² and up), tables, sun list
# LUT, per texel: the float32 result on the device, its host copy, the encoded file.
LUT_TEXEL = 16
# SDF, per voxel (the volume is baked in tiles of brick layers: the device holds one tile).
SDF_VOXEL = 10               # the float32 volume, one tile on the device, the encoded copy and the file
SDF_TRIANGLE = 450          # per triangle: the mesh arrays, welding, the BVH and its expansions (1.1M-triangle bunny)
# Sparse SDF (envbake.sparse), sized by its band, not its grid: per block of the grid (its sign, the
# octree's marks), per band block (its 8^3 float32 samples, room for the candidates), and the
# working set of a chunk of bricks (constant), per stride.
SPARSE_BLOCK = 2
SPARSE_BAND_BLOCK = {8: 2700, 7: 2400}   # bunny and its 1.1M-triangle subdivision, N = 128 to 2048 (docs/sparse.md)
SPARSE_CHUNK = {8: 35 * MiB, 7: 55 * MiB}  # a chunk of SPARSE_CHUNK_BRICKS (envbake.sparse.CHUNK_BRICKS)
SPARSE_CHUNK_BRICKS = 1 << 15
SPARSE_BLOCK_BRICKS = {8: 8, 7: 6}  # bricks a band block brings to a chunk
SPARSE_BAND_DEPTH = 5.25    # voxels a block reaches beyond the band on average (0.75 x its 7-voxel span)


class MemoryLimitError(EnvbakeError):
    """A bake that cannot fit in the memory available (exit 1)."""


@dataclass
class Estimate:
    """A bake's estimated peak: `parts` name each buffer's bytes (the baseline included)."""
    stage: str                 # "cubemap"
    option: str                # the option that sizes it, "--size"
    value: int                 # its value
    parts: dict[str, float] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return int(sum(self.parts.values()))


# -- estimates ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ImageHeader:
    width: int
    height: int
    decoded: str   # "half" or "float": what the reader decodes to
    cube: bool     # an OpenEXR cube map (envmap = cube)
    file_bytes: int


def read_header(path) -> ImageHeader | None:
    """Width, height and sample type from the image's header, without decoding it (None: no such
    or unreadable image; the reader reports that itself)."""
    try:
        file_bytes = os.stat(path).st_size
    except OSError:
        return None
    from .imageio import UnreadableImage, open_image

    try:
        image = open_image(path)
    except UnreadableImage:  # read_hdri reports it
        return None
    with image:
        cube = image.string_attribute("textureformat").lower() == "cubeface environment"
        decoded = "half" if image.pixel_format == "half" else "float"
        return ImageHeader(image.width, image.height, decoded, cube, file_bytes)


def _source_parts(header: ImageHeader) -> dict[str, float]:
    pixels = header.width * header.height
    return {"baseline": BASELINE + IMAGE_LIBRARIES, "source file": header.file_bytes,
            "source decoded": pixels * SOURCE_DECODED[header.decoded], "source rgba": pixels * SOURCE_RGBA}


def _default_face(header: ImageHeader, layout: str | None) -> int:
    """The face size a bake takes without --size (Environment.face_size_hint): an equirect's width
    / 4, a strip's or OpenEXR cube's short side, a cross's long side / 4, as a power of two."""
    w, h = header.width, header.height
    layout = layout or ("cube" if header.cube else "equirect" if w == 2 * h else None)
    n = w / 4 if layout == "equirect" else min(w, h) if layout in ("cube", "hstrip", "vstrip") or 6 * min(w, h) \
        == max(w, h) else max(w, h) / 4
    return max(1, 1 << int(round(math.log2(max(n, 1)))))


def _cube_write(fmt: str, container: str, zstd: int | None) -> tuple[str, str]:
    """(how level 0 is held, the CUBE_WRITE entry) for a cube file of `fmt` in `container`."""
    half = fmt == "rgba16f" and container != "exr"
    if container == "exr":
        return "float", "exr"
    if fmt in BLOCK_FORMATS:
        return "float", "blocks"
    if half and container == "ktx2" and zstd is None:
        return "half", "ktx2-streamed"
    if zstd is not None:
        return ("half" if half else "float"), "zstd"
    if half:
        return "half", "rgba16f"
    return "float", "rgba32f" if fmt == "rgba32f" else "packed"


def cube_parts(n: int, fmt: str, container: str, zstd: int | None, mips: bool) -> dict[str, float]:
    texels = 6 * n * n
    held, write = _cube_write(fmt, container, zstd)
    streamed_alone = write == "ktx2-streamed" and not mips  # no level 1 to make in half
    return {"level 0": texels * LEVEL0[held], "mips": texels * MIPS if mips else 0,
            f"writing ({write})": 0 if streamed_alone else texels * CUBE_WRITE[write]}


def cubemap_estimate(header: ImageHeader, options, container: str) -> Estimate:
    n = options.face_size or _default_face(header, options.layout)
    parts = _source_parts(header)
    if options.preset is not None:  # float32 level 0 and its mips, then the engine's frame and files
        parts.update({"level 0": 6 * n * n * LEVEL0["float"], "mips": 6 * n * n * MIPS,
                      "engine frame, files": 6 * n * n * ENGINE_FRAME})
    else:
        parts.update(cube_parts(n, options.format, container, options.zstd, options.mips))
    return Estimate("cubemap", "--size", n, parts)


def prefilter_estimate(header: ImageHeader, options, container: str | None = None) -> Estimate:
    n = options.face_size
    per_texel = PREFILTER_FIS if options.method == "fis" else PREFILTER_AUTO
    parts = _source_parts(header)
    parts.update({"cube chain, rest, partial sums, levels, files": 6 * n * n * per_texel,
                  "irradiance and tables": PREFILTER_FIXED})
    return Estimate("prefilter", "--size", n, parts)


def lut_estimate(options) -> Estimate:
    return Estimate("lut", "--size", options.size,
                    {"baseline": BASELINE, "table, host copy, file": options.size ** 2 * LUT_TEXEL})


def sdf_estimate(dims, triangles: int, resolution: int) -> Estimate:
    """`dims`: the grid's voxels (nx, ny, nz); `resolution` the --resolution it is named by."""
    voxels = dims[0] * dims[1] * dims[2]
    return Estimate("sdf", "--resolution", resolution,
                    {"baseline": BASELINE + MESH_LIBRARIES, "mesh and BVH": triangles * SDF_TRIANGLE,
                     "volume": voxels * SDF_VOXEL})


def sparse_band_blocks(dims, half_width: float, stride: int, area_voxels: float | None = None) -> float:
    """The blocks a sparse bake's band is expected to hold: a shell of 2 (band + SPARSE_BAND_DEPTH)
    voxels around a surface of `area_voxels` (the mesh's area over the voxel size squared; None:
    the grid box's surface, an upper guess for a mesh not read), at most every block."""
    nx, ny, nz = dims
    blocks = math.prod(-(-int(n) // stride) for n in dims)
    if area_voxels is None:
        area_voxels = 2.0 * (nx * ny + ny * nz + nx * nz)
    return min(blocks, area_voxels * 2.0 * (half_width + SPARSE_BAND_DEPTH) / stride ** 3)


def sparse_estimate(dims, triangles: int, resolution: int, half_width: float, stride: int,
                    area_voxels: float | None = None) -> Estimate:
    """A sparse SDF bake (envbake.sparse.bake_band) on a grid of `dims`: memory for the band, not the
    grid. Writers add their own parts."""
    blocks = math.prod(-(-int(n) // stride) for n in dims)
    band = sparse_band_blocks(dims, half_width, stride, area_voxels)
    return Estimate("sdf", "--resolution", resolution,
                    {"baseline": BASELINE + MESH_LIBRARIES, "mesh and BVH": triangles * SDF_TRIANGLE,
                     "block signs": blocks * SPARSE_BLOCK, "band blocks": band * SPARSE_BAND_BLOCK[stride],
                     "bricks in flight": SPARSE_CHUNK[stride] * min(1.0, band * SPARSE_BLOCK_BRICKS[stride]
                                                                     / SPARSE_CHUNK_BRICKS)})


def mesh_triangles(path) -> int:
    """A cheap count of a mesh file's triangles for estimates: an OBJ's face lines (each n-gon
    counted once), else the file size over 50 bytes (binary STL and PLY hold 50 and 13+ per triangle)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".obj":
            with path.open("rb") as f:
                return sum(chunk.count(b"\nf ") for chunk in iter(lambda: f.read(1 << 22), b"")) + 1
        return path.stat().st_size // 50 + 1
    except OSError:
        return 0


# -- what is available ----------------------------------------------------------------------------

def parse_size(text, name: str = "--max-memory") -> int:
    """Bytes of a size such as 8G, 512M, 1.5GiB, 300000K or a plain byte count; OptionError if not."""
    s = str(text).strip().upper().removesuffix("B").removesuffix("I")
    scale = {"K": KiB, "M": MiB, "G": GiB, "T": 1 << 40}.get(s[-1:], 1)
    number = s[:-1] if scale != 1 else s
    try:
        value = float(number)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise OptionError(f"{name} must be a size such as 8G or 512M, not '{text}'")
    return int(value * scale)


def budget(max_memory: int | None = None) -> tuple[int, str]:
    """(bytes a bake may use, how that was decided): --max-memory, else ENVBAKE_MAX_MEMORY, else available()."""
    if max_memory is not None:
        return max_memory, "allowed by --max-memory"
    env = os.environ.get(MAX_MEMORY_ENV)
    if env:
        return parse_size(env, MAX_MEMORY_ENV), f"allowed by {MAX_MEMORY_ENV}"
    return available(), "available"


def available() -> int:
    """Memory this process may grow to: the least of MemAvailable plus what it holds already, a
    cgroup's limit less the group's other use, and RLIMIT_AS less the address space it reserves
    beyond its resident pages."""
    held = _status_kib("VmRSS") * KiB
    limits = []
    meminfo = _read_kib("/proc/meminfo", "MemAvailable")
    if meminfo is not None:
        limits.append(meminfo * KiB + held)
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit, usage = _read_int(limit_file), _read_int(usage_file)
        if limit is not None and usage is not None and limit < 1 << 60:
            limits.append(limit - usage + held)
            break
    address = resource.getrlimit(resource.RLIMIT_AS)[0]
    if address != resource.RLIM_INFINITY:
        limits.append(address - ADDRESS_SLACK)
    return max(0, min(limits)) if limits else 1 << 62


def _read_int(path) -> int | None:
    try:
        return int(Path(path).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _read_kib(path, key) -> int | None:
    try:
        for line in Path(path).read_text().splitlines():
            name, _, value = line.partition(":")
            if name == key:
                return int(value.split()[0])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _status_kib(key) -> int:
    return _read_kib("/proc/self/status", key) or 0


# -- the check ------------------------------------------------------------------------------------

def check(estimate: Estimate, name, max_memory: int | None, fits_at, smallest: int = 1,
          power_of_two: bool = False) -> None:
    """MemoryLimitError naming `name`, the need, what is available and the largest size that fits,
    when `estimate` exceeds the budget. `fits_at(value)`: the estimate at a smaller value of the
    option, `smallest` its least valid value; `power_of_two`: the option takes only those."""
    allowed, how = budget(max_memory)
    need = estimate.total
    if need <= allowed:
        return
    fit = largest_fit(estimate.value, allowed, fits_at, smallest, power_of_two)
    advice = f"{estimate.option} {fit} fits" if fit else f"not even {estimate.option} {smallest} fits"
    raise MemoryLimitError(f"{name}: {estimate.stage} at {estimate.option} {estimate.value} needs {size_text(need)}, "
                           f"{size_text(allowed)} {how}: {advice}")


def largest_fit(value: int, allowed: int, fits_at, smallest: int, power_of_two: bool) -> int | None:
    """The largest value from `smallest` to below `value` whose estimate fits (halving for a
    power-of-two option, else a bisection: estimates grow with the value); None if none does."""
    def fits(v):
        return fits_at(v).total <= allowed

    if power_of_two:
        v = value // 2
        while v >= smallest and not fits(v):
            v //= 2
        return v if v >= smallest else None
    if value <= smallest or not fits(smallest):
        return None
    lo, hi = smallest, value  # lo fits, hi does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def size_text(n: float) -> str:
    return f"{n / GiB:.1f} GiB" if n >= GiB else f"{n / MiB:.0f} MiB"


# -- what the stages' checks read ------------------------------------------------------------------
# envbake.stages checks each bake against this model before it starts (stages.check_memory).

def header_of(source) -> ImageHeader | None:
    """The header an HDRI stage's estimate reads: from the file, or from an Environment already read
    (whose pixels are held as float)."""
    if isinstance(source, (str, os.PathLike)):
        return read_header(source)
    cube = source.layout == "cube"
    return ImageHeader(source.width, source.height, "float", cube, 0)


@dataclass(frozen=True)
class MeshBound:
    """A mesh not yet read, for an estimate before its bake: its triangle count, and a grid of
    --resolution³ voxels (a cubic mesh's), or --max-voxels with --voxel-size."""
    triangles: int

    def dims(self, options) -> tuple[int, int, int]:
        n = options.resolution
        return (n, n, n) if options.voxel_size is None else (options.max_voxels, 1, 1)


def source_name(source) -> str:
    return str(source) if isinstance(source, (str, os.PathLike)) else source.path
