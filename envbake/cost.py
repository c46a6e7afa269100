"""cost: each bake's seconds, estimated before any work from what the memory model reads.

    seconds = cost.estimate(cost.prefilter_terms(header, options, "ktx2"), "prefilter")

`envbake build` starts the longest estimated bakes first (docs/build.md). An estimate is a sum of
named amounts of work, each times seconds per unit: a fixed cost per bake, source pixels, cube
texels, lobe terms, voxels, triangles. The amounts come from the facts envbake.memory reads
without baking: an image's header (memory.read_header), the options, a mesh file's triangle
count and, for an OBJ, its bounds (mesh_scan: a grid's voxels follow the mesh's shape).

The coefficients below were fitted on this project's 2-core AMD EPYC VM, one PoCL thread per
bake (as each of `-j 2`'s workers runs), kernels compiled, by `bench/calibrate_cost.py`: CPU
seconds of bakes of each kind at a few sizes, a least-squares fit of the relative error.
docs/build.md has the table of what was measured and the estimate's error per kind. They set
the order bakes start in, so only their ratios matter; on another machine every bake scales by
about the same factor. When a stage's work changes, run the script again and paste its output.

Importing this module loads no numpy; the prefilter's lobe terms come from its own planner
(envbake.prefilter_plan, numpy-free too).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from .options import BLOCK_FORMATS

# -- the model's constants (fitted by bench/calibrate_cost.py; docs/build.md) ---------------------
# Seconds per unit of each named amount of work, per kind.
SECONDS = {
    "cubemap": {"bake": 0.0143, "source pixels": 5.11e-08, "cube texels": 2.36e-08},
    "prefilter": {"bake": 0.0190, "source pixels": 4.79e-08, "cube texels": 7.32e-08, "lobe terms": 1.80e-09,
                  "window terms": 5.14e-09, "fis terms": 0.0},  # FIS: its levels' sun terms carry it
    "lut": {"bake": 0.0101, "texels": 2.80e-07, "evaluations": 5.39e-09},
    "sdf": {"bake": 0.0519, "triangles": 8.15e-06, "voxels": 1.02e-07, "shell voxels": 1.47e-06},
}
# Block encoders (bc6h, astc-hdr-*), seconds per texel encoded, by format and quality; the plain
# formats' encoding is part of "cube texels".
ENCODE = {
    "bc6h fast": 1.18e-07, "bc6h normal": 3.61e-07, "bc6h best": 1.58e-06,
    "astc-hdr-4x4 fast": 8.88e-07, "astc-hdr-4x4 normal": 2.17e-06, "astc-hdr-4x4 best": 3.67e-06,
    "astc-hdr-6x6 fast": 1.27e-06, "astc-hdr-6x6 normal": 2.19e-06, "astc-hdr-6x6 best": 2.94e-06,
}
ZSTD = 8.4e-09        # seconds per byte supercompressed (KTX2 zstd, level 3)
SUN_TEXELS = 1024     # the sun list's length a prefilter assumes (prefilter_plan.MAX_SUN_TEXELS:
                      # the image's own is known only once decoded; 118-4096 on the test HDRIs)


def estimate(terms: dict[str, float], kind: str) -> float:
    """Seconds of a bake whose work is `terms` ({name: amount}); names the kind's table lacks are
    encodings (ENCODE) or zstd."""
    table = SECONDS[kind]
    total = 0.0
    for name, amount in terms.items():
        if name in table:
            total += table[name] * amount
        elif name == "zstd bytes":
            total += ZSTD * amount
        else:
            total += ENCODE.get(name, _slowest_encode()) * amount
    return total


def _slowest_encode() -> float:
    return max(ENCODE.values(), default=0.0)


# -- work amounts ---------------------------------------------------------------------------------

def _encode_terms(fmt: str, quality: str, texels: float, bytes_per_texel: float, zstd) -> dict[str, float]:
    terms = {f"{fmt} {quality}": texels} if fmt in BLOCK_FORMATS else {}
    if zstd is not None:
        terms["zstd bytes"] = texels * bytes_per_texel
    return terms


def _chain(n: int, mips: bool = True) -> float:
    """Texels of a cube of n² faces, with its mip chain (4/3 of level 0) or without."""
    return 6 * n * n * (4 / 3 if mips else 1)


def cubemap_terms(header, options, container: str | None) -> dict[str, float]:
    """A cubemap bake: the source decoded and sampled, the cube chain baked and written."""
    from .memory import _default_face

    n = options.face_size or _default_face(header, options.layout)
    mips = options.mips if options.preset is None else True
    texels = _chain(n, mips)
    terms = {"bake": 1.0, "source pixels": header.width * header.height, "cube texels": texels}
    if options.preset is None:
        terms.update(_encode_terms(options.format, options.quality, texels, 8, options.zstd))
    return terms


def prefilter_terms(header, options, container: str | None) -> dict[str, float]:
    """A prefilter bake: the source cube chain, the specular levels' lobe terms (its planner's own
    count, per level the method it picks, plus the sun list's), irradiance and SH9, the files."""
    from . import prefilter_plan
    from .options import check_prefilter
    from .presets import PRESETS

    n = options.face_size
    if options.preset is not None:
        preset = PRESETS[options.preset]
        roughness, fmt = preset.roughness(n), preset.format
    else:
        levels = check_prefilter(options)
        roughness, fmt = [prefilter_plan.roughness_of(k, levels) for k in range(levels)], options.format
    chain = _chain(n) * (2 if options.skybox else 1)
    terms = {"bake": 1.0, "source pixels": header.width * header.height, "cube texels": chain,
             **prefilter_plan.lobe_terms(n, roughness, options.samples, options.method, options.ndf, SUN_TEXELS)}
    specular = sum(6 * (n >> k) ** 2 for k in range(len(roughness)))
    terms.update(_encode_terms(fmt, options.quality, specular + (_chain(n) if options.skybox else 0), 8,
                               None if options.preset is not None else options.zstd))
    return terms


def lut_terms(options) -> dict[str, float]:
    """A LUT bake: per texel, samples theta nodes per panel times the azimuth's nodes (lut.py)."""
    texels = options.size ** 2
    return {"bake": 1.0, "texels": texels,
            "evaluations": texels * options.samples * max(2, options.samples // 2)}


def sdf_terms(dims, triangles: int) -> dict[str, float]:
    """An SDF bake: the mesh read and its BVH (triangles), every voxel's encoding and the tiles'
    passes (voxels), and the exact distances and winding numbers near the surface, which the
    grid's shell stands for (its box's faces in voxels: the surface's own area is known only
    once the mesh is read)."""
    nx, ny, nz = dims
    return {"bake": 1.0, "triangles": triangles, "voxels": nx * ny * nz,
            "shell voxels": 2 * (nx * ny + ny * nz + nx * nz)}


# -- a mesh not yet read ---------------------------------------------------------------------------

@dataclass(frozen=True)
class MeshScan:
    """A mesh file's triangles and, where cheap to find (an OBJ's vertex lines), its extent; the
    grid it is baked on (sdf.make_grid's dims) from those, else --resolution³ as memory.MeshBound."""
    triangles: int
    extent: tuple[float, float, float] | None

    def dims(self, options) -> tuple[int, int, int]:
        p = options.padding
        if self.extent is None or max(self.extent) <= 0:
            if options.voxel_size is not None:
                return (options.max_voxels, 1, 1)
            n = options.resolution
            return (n, n, n)
        h = options.voxel_size or max(self.extent) / (options.resolution - 2 * p)
        dims = tuple(max(1, math.ceil(e / h - 1e-9)) + 2 * p for e in self.extent)
        return dims  # type: ignore[return-value]


_VERTEX = re.compile(rb"^v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.M)


def mesh_scan(path) -> MeshScan:
    """The triangles (memory.mesh_triangles) and an OBJ's extent from its vertex lines (about 2 µs
    a vertex); other formats' extents are not read (the grid is then taken as a cube's)."""
    from .memory import mesh_triangles

    path = Path(path)
    triangles = mesh_triangles(path)
    if path.suffix.lower() != ".obj":
        return MeshScan(triangles, None)
    try:
        columns = list(zip(*_VERTEX.findall(path.read_bytes())))
        extent = tuple(max(map(float, c)) - min(map(float, c)) for c in columns)
    except (OSError, ValueError):
        return MeshScan(triangles, None)
    return MeshScan(triangles, extent if len(extent) == 3 and all(map(math.isfinite, extent)) else None)
