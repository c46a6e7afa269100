"""stages: every kind envbake bakes, in one table that the Python API, the CLI, `build` and the
memory model read.

    from envbake.stages import STAGES
    stage = STAGES["prefilter"]
    stage.function()(source, "sky_ibl", stage.options(face_size=256))

A Stage names its options type and their check, how it opens its input, the kernel files it
compiles, the option that sizes its memory estimate and the estimate itself, its engine presets
and the options a preset decides. Every stage function starts with the same preamble,
`open_input`: refuse outputs that would write over the input, refuse a bake that cannot fit in
memory, compile the kernels while the input is read, read it. A new kind is a module with its
function and one Stage here; a new preset is one entry in envbake.presets.

This module imports no numpy: `envbake build` reads a manifest, checks its options and estimates
its bakes without loading the stages.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import cost, memory, options as opts, presets


@dataclass(frozen=True)
class Sizing:
    """The option that sizes a bake's memory, so a refusal can name the largest value that fits."""
    field: str                                 # the options field, e.g. "face_size"
    smallest: Callable[[object], int]          # its least valid value for these options
    power_of_two: bool = False
    also: dict = field(default_factory=dict)   # fields a smaller value resets (sdf: voxel_size=None)

    def at(self, options, value: int):
        return dataclasses.replace(options, **{self.field: value, **self.also})


@dataclass(frozen=True)
class Stage:
    name: str
    options: type                   # the frozen options dataclass (envbake.options)
    check: Callable                 # options -> None (or the level count); OptionError when invalid
    input: str | None               # "hdri", "mesh", "bake" (a baked file) or None (lut): what it reads
    kernels: tuple[str, ...]        # kernel files compiled on a thread while the input is read
    estimate: Callable | None       # (subject, options, container) -> memory.Estimate
    work: Callable | None           # (subject, options, container) -> {work: amount} (envbake.cost)
    sizing: Sizing | None
    containers: tuple[str, ...]     # containers the stage's -o may name
    presets: dict = field(default_factory=dict)     # --preset name -> presets.Preset
    preset_decides: tuple[str, ...] = ()            # options fields a preset sets itself
    buildable: bool = True          # a kind of `envbake build`'s manifest

    @property
    def module(self) -> str:
        return f"envbake.{self.name}"

    @property
    def takes_input(self) -> bool:
        return self.input is not None

    def function(self) -> Callable:
        """The stage's API function, envbake.<name>.<name> (imports the stage module)."""
        return getattr(importlib.import_module(self.module), self.name)


def _prefilter_smallest(options) -> int:
    return 32 if options.preset is not None else 8


def _lut_estimate(subject, options, container):
    return memory.lut_estimate(options)


def _lut_work(subject, options, container):
    return cost.lut_terms(options)


def _sdf_work(mesh, options, container):
    """`mesh`: a cost.MeshScan (a mesh not yet read)."""
    return cost.sdf_terms(mesh.dims(options), mesh.triangles)


def _sdf_estimate(mesh, options, container):
    """`mesh`: anything with `triangles` and `dims(options)` (sdf.MeshExtent of a mesh read,
    memory.MeshBound of one not yet read)."""
    dims = mesh.dims(options)
    if getattr(options, "sparse", False) or container == "vdb":  # a narrow band (envbake.sparse): sized by it
        stride = 8 if container == "vdb" else 7  # OpenVDB leaves, else bricks with a shared border
        band = options.band if options.band is not None else (3.0 if stride == 8 else 4.0)
        area = getattr(mesh, "area_voxels", lambda o: None)(options)
        return memory.sparse_estimate(dims, mesh.triangles, max(dims), band, stride, area)
    return memory.sdf_estimate(dims, mesh.triangles, max(dims))


STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("cubemap", opts.CubemapOptions, opts.check_cubemap, input="hdri",
          kernels=("hdri.cl", "cubemap.cl", "formats.cl"), estimate=memory.cubemap_estimate,
          work=cost.cubemap_terms,
          sizing=Sizing("face_size", lambda o: 1, power_of_two=True), containers=opts.CONTAINERS,
          presets=presets.CUBEMAP_PRESETS, preset_decides=("format", "mips", "container", "zstd")),
    Stage("prefilter", opts.PrefilterOptions, opts.check_prefilter, input="hdri",
          kernels=("hdri.cl", "cubemap.cl", "prefilter.cl", "formats.cl"), estimate=memory.prefilter_estimate,
          work=cost.prefilter_terms,
          sizing=Sizing("face_size", _prefilter_smallest, power_of_two=True), containers=opts.CONTAINERS,
          presets=presets.PRESETS,
          preset_decides=("levels", "format", "container", "irradiance", "skybox", "zstd")),
    Stage("lut", opts.LutOptions, opts.check_lut, input=None, kernels=("lut.cl",), estimate=_lut_estimate, work=_lut_work,
          sizing=Sizing("size", lambda o: 1), containers=opts.CONTAINERS),
    Stage("sdf", opts.SdfOptions, opts.check_sdf, input="mesh", kernels=("bvh.cl", "sdf.cl", "formats.cl"),
          estimate=_sdf_estimate, work=_sdf_work, sizing=Sizing("resolution", lambda o: 2 * o.padding + 1, also={"voxel_size": None}),
          containers=opts.SDF_CONTAINERS),
    # reads what the others wrote (envbake.preview.identify) and draws it: no manifest kind
    Stage("preview", opts.PreviewOptions, opts.check_preview, input="bake", kernels=("preview.cl",),
          estimate=None, work=None, sizing=None, containers=(), buildable=False),
)}


def source_path(source) -> Path:
    """The file a source names: a path, or the path an Environment or Mesh was read from."""
    if isinstance(source, (str, os.PathLike)):
        return Path(source)
    return Path(getattr(source, "path", None) or getattr(source, "name", ""))


def open_input(stage: Stage, source, options, outputs: list, container: str | None = None,
               inf_value: float | None = None):
    """The preamble of every bake, in this order: refuse outputs that are the input; refuse a bake
    that cannot fit (from the image's header, before decoding it); compile the stage's kernels on
    a thread; read the input (an HDRI as an Environment, a mesh as a Mesh; an object of either
    kind is taken as it is). A mesh's memory check needs its grid: the sdf stage makes it after."""
    from .fileio import refuse_inputs

    from_file = isinstance(source, (str, os.PathLike))
    if stage.input == "hdri" or (stage.input is not None and from_file):
        refuse_inputs(outputs, [source_path(source)])
    if stage.input == "hdri":
        check_memory(stage, memory.header_of(source), options, container, memory.source_name(source))
    elif stage.input is None:
        check_memory(stage, None, options, container, outputs[0])
    from . import runtime

    runtime.open_early(options.device, stage.kernels)
    if not from_file:
        return source
    if stage.input == "hdri":
        from .hdri import read_hdri

        extra = {} if inf_value is None else {"inf_value": inf_value}
        return read_hdri(source, options.layout, device=options.device, **extra)
    if stage.input == "mesh":
        from .mesh import load_mesh

        return load_mesh(source)
    return None


def check_memory(stage: Stage, subject, options, container: str | None, name) -> None:
    """MemoryLimitError naming `name` when the bake's estimated peak does not fit, with the largest
    value of the stage's sizing option that does. `subject`: what the estimate reads of the input
    (an image header, a mesh's extent; None for a lut, and for an image without a readable header,
    which the reader then reports itself)."""
    if stage.input is not None and subject is None:
        return
    sizing = stage.sizing

    def at(value):
        return stage.estimate(subject, sizing.at(options, value), container)

    memory.check(stage.estimate(subject, options, container), name, options.max_memory, at,
                 sizing.smallest(options), sizing.power_of_two)


def job_estimate(kind: str, inputs: list, output: str, options, root: Path) -> int:
    """Bytes a build's bake is estimated to peak at, before it starts (envbake build's scheduling)."""
    stage = STAGES[kind]
    if stage.input == "hdri":
        found = _hdri_subject(stage, inputs, output, options, root)
        return 0 if found is None else stage.estimate(found[0], options, found[1]).total
    if stage.input == "mesh":
        subject = memory.MeshBound(memory.mesh_triangles(Path(root) / inputs[0]))
        return stage.estimate(subject, options, None).total
    return stage.estimate(None, options, None).total


def job_seconds(kind: str, inputs: list, output: str, options, root: Path) -> float | None:
    """Seconds a build's bake is estimated to take, before it starts (envbake.cost: the order
    `envbake build` starts bakes in); None where its input cannot be read (the bake reports it)."""
    stage = STAGES[kind]
    if stage.input == "hdri":
        found = _hdri_subject(stage, inputs, output, options, root)
        return None if found is None else cost.estimate(stage.work(found[0], options, found[1]), kind)
    subject = cost.mesh_scan(Path(root) / inputs[0]) if stage.input == "mesh" else None
    return cost.estimate(stage.work(subject, options, None), kind)


def _hdri_subject(stage: Stage, inputs: list, output: str, options, root: Path):
    """(the image's header, the container written) of an HDRI bake, or None where the header or the
    output's container cannot be read (the bake reports that itself)."""
    subject = memory.read_header(Path(root) / inputs[0])
    if subject is None:
        return None
    if options.preset is not None:
        return subject, stage.presets[options.preset].container
    if stage.name == "prefilter":  # a folder: its files' container is the option's
        return subject, options.container
    from .containers import container_for
    from .errors import EnvbakeError

    try:
        return subject, container_for(output, getattr(options, "container", None))
    except EnvbakeError:
        return None
