"""cubemap: equirect (or cross/strip) HDRI → cube map with an energy-preserving mip chain.

    import envbake
    result = envbake.cubemap("sky.exr", "sky_cube.ktx2", envbake.CubemapOptions(face_size=512))

Each texel of level 0 is the solid-angle weighted mean of the bilinear source over its footprint:
k × k lookups, with k chosen from the ratio of texel size to source pixel size, or on the side
faces of an equirect source a closed-form integral over the footprint (kernels/cubemap.cl); each further
level is the solid-angle weighted mean of its 2 × 2 children, down to 1 × 1. An uncompressed KTX2
output takes level 0 a face at a time as the device finishes it (fileio.StreamedFile), so its
writing to disk overlaps the bake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import containers, formats, ktx2, memory, runtime
from .errors import OptionError
from .fileio import StreamedFile, atomic_path, refuse_inputs
from .formats import FORMATS
from .hdri import Environment, read_hdri
from .imageio import write_hdr
from .options import CUBEMAP_DEFAULTS, CubemapOptions, check_cubemap as check_options
from .texture import Texture

Progress = Callable[[int, int], None]  # (done, total) in work units


# Lookups per source pixel across a texel's footprint, for footprints of up to DENSITY_FOOTPRINT
# source pixels: measured 99th percentile 0.9 % on forest.exr at 256² from 1024 × 512 (2.0: 2.7 %,
# over the 2 % bar). Larger footprints need fewer per pixel (the error lives at the footprint's
# edge, a shrinking share of it): density × sqrt(DENSITY_FOOTPRINT / footprint); forest at 256²
# from 2048 × 1024 (pixel-doubled): 99th percentile 0.79 % with 7 × 7 lookups, 0.36 % with 4 × 25.
SUPERSAMPLE_DENSITY = 3.5
DENSITY_FOOTPRINT = 1.3
MAX_SUPERSAMPLE = 8  # lookups per texel side; beyond this, bake at twice the size and filter down
# From this face size on, equirect sources take the float8 kernel (eight texels per work-item, with
# the side faces' closed-form strips); below it a texel spans over 1.8 degrees, and the scalar kernel
# sends footprints too big for its tile to exact lookups.
LANES_MIN_FACE = 64


@dataclass
class CubemapResult:
    path: Path
    texture: Texture
    source: Environment  # read by cubemap(): its pixels are dropped once baked
    manifest: dict = field(default_factory=dict)


def cubemap(source, output, options: CubemapOptions = CUBEMAP_DEFAULTS,
            progress: Progress | None = None) -> CubemapResult:
    """Read `source`, bake its cube map and write it to `output` (plus `output`.json)."""
    check_options(options)
    if options.preset is not None:
        return _cubemap_preset(source, output, options, progress)
    container = containers.container_for(output, options.container)
    refuse_inputs([output, containers.sidecar_path(output)],
                  [source.path if isinstance(source, Environment) else source])
    memory.check_cubemap(source, options, container)  # before any work: refuse what cannot fit
    runtime.open_early(options.device, ("hdri.cl", "cubemap.cl", "formats.cl"))
    env = source if isinstance(source, Environment) else read_hdri(
        source, options.layout, inf_value=inf_value_for(options.format), device=options.device)
    n = options.face_size or env.face_size_hint
    # KTX2 and DDS store half texels as they are: level 0 can come from the kernel as half
    half = options.format == "rgba16f" and container != "exr"
    bake_options = dict(mips=options.mips, rotate=options.rotate, device=options.device, progress=progress,
                        half=half)
    if not (container == "ktx2" and options.zstd is None and half):
        levels = bake(env, n, **bake_options)
        _drop_pixels(env, source)
        return write(env, levels, output, options)
    # An uncompressed KTX2 file takes level 0's faces as the device finishes them, each on its way
    # to the disk while the next bakes (0.06 s of a 1 s bake at 1024², where the sync would follow
    # it), then level 1's, also made by the kernel.
    count = int(math.log2(n)) + 1 if options.mips else 1
    shapes = Texture("cube", [np.broadcast_to(np.float16(0), (6, n >> i, n >> i, 4)) for i in range(count)],
                     options.format)
    offsets = ktx2.level_offsets(shapes)
    with StreamedFile(output, size=ktx2.file_size(shapes)) as file:  # a disk without room: refused now
        def put_face(level: int, face: int, texels: np.ndarray):
            data = formats.encode(options.format, texels)
            file.put(offsets[level] + face * data.nbytes, data)

        def alloc(shape, dtype) -> np.ndarray:
            # level 0 laid out in memory as in the file, so that its faces go to the disk directly
            return file.buffer(shape, dtype, offsets[0])

        levels = bake(env, n, on_face=put_face, alloc=alloc, **bake_options)
        _drop_pixels(env, source)
        return write(env, levels, output, options, file=file)


def preset_outputs(source_path: Path, output, preset) -> dict[str, Path]:
    """The files a cubemap preset writes, by face: into the folder `output` (default
    <stem>_cubemap), named as the engine's docs name them (three: px.hdr ... nz.hdr)."""
    folder = Path(output) if output is not None else Path(f"{source_path.stem}_cubemap")
    if folder.exists() and not folder.is_dir():
        raise OptionError(f"{folder}: is a file; --preset {preset.name} writes a folder")
    if not folder.is_dir() and folder.suffix:
        raise OptionError(f"{folder}: '{folder.suffix}' names a file; --preset {preset.name} writes a folder "
                          f"of six .{preset.container} faces ({', '.join(preset.files('').values())}): name a folder")
    return {face: folder / name for face, name in preset.files(source_path.stem).items()}


def _cubemap_preset(source, output, options: CubemapOptions, progress: Progress | None) -> CubemapResult:
    """An engine's own cube files (envbake.presets.CUBEMAP_PRESETS): level 0 turned into the engine's
    frame, one Radiance file per face. The six are renamed into place only once all are written, so
    a failure leaves the folder as it was."""
    from contextlib import ExitStack

    from .presets import CUBEMAP_PRESETS, reframe

    preset = CUBEMAP_PRESETS[options.preset]
    source_path = Path(source.path if isinstance(source, Environment) else source)
    paths = preset_outputs(source_path, output, preset)
    refuse_inputs(list(paths.values()), [source_path])
    memory.check_cubemap(source, options, preset.container)
    runtime.open_early(options.device, ("hdri.cl", "cubemap.cl", "formats.cl"))
    env = source if isinstance(source, Environment) else read_hdri(
        source, options.layout, inf_value=inf_value_for("rgba32f"), device=options.device)
    n = options.face_size or env.face_size_hint
    levels = bake(env, n, mips=preset.level_count(n) > 1, rotate=options.rotate, device=options.device,
                  progress=progress)
    _drop_pixels(env, source)
    faces = reframe(levels[0], preset.matrix())
    with ExitStack() as renames:
        for (face, path), texels in zip(paths.items(), faces):
            write_hdr(path, renames.enter_context(atomic_path(path)), texels[..., :3])
    manifest = {"kind": "cubemap", "preset": preset.name, "source": source_record(env), "face_size": n,
                "format": preset.format, "files": {face: str(path) for face, path in paths.items()},
                "rotate_degrees": options.rotate, "loads_with": preset.loads_with}
    folder = next(iter(paths.values())).parent
    return CubemapResult(folder, Texture("cube", [faces], "rgba32f"), env, manifest)


def _drop_pixels(env: Environment, source) -> None:
    if env is not source:  # read here: its pixels go back to the system before the file's pages are filled
        env.equirect = env.faces = None


def write(env: Environment, levels: list[np.ndarray], output, options: CubemapOptions = CUBEMAP_DEFAULTS,
          file: StreamedFile | None = None) -> CubemapResult:
    """Write baked cube `levels` of `env` to `output` (plus `output`.json); what cubemap() does
    after baking, for stages that already hold the chain (prefilter's skybox). `file`: the KTX2
    output already holding level 0 (see containers.write)."""
    texture = Texture("cube", [to_format_channels(lv, options.format) for lv in levels], options.format)
    path = Path(output)
    manifest = {
        "kind": "cubemap",
        "source": source_record(env),
        "face_size": int(levels[0].shape[1]),
        "format": options.format,
        "levels": [{"level": i, "size": int(lv.shape[1])} for i, lv in enumerate(levels)],
        "rotate_degrees": options.rotate,
    }
    containers.write(path, texture, container=options.container, zstd=options.zstd, manifest=manifest, file=file)
    return CubemapResult(path, texture, env, manifest)


def bake(env: Environment, face_size: int, mips: bool = True, rotate: float = 0.0,
         device: str | None = None, progress: Progress | None = None, half: bool = False,
         on_face: Callable[[int, int, np.ndarray], None] | None = None,
         alloc: Callable[[tuple, type], np.ndarray] | None = None) -> list[np.ndarray]:
    """Cube levels (6, n, n, 4) float32 of `env`: level 0 of size `face_size`, then the mip chain.
    With `half`, level 0 comes back as float16, as a half format stores it (NaN -> 0, clamped to
    +-65504); the mips are still made from its float32 texels. `on_face(level, face, texels)` is
    called with each face of level 0 as soon as the device has it, in order, to write it out while
    the rest bakes; with `half`, also with the faces of level 1 in half where the kernel makes them
    (levels[1] is still float32). `alloc(shape, dtype)` gives the C-contiguous array the kernel
    makes level 0 in (default: np.empty)."""
    rt = runtime.get(device)
    c, s = math.cos(math.radians(rotate)), math.sin(math.radians(rotate))
    # Bake level 0 at a size where k stays small, then filter down to the size asked for.
    k, n = _supersampling(env, face_size)
    count = int(math.log2(face_size)) + 1 if mips else 1
    total = count + int(math.log2(n // face_size))
    done = 0
    # Levels are host arrays the kernels write in place (no copies on a CPU device); `held` keeps
    # every array a queued kernel may still touch alive until the last read-back.
    # m = 0 tells the kernel the source is the equirect image; else it is a cube of face size m.
    image = np.ascontiguousarray(env.equirect if env.equirect is not None else env.faces)
    h, w = image.shape[:2] if env.equirect is not None else (0, 0)
    m = 0 if env.equirect is not None else image.shape[1]
    levels, held = [], [image]
    if m == 0 and n >= LANES_MIN_FACE:
        # eight texels of a row per work-item, in float8 lanes, two rows at a time with their level 1
        top = n == face_size
        shape1 = (6, n // 2, n // 2, 4)
        level = (alloc if top and alloc else np.empty)((6, n, n, 4), np.float16 if half and top else np.float32)
        level1 = np.empty(shape1 if count > 1 or not top else (4,), np.float32)
        # a half file's level 1 comes from the kernel too (no pass to convert it at the end)
        level1_half = np.empty(shape1 if top and on_face and half and count > 1 else (4,), np.float16)
        out, out1, src = rt.wrap(level, writable=True), rt.wrap(level1, writable=True), rt.wrap(image)
        out1_half = rt.wrap(level1_half, writable=True)
        held += [level, level1, level1_half]
        mip1 = (1 if level1.ndim == 4 else 0) | (2 if level1_half.ndim == 4 else 0)
        reads = []
        for face in range(6):  # a launch a face, each read back before the next bakes
            rt.run("resample_equirect8", (n // 8, n // 2, 1), src, np.int32(w), np.int32(h), np.int32(n),
                   np.int32(k), np.float32(c), np.float32(s), out, np.int32(level.dtype == np.float16), out1,
                   out1_half, np.int32(mip1), np.int32(face), local_size=(min(8, n // 8), 8, 1))
            if top and on_face:
                reads.append(rt.read(out, level[face], offset=face * level[face].nbytes))
        try:
            for face, read in enumerate(reads):
                read.wait()
                on_face(0, face, level[face])
            if mip1 & 2:
                rt.to_host(out1_half, out=level1_half)
                for face in range(6):
                    on_face(1, face, level1_half[face])
        except BaseException:
            rt.finish()  # the faces still queued write into `held`: let them land before it goes
            raise
        if top:
            levels.append(rt.to_host(out, out=level))
            on_face = None  # told
        done += 1
        if progress:
            progress(done, total)
        if len(levels) == count:
            return levels
        level, out, n = level1, out1, n // 2
    else:
        level = np.empty((6, n, n, 4), np.float32)
        out = rt.wrap(level, writable=True)
        held.append(level)
        rt.run("resample_to_cube", (n, n, 6), rt.wrap(image), np.int32(w), np.int32(h), np.int32(m),
               np.int32(n), np.int32(k), np.float32(c), np.float32(s), out, local_size=runtime.face_tile(n))
    while True:
        if n <= face_size:
            levels.append(rt.to_host(out, out=level))
            if on_face and len(levels) == 1:
                for face in range(6):
                    on_face(0, face, levels[0][face])
        done += 1
        if progress:
            progress(done, total)
        if len(levels) == count:
            return levels
        level = np.empty((6, n // 2, n // 2, 4), np.float32)
        next_out = rt.wrap(level, writable=True)
        held.append(level)
        rt.run("cube_downsample", (n // 2, n // 2, 1), out, np.int32(n), next_out,
               local_size=runtime.face_tile(n // 2))
        out, n = next_out, n // 2


def _supersampling(env: Environment, face_size: int) -> tuple[int, int]:
    """(k, n): sub-samples per texel side at the face centre, and the size to bake level 0 at.

    A texel of an n-face spans about 2/n radians at the face centre; source pixels span 2π/W
    (equirect) or 2/m (cube). k puts about SUPERSAMPLE_DENSITY lookups per source pixel across a
    texel of up to DENSITY_FOOTPRINT pixels, fewer per pixel across larger texels.
    """
    pixel = 2 * math.pi / env.width if env.equirect is not None else 2.0 / env.faces.shape[1]
    n = face_size
    while True:
        footprint = (2.0 / n) / pixel  # source pixels across a texel at the face centre
        density = SUPERSAMPLE_DENSITY * min(1.0, math.sqrt(DENSITY_FOOTPRINT / footprint))
        k = max(2, math.ceil(density * footprint - 1e-9))
        if k <= MAX_SUPERSAMPLE:
            return k, n
        n *= 2


def to_format_channels(rgba: np.ndarray, fmt: str) -> np.ndarray:
    """RGBA float texels → the channels `fmt` stores (RGB for the packed formats)."""
    return np.ascontiguousarray(rgba[..., :FORMATS[fmt].channels])


def source_record(env: Environment) -> dict:
    return {"path": env.path, "sha256": env.sha256, "width": env.width, "height": env.height,
            "layout": env.layout}


def inf_value_for(fmt: str) -> float:
    """What a +Inf source texel becomes: the format's largest finite value, capped for float32
    so that filter sums stay finite."""
    return min(FORMATS[fmt].max_value, 1e30)
