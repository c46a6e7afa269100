"""The manifest: [[bake]] tables -> jobs, every error naming its line; the paths a job writes."""

from __future__ import annotations

import dataclasses
import glob
import os
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
import tomllib

from .. import options as stage_options
from ..stages import STAGES
from ..errors import EnvbakeError, OptionError
from ..fileio import identities

# The kinds a manifest may name: envbake.stages' table (read here without loading the stages, which
# import numpy: only workers do).
KINDS = {name: stage for name, stage in STAGES.items() if stage.buildable}
RESERVED_KEYS = ("kind", "inputs", "output")


class ManifestError(EnvbakeError):
    """The manifest cannot be used as written (the CLI exits 2); the message names the line."""



@dataclass
class Job:
    kind: str
    inputs: list[str]
    """Input paths as the manifest resolves them, relative to the manifest's folder."""
    output: str
    """The output path (a file, or a folder for prefilter), relative to the manifest's folder."""
    line: int
    options: object = None
    status: str = "not-run"
    outputs: list[str] = field(default_factory=list)
    seconds: float = 0.0
    error: str | None = None
    key: str | None = None
    warnings: list[str] = field(default_factory=list)
    """What the stage logged as warnings (e.g. NaN texels replaced, a mesh that is not watertight)."""
    digests: dict[str, str] = field(default_factory=dict)
    """sha256 of outputs already checked while placing them (copied from the cache), by output path."""
    worker: str | None = None
    """On a cluster: the Dask worker that baked the job; queue_seconds from submitting it to its
    result less run_seconds, the bake on the worker."""
    queue_seconds: float = 0.0
    run_seconds: float = 0.0
    estimated_s: float | None = None
    """The bake's estimated seconds (envbake.cost), for a job that bakes or would; order its place
    in the order bakes start (1 = first; build.schedule: the longest estimated first)."""
    order: int | None = None

    def record(self) -> dict:
        record = {"kind": self.kind, "inputs": self.inputs, "outputs": self.outputs, "status": self.status,
                  "seconds": round(self.seconds, 3),
                  "estimated_s": None if self.estimated_s is None else round(self.estimated_s, 3),
                  "order": self.order, "error": self.error, "warnings": self.warnings,
                  "key": self.key, "line": self.line}
        if self.worker is not None:
            record.update(worker=self.worker, queue_s=round(self.queue_seconds, 3), run_s=round(self.run_seconds, 3))
        return record



def plan(manifest, keep_going: bool = False, device: str | None = None) -> list[Job]:
    """The manifest's jobs in order. Bad bakes become failed jobs (keep_going) or a ManifestError."""
    manifest = Path(manifest)
    try:
        text = manifest.read_text()
    except FileNotFoundError:
        raise ManifestError(f"{manifest}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{manifest}: cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{manifest}: not valid TOML: {exc}") from None
    lines = _key_lines(text)
    for key in data:
        if key != "bake":
            raise ManifestError(f"{manifest}:{lines.get((None, key), 1)}: unknown key '{key}' "
                                "(a manifest holds [[bake]] tables only)")
    bakes = data.get("bake")
    if not isinstance(bakes, list) or not bakes or not all(isinstance(b, dict) for b in bakes):
        raise ManifestError(f"{manifest}: no [[bake]] tables")
    root = manifest.resolve().parent
    jobs: list[Job] = []
    for index, table in enumerate(bakes):
        where = _Where(manifest, lines, index)
        line = lines.get((index, None), 1)
        try:
            jobs.extend(_bake_jobs(root, table, where, line, device))
        except ManifestError as exc:
            if not keep_going:
                raise
            inputs = table.get("inputs", [])  # reported as written
            inputs = [inputs] if isinstance(inputs, str) else list(map(str, inputs)) if isinstance(inputs, list) else []
            jobs.append(Job(str(table.get("kind", "?")), inputs, str(table.get("output", "")), line,
                            status="failed", error=str(exc)))
    writers: dict[str, Job] = {}
    for job in jobs:
        if job.status != "failed" and job.output in writers:
            message = (f"{manifest}:{job.line}: output '{job.output}' is also written by the bake at "
                       f"line {writers[job.output].line}")
            if not keep_going:
                raise ManifestError(message)
            job.status, job.error = "failed", message
        writers.setdefault(job.output, job)
    _refuse_outputs_over_inputs(manifest, root, jobs, keep_going)
    return jobs


def _written_paths(root: Path, job: Job) -> list[Path]:
    """Every path a job may write: its output and sidecar, a prefilter folder's files, or an engine
    preset's files (envbake.presets; read here rather than from the stages, which load numpy)."""
    target = root / job.output
    preset = getattr(job.options, "preset", None)
    if preset is not None:
        engine = KINDS[job.kind].presets[preset]
        stem = Path(job.inputs[0]).stem if job.inputs else ""
        return [target] if engine.one_file else [target, *(target / name for name in engine.files(stem).values())]
    if job.kind == "prefilter":
        return stage_options.prefilter_files(target, job.options.container)
    return [target, target.with_name(target.name + ".json")]


def _refuse_outputs_over_inputs(manifest: Path, root: Path, jobs: list[Job], keep_going: bool) -> None:
    """A bake whose output is a bake's input (its own or another's; through a symlink or a hard link
    too) is a manifest error naming both lines: the build would destroy a source."""
    readers: dict = {}
    for job in jobs:
        for rel in job.inputs:
            for key in identities(root / rel):
                readers.setdefault(key, (job, rel))
    for job in jobs:
        if job.status == "failed" or not job.output:
            continue
        written = _written_paths(root, job)
        hit = next((readers[key] for path in written for key in identities(path) if key in readers), None)
        if hit is None:
            continue
        reader, rel = hit
        whose = "its own input" if reader is job else f"the input of the bake at line {reader.line}"
        message = f"{manifest}:{job.line}: output '{job.output}' would write over '{rel}', {whose}"
        if not keep_going:
            raise ManifestError(message)
        job.status, job.error = "failed", message


class _Where:
    """where(key) -> "manifest:line" of `key` in one bake (the [[bake]] line when the key is absent)."""

    def __init__(self, manifest: Path, lines: dict, index: int):
        self.manifest, self.lines, self.index = manifest, lines, index

    def __call__(self, key: str | None = None) -> str:
        header = self.lines.get((self.index, None), 1)
        return f"{self.manifest}:{self.lines.get((self.index, key), header)}"


def _bake_jobs(root: Path, table: dict, where, line: int, device: str | None) -> list[Job]:
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:  # a list or table is no kind (and unhashable)
        known = ", ".join(KINDS)
        raise ManifestError(f"{where('kind')}: unknown kind {kind!r} (kinds: {known})" if kind is not None
                            else f"{where()}: the bake has no kind (kinds: {known})")
    stage = KINDS[kind]
    options = _make_options(stage.options, kind, table, where, device)
    if kind == "sdf" and "format" not in table and isinstance(table.get("output"), str):
        options = dataclasses.replace(options, format=stage_options.sdf_format_for(table["output"]))
    try:
        stage.check(options)
    except OptionError as exc:
        raise ManifestError(f"{where()}: {kind}: {exc}") from None
    output = table.get("output")
    if not isinstance(output, str) or not output:
        raise ManifestError(f"{where('output')}: the bake needs an output path (a string)")
    if not stage.takes_input:
        if "inputs" in table:
            raise ManifestError(f"{where('inputs')}: kind '{kind}' takes no inputs")
        return [Job(kind, [], _expand_output(output, None, where), line, options)]
    patterns = table.get("inputs")
    if isinstance(patterns, str):
        patterns = [patterns]
    if not patterns or not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
        raise ManifestError(f"{where('inputs')}: inputs must be a path, a glob or a list of them")
    jobs = []
    for pattern in patterns:
        paths = _expand_inputs(root, pattern)
        if not paths:  # a glob that matches nothing fails as a job (like a missing file), not the manifest
            jobs.append(Job(kind, [pattern], "", line, options, status="failed",
                            error=f"{where('inputs')}: '{pattern}' matches no file"))
        for path in paths:
            jobs.append(Job(kind, [path], _expand_output(output, path, where), line, options))
    return jobs


def _make_options(cls, kind: str, table: dict, where, device: str | None):
    """The options dataclass from the table's keys, by dataclasses.fields(): unknown keys and wrong
    TOML types are errors naming the line."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    values = {}
    for key, value in table.items():
        if key in RESERVED_KEYS:
            continue
        name = key.replace("-", "_")
        if name not in names:
            raise ManifestError(f"{where(key)}: unknown option '{key}' for {kind} (options: {', '.join(names)})")
        values[name] = _coerce(value, hints[name], f"{where(key)}: option '{key}'")
    if device is not None and "device" in names and "device" not in values:
        values["device"] = device
    return cls(**values)


def _coerce(value, hint, what: str):
    allowed = typing.get_args(hint) or (hint,)
    if type(value) in allowed:  # exact type: a TOML bool is not an int option
        return value
    if type(value) is int and float in allowed:
        return float(value)
    wanted = " or ".join(t.__name__ for t in allowed if t is not type(None))
    raise ManifestError(f"{what} must be {wanted}, not {type(value).__name__} {value!r}")


def _expand_inputs(root: Path, pattern: str) -> list[str]:
    if not glob.has_magic(pattern):
        return [pattern]
    base = Path(pattern) if Path(pattern).is_absolute() else None
    found = glob.glob(pattern, root_dir=None if base else root, recursive=True)
    return sorted(Path(p).as_posix() for p in found if (root / p).is_file())


def _expand_output(pattern: str, path: str | None, where) -> str:
    fields_ = {"stem": Path(path).stem, "name": Path(path).name} if path else {}
    try:
        return Path(pattern.format_map(fields_)).as_posix()
    except (KeyError, IndexError, ValueError) as exc:
        usable = ", ".join("{" + k + "}" for k in fields_) or "none for this kind"
        raise ManifestError(f"{where('output')}: bad output pattern '{pattern}' ({exc!s}; "
                            f"placeholders: {usable})") from None


def _key_lines(text: str) -> dict[tuple[int | None, str | None], int]:
    """(bake index, key) -> 1-based line number; (index, None) is the [[bake]] header's line.
    A small scan, since tomllib reports no positions; keys of other tables are not tracked."""
    found: dict[tuple[int | None, str | None], int] = {}
    index: int | None = None
    in_bake = True  # top-level keys count as (None, key)
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.startswith("[["):
            name = line[2:].split("]]")[0].strip()
            if name == "bake":
                index = 0 if index is None else index + 1
                found[(index, None)] = number
                in_bake = True
            else:
                in_bake = False
            continue
        if line.startswith("["):
            in_bake = False
            continue
        if in_bake and "=" in line and not line.startswith("#"):
            key = line.split("=", 1)[0].strip().strip("\"'")
            found.setdefault((index, key), number)
    return found



def written_by(target: Path, path: Path) -> bool:
    """Whether `path` is one a job with output `target` writes: the output, its sidecar, a file
    inside it (a prefilter folder) or a brick volume's indirection beside it (NAME.ktx2 ->
    NAME.mip<m>.ktx2). A state file or cache entry naming any other path is damaged."""
    target, path = os.path.normpath(target), os.path.normpath(path)
    if target.endswith(".ktx2") and re.fullmatch(re.escape(target[:-5]) + r"\.mip[0-9]+\.ktx2", path):
        return True
    return path in (target, target + ".json") or path.startswith(target + os.sep)
