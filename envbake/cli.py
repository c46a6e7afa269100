"""cli: the `envbake` command — maps flags onto the library's option dataclasses, nothing more.

Exit codes: 0 success, 1 bad input or runtime failure (one line on stderr; a file system error
too: the path and the system's reason), 2 usage error, 130 / 143 stopped by SIGINT / SIGTERM.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

# Before numpy loads: the command does no BLAS work, and OpenBLAS's worker threads spin on a core
# after start-up, the core the EXR decode and the device set-up want.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from . import __version__
from .errors import EnvbakeError, OptionError
from .options import COLOR_FORMATS, QUALITIES
from .stages import STAGES

log = logging.getLogger("envbake")


class _StderrHandler(logging.Handler):
    def emit(self, record):
        click.echo(f"envbake: {record.levelname.lower()}: {record.getMessage()}", err=True)


@contextmanager
def _progress(quiet: bool, desc: str, unit: str = "step"):
    """A progress callback: a tqdm bar on a terminal, silence with --quiet or when piped."""
    if quiet or not sys.stderr.isatty():
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=1, desc=desc, unit=unit, leave=False)

    def update(done: int, total: int):
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        yield update
    finally:
        bar.close()


def _run(fn):
    """Call fn(); EnvbakeError → one line on stderr and exit 1 (OptionError: exit 2, a usage error).
    A failure (or an interrupt) takes back the outputs fn() had written and the folders it made."""
    from .fileio import undo_on_failure

    try:
        with undo_on_failure():
            return fn()
    except EnvbakeError as exc:
        click.echo(f"envbake: error: {exc}", err=True)
        sys.exit(2 if isinstance(exc, OptionError) else 1)


quiet_option = click.option("-q", "--quiet", is_flag=True, help="No progress bar or warnings.")
device_option = click.option("--device", envvar="ENVBAKE_DEVICE", default=None,
                             help="OpenCL device: cpu, gpu, P:D or a name substring (env ENVBAKE_DEVICE).")
container_option = click.option("--container", type=click.Choice(["ktx2", "dds", "exr"]), default=None,
                                help="Container; default: from the output's extension.")
def _max_memory(ctx, param, value):
    """--max-memory SIZE (8G, 512M) in bytes; a bad size is a usage error (one line, exit 2)."""
    from .memory import parse_size

    try:
        return None if value is None else parse_size(value)
    except OptionError as exc:
        click.echo(f"envbake: error: {exc}", err=True)
        sys.exit(2)


max_memory_option = click.option("--max-memory", callback=_max_memory, default=None, metavar="SIZE",
                                 help="Refuse a bake whose estimated peak memory exceeds SIZE (8G, 512M; env "
                                 "ENVBAKE_MAX_MEMORY; default: the memory available).")
zstd_option = click.option("--zstd", "zstd", type=click.IntRange(1, 22), default=None,
                           help="KTX2 Zstandard supercompression level.")
quality_option = click.option("--quality", type=click.Choice(QUALITIES), default="normal", show_default=True,
                              help="Block encoder effort for --format bc6h / astc-hdr-4x4 / astc-hdr-6x6.")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="envbake")
@click.pass_context
def main(ctx):
    """Bake image-based lighting and signed distance fields for real-time renderers."""
    if not log.handlers:
        log.addHandler(_StderrHandler())
    log.setLevel(logging.INFO)


def _default_output(stem: str, container: str | None) -> Path:
    """`stem` + the container's extension (KTX2 unless --container says otherwise)."""
    return Path(f"{stem}.{container or 'ktx2'}")


def _quiet(quiet: bool):
    log.setLevel(logging.ERROR if quiet else logging.INFO)


@main.command()
@click.argument("source", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Output file (default: <stem>_cubemap.ktx2); with --preset three a folder (default: "
              "<stem>_cubemap), with --preset three-bc6h a .dds file (default: <stem>_cubemap.dds).")
@click.option("--size", "face_size", type=int, default=None, help="Face size N (power of two; default width/4).")
@click.option("--format", "fmt", type=click.Choice(COLOR_FORMATS), default="rgba16f", show_default=True)
@quality_option
@click.option("--no-mips", is_flag=True, help="Level 0 only.")
@click.option("--rotate", type=float, default=0.0, help="Turn the environment about +Y by DEG degrees.")
@click.option("--layout", type=click.Choice(["equirect", "hcross", "vcross", "hstrip", "vstrip", "cube"]),
              default=None, help="Source layout (cube: OpenEXR's N x 6N cube map); default: an EXR's envmap "
              "attribute, else the aspect ratio.")
@click.option("--preset", type=click.Choice(list(STAGES["cubemap"].presets)), default=None,
              help="Write an engine's own cube files instead. three: -o DIR (default <stem>_cubemap), six "
              "Radiance faces DIR/px.hdr, nx.hdr, py.hdr, ny.hdr, pz.hdr, nz.hdr (level 0; three's loader takes "
              "no mips) in three's cube frame, so scene.background and scene.environment show the HDRI "
              "unmirrored; load with new HDRCubeTextureLoader().setPath('DIR/').loadAsync(['px.hdr', 'nx.hdr', "
              "'py.hdr', 'ny.hdr', 'pz.hdr', 'nz.hdr']). three-bc6h: -o NAME.dds, one BC6H DDS cube with its mips "
              "down to 1² in the same frame (needs EXT_texture_compression_bptc; --quality applies); load with "
              "dds = await new DDSLoader().loadAsync('NAME.dds'), then scene.background = new "
              "THREE.CompressedCubeTexture(dds.image, dds.format).")
@container_option
@zstd_option
@max_memory_option
@device_option
@quiet_option
def cubemap(source, output, face_size, fmt, quality, no_mips, rotate, layout, preset, container, zstd, max_memory, device,
            quiet):
    """Equirect (or cross/strip) HDRI → cube map with a mip chain, or with --preset an engine's own files."""
    from .hdri import read_early

    if preset is not None:  # the preset decides these: a value given too would be ignored silently
        _refuse_preset_decides("cubemap", preset)
    elif output is not None and output.is_dir():
        click.echo(f"envbake: error: {output}: is a folder; cubemap writes a file (or a folder with --preset)",
                   err=True)
        sys.exit(2)
    read_early(source)  # first: the decode overlaps the imports below
    from .cubemap import CubemapOptions, cubemap as bake_cubemap

    _quiet(quiet)
    if preset is None:
        output = output or _default_output(f"{source.stem}_cubemap", container)
    options = CubemapOptions(face_size=face_size, format=fmt, quality=quality, mips=not no_mips, rotate=rotate, layout=layout,
                             container=container, zstd=zstd, device=device, preset=preset, max_memory=max_memory)
    with _progress(quiet, "cubemap") as progress:
        result = _run(lambda: bake_cubemap(source, output, options, progress))
    if not quiet and preset is not None:
        click.echo(f"{result.path}: {preset}, {', '.join(Path(p).name for p in result.manifest['files'].values())}, "
                   f"{result.texture.width}², {result.manifest['format']}")
    elif not quiet:
        click.echo(f"{result.path}: cube {result.texture.width}² × {len(result.texture.levels)} levels, {fmt}")


# options field -> (click parameter, flag) for the options a preset decides (envbake.stages)
_PRESET_FLAGS = {"format": ("fmt", "--format"), "mips": ("no_mips", "--no-mips"), "container": ("container", "--container"),
                 "zstd": ("zstd", "--zstd"), "levels": ("levels", "--levels"),
                 "irradiance": ("no_irradiance", "--no-irradiance"), "skybox": ("skybox", "--skybox")}


def _refuse_preset_decides(kind: str, preset: str) -> None:
    """Usage error if an option the preset decides was given too: it would be ignored silently. A
    --format among the block formats the engine also reads (Preset.block_formats) is the preset's
    choice to make, not a conflict."""
    ctx = click.get_current_context()
    engine = STAGES[kind].presets[preset]
    for field in STAGES[kind].preset_decides:
        name, flag = _PRESET_FLAGS[field]
        if ctx.get_parameter_source(name) == click.core.ParameterSource.DEFAULT:
            continue
        if field == "format" and ctx.params[name] in (engine.format, *engine.block_formats):
            continue
        if field == "format" and engine.block_formats:
            click.echo(f"envbake: error: --format is decided by --preset {preset}: {engine.format} (its default) "
                       f"or one of {', '.join(engine.block_formats)}, not {ctx.params[name]}", err=True)
        else:
            click.echo(f"envbake: error: {flag} is decided by --preset {preset}; leave it out", err=True)
        sys.exit(2)


@main.command()
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON document for machines.")
def info(file, as_json):
    """Describe a KTX2, KTX1, DDS or EXR file (type, size, format, levels, per-level statistics) or an
    OpenVDB file (grids, class, transform, background, active voxels, bounds, value range)."""
    from .info import describe_file, format_text

    report = _run(lambda: describe_file(file))
    click.echo(json.dumps(report, indent=2) if as_json else format_text(report))


@main.command()
def devices():
    """List every OpenCL platform and device; * marks the default."""
    from . import runtime

    found = _run(runtime.list_devices)
    if not found:
        click.echo(f"envbake: error: {runtime.NO_PLATFORM_HELP}", err=True)
        sys.exit(1)
    default = _run(lambda: runtime.choose_device(None))[0]
    for info, _ in found:
        mark = "*" if info == default else " "
        click.echo(f"{mark} {info.platform_index}:{info.device_index}  {info.name}  [{info.type}]  "
                   f"{info.compute_units} compute units, {info.memory_bytes / 2**30:.1f} GiB, {info.version}  "
                   f"(platform: {info.platform})")


@main.command("sdf")
@click.argument("mesh", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Output file (default: <stem>_sdf.ktx2 / .dds / .raw; .vdb: an OpenVDB level set of the band).")
@click.option("--resolution", type=int, default=None, help="Voxels N along the longest padded axis [default: 64].")
@click.option("--voxel-size", type=float, default=None, help="Voxel edge H in mesh units (instead of --resolution).")
@click.option("--padding", type=int, default=2, show_default=True, help="Voxels of padding on every side.")
@click.option("--format", "fmt", type=click.Choice(["r16f", "r32f", "r8"]), default=None,
              help="Sample format [default: r16f; r32f for a .vdb, whose r16f is OpenVDB's half floats].")
@click.option("--sign", type=click.Choice(["winding", "parity", "none"]), default="winding", show_default=True)
@click.option("--container", "sdf_container", type=click.Choice(["ktx2", "dds", "raw", "vdb"]), default=None,
              help="Container; default: from the output's extension.")
@click.option("--max-voxels", type=int, default=512 ** 3, show_default=True, help="Refuse larger grids.")
@click.option("--sparse", is_flag=True,
              help="Write a brick volume: -o NAME.ktx2 is the brick atlas (r8 or r16f), NAME.mip<m>.ktx2 the "
              "indirection per mip (r32ui), NAME.ktx2.json every number a shader needs (with its GLSL).")
@click.option("--band", type=float, default=None, metavar="FLOAT",
              help="Sparse outputs: the narrow band's half-width in voxels [default: 3 for .vdb, OpenVDB's; 4 for "
              "brick volumes, UE5's].")
@click.option("--mips", type=int, default=3, show_default=True,
              help="Brick volumes: mip levels, each at twice the voxel size of the one before.")
@max_memory_option
@device_option
@quiet_option
def sdf_command(mesh, output, resolution, voxel_size, padding, fmt, sign, sdf_container, max_voxels, sparse, band,
                mips, max_memory, device, quiet):
    """Triangle mesh → 3D signed distance volume (negative inside)."""
    from .options import sdf_format_for
    from .sdf import SdfOptions, sdf as bake_sdf

    _quiet(quiet)
    if resolution is not None and voxel_size is not None:
        raise click.UsageError("give --resolution or --voxel-size, not both")
    output = output or _default_output(f"{mesh.stem}_sdf", sdf_container)
    fmt = fmt or sdf_format_for(output)
    options = SdfOptions(resolution=resolution if resolution is not None else 64, voxel_size=voxel_size,
                         padding=padding, format=fmt, sign=sign, container=sdf_container,
                         max_voxels=max_voxels, device=device, max_memory=max_memory, sparse=sparse, band=band,
                         mips=mips)
    with _progress(quiet, "sdf", unit="brick") as progress:
        result = _run(lambda: bake_sdf(mesh, output, options, progress))
    if not quiet and result.bricks is not None:
        counts = ", ".join(str(m.count) for m in result.bricks.mips)
        click.echo(f"{', '.join(str(p) for p in result.paths)}: bricks per mip {counts}, atlas "
                   f"{' x '.join(map(str, result.bricks.atlas.shape[::-1]))} {fmt}, band {result.bricks.band:g} voxels")
    elif not quiet and result.volume is None:  # .vdb
        m = result.manifest
        click.echo(f"{result.path}: level set '{m['grid_name']}', {m['active_voxels']:,} active voxels in "
                   f"{m['leaves']:,} leaves, band {m['band_voxels']:g} voxels of {result.grid.voxel_size:.6g}, {fmt}, "
                   f"sign {sign}, range [{m['min_value']:.6g}, {m['max_value']:.6g}]")
    elif not quiet:
        nx, ny, nz = result.grid.dims
        click.echo(f"{result.path}: {nx} x {ny} x {nz} voxels of {result.grid.voxel_size:.6g}, {fmt}, "
                   f"sign {sign}, range [{result.manifest['min_value']:.6g}, {result.manifest['max_value']:.6g}]")


@main.command()
@click.argument("source", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", "output_dir", type=click.Path(path_type=Path), default=None,
              help="Output folder (default: <stem>_ibl).")
@click.option("--ndf", type=click.Choice(["ggx", "beckmann"]), default="ggx", show_default=True)
@click.option("--size", "face_size", type=int, default=256, show_default=True,
              help="Face size N of the specular cube (power of two >= 8).")
@click.option("--levels", type=int, default=None, help="Specular levels L (default floor(log2 N)).")
@click.option("--method", type=click.Choice(["auto", "fis"]), default="auto", show_default=True,
              help="auto: exact / multi-scale sums (noise-free); fis: importance sampling (faster, noisier).")
@click.option("--samples", type=int, default=64, show_default=True,
              help="FIS samples per texel on the first filtered level, doubling per level (--method fis).")
@click.option("--format", "fmt", type=click.Choice(COLOR_FORMATS), default="rgba16f", show_default=True)
@quality_option
@click.option("--container", type=click.Choice(["ktx2", "dds", "exr"]), default="ktx2", show_default=True)
@click.option("--rotate", type=float, default=0.0, help="Turn the environment about +Y by DEG degrees.")
@click.option("--no-irradiance", is_flag=True, help="Skip the diffuse irradiance cube.")
@click.option("--skybox", is_flag=True, help="Also write the unfiltered cube map (skybox.<ext>).")
@click.option("--layout", type=click.Choice(["equirect", "hcross", "vcross", "hstrip", "vstrip", "cube"]),
              default=None, help="Source layout (cube: OpenEXR's N x 6N cube map); default: an EXR's envmap "
              "attribute, else the aspect ratio.")
@click.option("--preset", type=click.Choice(list(STAGES["prefilter"].presets)), default=None,
              help="Write an engine's own IBL files instead. filament: DIR/<stem>_ibl.ktx (KTX1 cube, "
              "R11F_G11F_B10F, levels down to 16² at cmgen's roughness, irradiance SH in its 'sh' key) and "
              "DIR/<stem>_skybox.ktx, as cmgen --format=ktx --deploy=DIR writes them (--format bc6h, "
              "astc-hdr-4x4 or astc-hdr-6x6: block-compressed KTX1, which Filament's reader maps; but Filament "
              "1.53.4's OpenGL/WebGL backend puts face +X's blocks on every face of a compressed cube, its web "
              "build refuses ASTC, and ASTC HDR needs a GPU with the HDR profile); load with "
              "engine.createIblFromKtx1(ibl) and engine.createSkyFromKtx1(sky). babylon: -o NAME.env "
              "(default <stem>.env), Babylon's .env (RGBD PNG faces, levels down to 1² at the roughness its "
              "shader reads, irradiance polynomial); load with CubeTexture.CreateFromPrefilteredData('NAME.env', "
              "scene). Both in the engine's cube frame, so it shows the HDRI unmirrored.")
@zstd_option
@max_memory_option
@device_option
@quiet_option
def prefilter(source, output_dir, ndf, face_size, levels, method, samples, fmt, quality, container, rotate, no_irradiance,
              skybox, layout, preset, zstd, max_memory, device, quiet):
    """HDRI → split-sum IBL: prefiltered specular cube, irradiance cube, SH9 (DIR/manifest.json), or
    with --preset an engine's own files."""
    from .hdri import read_early

    if preset is not None:  # the preset decides these: a value given too would be ignored silently
        _refuse_preset_decides("prefilter", preset)
    read_early(source)  # first: the decode overlaps the imports below
    from .prefilter import PrefilterOptions, prefilter as bake_prefilter

    _quiet(quiet)
    options = PrefilterOptions(ndf=ndf, face_size=face_size, levels=levels, method=method, samples=samples, format=fmt,
                               quality=quality, container=container, zstd=zstd, rotate=rotate, irradiance=not no_irradiance,
                               skybox=skybox, layout=layout, device=device, preset=preset,
                               max_memory=max_memory)
    with _progress(quiet, "prefilter") as progress:
        result = _run(lambda: bake_prefilter(source, output_dir, options, progress))
    if not quiet and preset is not None:
        click.echo(f"{', '.join(str(p) for p in result.paths.values())}: {preset}, specular {face_size}² × "
                   f"{len(result.manifest['roughness'])} levels ({ndf}), SH9")
    elif not quiet:
        spec = result.manifest["specular"]
        click.echo(f"{result.paths['manifest'].parent}: specular {spec['face_size']}² × {len(spec['levels'])} "
                   f"levels ({ndf}), {'irradiance 32², ' if 'irradiance' in result.paths else ''}SH9, {fmt}")


@main.command("build")
@click.argument("manifest", type=click.Path(dir_okay=False, path_type=Path), default="envbake.toml",
                required=False)
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None,
              help="Worker processes [default: 1 on a GPU, else the CPU cores].")
@click.option("--json", "as_json", is_flag=True, help="One JSON document for machines.")
@click.option("-n", "--dry-run", is_flag=True, help="List what would bake; write nothing.")
@click.option("--force", is_flag=True, help="Re-bake everything (ignore the state file and the cache).")
@click.option("-k", "--keep-going", is_flag=True, help="After a failure, finish the other bakes.")
@click.option("--cache", type=click.Path(file_okay=False, path_type=Path), envvar="ENVBAKE_BUILD_CACHE",
              default=None, help="Shared content-addressed cache folder (env ENVBAKE_BUILD_CACHE).")
@click.option("--max-memory", callback=_max_memory, default=None, metavar="SIZE",
              help="Run at once only bakes whose estimated peaks fit SIZE together (8G, 512M; env "
              "ENVBAKE_MAX_MEMORY; default: the memory available).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT|local:N",
              help="Bake on a Dask cluster: an existing scheduler (needs --cache, reached by every worker "
              "at the same path, as the manifest's folder) or a LocalCluster of N worker processes. "
              "Needs envbake[cluster].")
@device_option
@quiet_option
def build_command(manifest, jobs, as_json, dry_run, force, keep_going, cache, max_memory, scheduler, device, quiet):
    """Bake what changed in a manifest (envbake.toml): incremental, parallel, cached."""
    from .build import BuildOptions, ManifestError, build, format_text

    global _interrupted_note
    _interrupted_note = BUILD_INTERRUPTED
    _quiet(quiet)
    options = BuildOptions(jobs=jobs, force=force, keep_going=keep_going, dry_run=dry_run, cache=cache,
                           device=device, max_memory=max_memory, scheduler=scheduler)
    try:
        with _progress(quiet, "build") as progress:
            result = build(manifest, options, progress)
    except ManifestError as exc:
        click.echo(f"envbake: error: {exc}", err=True)
        if as_json:  # machines still get one document
            click.echo(json.dumps({"manifest": str(manifest), "exit_code": 2, "error": str(exc), "jobs": []}))
        sys.exit(2)
    except EnvbakeError as exc:
        click.echo(f"envbake: error: {exc}", err=True)
        sys.exit(2 if isinstance(exc, OptionError) else 1)
    except KeyboardInterrupt:
        click.echo(f"envbake: {BUILD_INTERRUPTED}", err=True)
        sys.exit(130)
    for job in result.jobs:  # a pipeline's log shows stderr: every failure is there too
        if job.status == "failed" and job.error:
            click.echo(f"envbake: error: {job.error}", err=True)
    if as_json:
        click.echo(json.dumps(result.to_json(), indent=2))
    else:
        text = format_text(result, quiet)
        if text:
            click.echo(text)
    sys.exit(result.exit_code)


@main.command("lut")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Output file (default: brdf_lut.ktx2, or .dds/.exr with --container).")
@click.option("--size", type=int, default=512, show_default=True, help="Table size N (N x N).")
@click.option("--ndf", type=click.Choice(["ggx", "beckmann"]), default="ggx", show_default=True)
@click.option("--geometry", type=click.Choice(["correlated", "schlick"]), default="correlated", show_default=True,
              help="Height-correlated Smith G2, or UE4's Schlick-GGX (k = alpha/2).")
@click.option("--samples", type=int, default=8, show_default=True,
              help="Gauss-Legendre nodes per theta_h panel (phi gets half).")
@click.option("--format", "fmt", type=click.Choice(["rg16f", "rg32f"]), default="rg16f", show_default=True)
@click.option("--multiscatter", is_flag=True, help="Filament's DFG pair (R = Int Fc V, G = Int V).")
@container_option
@zstd_option
@max_memory_option
@device_option
@quiet_option
def lut_command(output, size, ndf, geometry, samples, fmt, multiscatter, container, zstd, max_memory, device, quiet):
    """Split-sum BRDF LUT: R = A (scale of F0), G = B (bias), over (n.v, roughness)."""
    from .lut import LutOptions, lut as bake_lut

    _quiet(quiet)
    output = output or _default_output("brdf_lut", container)
    options = LutOptions(size=size, ndf=ndf, geometry=geometry, samples=samples, format=fmt,
                         multiscatter=multiscatter, container=container, zstd=zstd, device=device,
                         max_memory=max_memory)
    with _progress(quiet, "lut") as progress:
        result = _run(lambda: bake_lut(output, options, progress))
    if not quiet:
        click.echo(f"{result.path}: {size}x{size} BRDF LUT ({ndf}, {geometry}"
                   f"{', multiscatter' if multiscatter else ''}), {fmt}")


def _floats(count: int | None):
    """A click callback turning "a,b,c" into a tuple of floats (exactly `count` of them if given)."""
    def parse(ctx, param, value):
        if value is None:
            return None
        try:
            numbers = tuple(float(v) for v in value.split(","))
        except ValueError:
            raise click.BadParameter(f"'{value}' is not a comma-separated list of numbers") from None
        if count is not None and len(numbers) != count:
            raise click.BadParameter(f"'{value}' must have {count} numbers")
        return numbers
    return parse


@main.command("preview")
@click.argument("path", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Picture: .png (numbers in <name>.json beside it) or .html (one self-contained page). "
                   "Default: preview.png, shadows.png or lut.png.")
@click.option("--lut", "lut_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="IBL: the BRDF LUT to shade with (default: baked in memory).")
@click.option("--exposure", type=float, default=0.0, show_default=True, help="Exposure in EV before the tone map.")
@click.option("--size", "size", default="1024x512", show_default=True, help="Picture size WxH in pixels.")
@click.option("--columns", type=int, default=9, show_default=True, help="IBL: roughness columns (0..1).")
@click.option("--samples", type=int, default=256, show_default=True, help="IBL: reference samples per pixel.")
@click.option("--check-convergence", is_flag=True, help="IBL: also render the reference at 2x samples and report the change.")
@click.option("--albedo", type=float, default=0.5, show_default=True, help="IBL: diffuse albedo of the dielectric.")
@click.option("--yaw", type=float, default=0.0, show_default=True, help="IBL: turn the camera about +Y by DEG degrees.")
@click.option("--mirror-lookup", is_flag=True, help="IBL: read the prefiltered cube along R, not the dominant direction.")
@click.option("--k", "k", default="2,8,32", show_default=True, callback=_floats(None),
              help="SDF: soft-shadow k of each panel (comma-separated).")
@click.option("--light", default="-0.5,0.8,0.35", show_default=True, callback=_floats(3),
              help="SDF: direction toward the light, x,y,z.")
@device_option
@quiet_option
def preview_command(path, output, lut_file, exposure, size, columns, samples, check_convergence, albedo, yaw,
                    mirror_lookup, k, light, device, quiet):
    """Pictures of a bake: split sum vs reference (IBL folder), soft shadows (SDF file), LUT channels."""
    from .preview import PreviewOptions, preview

    _quiet(quiet)
    try:
        width, height = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"'{size}' is not WxH", param_hint="--size") from None
    options = PreviewOptions(width=width, height=height, columns=columns, samples=samples,
                             convergence=check_convergence, exposure=exposure, albedo=albedo, yaw=yaw,
                             dominant_direction=not mirror_lookup, lut=str(lut_file) if lut_file else None,
                             k=k, light=light, device=device)
    with _progress(quiet, "preview") as progress:
        result = _run(lambda: preview(path, output, options, progress))
    if not quiet:
        click.echo(f"{result.path}: {result.kind} preview, {result.image.shape[1]}x{result.image.shape[0]}")


BUILD_INTERRUPTED = "interrupted; finished outputs are kept, run again to resume"
_interrupted_note = "interrupted; nothing of this run was kept"  # build says otherwise


def _command() -> int:
    """main() as an exit status; a file system error anywhere is one line and exit 1."""
    try:
        main()
    except SystemExit as exc:
        code = exc.code
    except OSError as exc:  # one the commands did not turn into an EnvbakeError themselves
        from .fileio import os_error_text

        click.echo(f"envbake: error: {os_error_text(exc)}", err=True)
        return 1
    else:
        code = 0
    if code is not None and not isinstance(code, int):
        click.echo(code, err=True)
        code = 1
    return code or 0


def _stop(signum, frame) -> None:
    """SIGINT / SIGTERM: remove what is unfinished (fileio.abort: temporary files, a command's
    outputs, build's workers and stage folders) and exit 128 + the signal's number at once."""
    from . import fileio

    tty = sys.stderr.isatty()
    stderr = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in (1, 2):  # the command's thread, still running, says nothing more (a worker it lost)
        os.dup2(devnull, fd)
    fileio.abort()
    note = f"envbake: {_interrupted_note} ({signal.Signals(signum).name})\n"
    os.write(stderr, (("\n" if tty else "") + note).encode())  # a newline ends the progress bar's
    os._exit(128 + signum)


def run() -> None:
    """The `envbake` command: main() on a thread, then an exit that skips the interpreter's teardown.

    The command runs on a thread so that the main thread, waiting for it, takes SIGINT and SIGTERM
    at once: Python runs a signal handler only in the main thread and between its bytecodes, and a
    bake's thread spends seconds inside single device, decode or encode calls. Every output is
    written, synced and renamed by the end, before the teardown (PoCL's worker threads, the arrays)."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stop)
    status = []
    command = threading.Thread(target=lambda: status.append(_command()), name="envbake-command")
    command.start()
    command.join()
    code = status[0] if status else 1
    for thread in threading.enumerate():  # a device still opening (after a bad input) finishes first
        if thread is not threading.main_thread() and not thread.daemon:
            thread.join()
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
