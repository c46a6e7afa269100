"""build: bake everything a manifest lists — incremental, parallel, with a shared content-addressed cache.

    import envbake
    result = envbake.build("assets/envbake.toml", envbake.BuildOptions(jobs=4, cache="/mnt/bake-cache"))
    for job in result.jobs:
        print(job.status, job.inputs, job.outputs)      # baked / cached / skipped / failed / not-run

The manifest (TOML) is a list of bakes; every key other than kind, inputs and output is a field of
that kind's options dataclass (CubemapOptions, PrefilterOptions, LutOptions, SdfOptions):

    [[bake]]
    kind = "prefilter"
    inputs = ["hdri/*.exr"]          # paths or globs, relative to the manifest's folder
    output = "out/{stem}_ibl"        # {stem} and {name} of the input; one job per input file
    face_size = 128

A job's key is the sha256 of its kind, options, inputs (relative path + content hash), output path,
the envbake version, the kernel sources and the OpenCL device. A job is skipped when the state file
(.envbake-build.json beside the manifest) holds the same key and its outputs still have the recorded
sha256; with a cache, a key found there is copied instead of baked. Every output is first written
into a stage folder beside its destination and then renamed into place file by file, so an
interrupted build leaves each output complete or absent, and the next run resumes.

Bakes start longest estimated first (schedule.py, envbake.cost), on either executor. Jobs run in
worker processes ("spawn"), one job at a time each, with the manifest's folder as the working
directory, so the paths recorded in sidecars match `envbake <kind>` run from that folder
(a script calling build() needs the usual `if __name__ == "__main__":` guard of multiprocessing).

Failures: an unknown key, kind or option, or a bad value, is a ManifestError naming the line (CLI
exit 2) before anything bakes; with keep_going it only fails that bake's jobs. A missing or corrupt
input fails its job (exit 1). Without keep_going no job starts after a failure (running ones
finish; the rest report "not-run").

On a Dask cluster (scheduler="tcp://HOST:PORT" with a shared cache, "local:N", or a
distributed.Client; the extra envbake[cluster]) every bake is one task that bakes into the cache,
and this process copies the results into place; see cluster.py.

The package: manifest (the TOML -> jobs), state (job keys, the state file), stage (stage folders,
moving into place), cache (the content-addressed store), schedule (the order bakes start in),
workers (the local process pool), cluster (the Dask executor).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .. import __version__
from ..errors import OptionError
from .cache import cache_has, copy_from_cache
from .cluster import Cluster, check_scheduler
from .manifest import KINDS, Job, ManifestError, plan
from .schedule import start_order
from .stage import STAGE_PREFIX, remove_stale_stages
from .state import STATE_FILE, STATE_VERSION, State, compute_keys, kernel_sources_hash, sha256
from .workers import PAUSE_ENV, run_workers, sigterm_as_interrupt

__all__ = ["BuildOptions", "BuildResult", "Job", "ManifestError", "build", "plan", "format_text",
           "kernel_sources_hash", "KINDS", "STATE_FILE", "STATE_VERSION", "STAGE_PREFIX", "PAUSE_ENV"]

Progress = Callable[[int, int], None]  # (done, total) in jobs


@dataclass(frozen=True)
class BuildOptions:
    jobs: int | None = None
    """Worker processes; default 1 on a GPU device (one queue), else the number of CPU cores."""
    force: bool = False
    """Re-bake every job, ignoring the state file and the cache (results still go into the cache)."""
    keep_going: bool = False
    """After a failure, finish the other jobs (otherwise start no new job; a bad manifest fails
    only its own bakes instead of the whole build)."""
    dry_run: bool = False
    """Only report what would happen (statuses would-bake / would-copy / skipped)."""
    cache: str | os.PathLike | None = None
    """Folder of a content-addressed store shared between builds and machines (None: no cache)."""
    device: str | None = None
    """OpenCL device for bakes that do not name one (see envbake.runtime)."""
    max_memory: int | None = None
    """Bytes the bakes running at once may use together, by their estimates (None: ENVBAKE_MAX_MEMORY,
    else the memory available; envbake.memory); also each bake's own limit unless it sets one."""
    scheduler: object = None
    """Bake on a Dask cluster instead of local processes: "tcp://HOST:PORT" (an existing scheduler;
    needs `cache`), "local:N" (a LocalCluster of N worker processes) or a distributed.Client.
    Needs the extra envbake[cluster]; see cluster.py."""


BUILD_DEFAULTS = BuildOptions()


@dataclass
class BuildResult:
    manifest: Path
    jobs: list[Job]

    @property
    def exit_code(self) -> int:
        return 1 if any(j.status == "failed" for j in self.jobs) else 0

    def counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for job in self.jobs:
            counts[job.status] = counts.get(job.status, 0) + 1
        return counts

    def to_json(self) -> dict:
        return {"envbake_version": __version__, "manifest": str(self.manifest), "exit_code": self.exit_code,
                "counts": self.counts(), "jobs": [j.record() for j in self.jobs]}


def build(manifest, options: BuildOptions = BUILD_DEFAULTS, progress: Progress | None = None) -> BuildResult:
    """Bake every job of the TOML `manifest` that is not up to date; see the module docstring.

    Raises ManifestError for a manifest that cannot be used (with keep_going, a bad bake only fails
    its own jobs), and KeyboardInterrupt on SIGINT/SIGTERM after stopping the workers and removing
    their stage folders. Failed jobs are reported in the result (exit_code 1), not raised.
    """
    manifest = Path(manifest)
    root = manifest.resolve().parent
    if options.scheduler is not None:
        if options.jobs is not None:
            raise OptionError("--jobs is for local worker processes: with --scheduler the cluster decides")
        check_scheduler(options.scheduler, options.cache)
    jobs = plan(manifest, keep_going=options.keep_going, device=options.device)
    cache = Path(options.cache).resolve() if options.cache is not None else None
    with contextlib.ExitStack() as cleanup:
        cluster = None
        if options.scheduler is not None:  # started on first use: a build baking nothing starts nothing
            cluster = Cluster(options.scheduler, root, cache)
            cleanup.callback(cluster.close)
        _build(root, jobs, options, cache, cluster, progress)
    return BuildResult(manifest, jobs)


def _build(root: Path, jobs: list[Job], options: BuildOptions, cache: Path | None, cluster: Cluster | None,
           progress: Progress | None) -> None:
    state = State(root / STATE_FILE)
    remove_stale_stages(root, jobs)
    done = 0

    def finished(job: Job):
        nonlocal done
        done += 1
        if job.status in ("baked", "cached"):
            state.set(job.output, job.key, {p: job.digests.get(p) or sha256(root / p) for p in job.outputs})
            if not options.dry_run:
                state.save()
        if progress:
            progress(done, len(jobs))

    to_bake: list[Job] = []
    stop = False
    with sigterm_as_interrupt():
        compute_keys(root, jobs, *([cluster.device_identity] if cluster else []))
        for job in jobs:
            if job.status == "failed":
                stop = stop or not options.keep_going
                finished(job)
            elif stop:
                continue
            elif not options.force and state.intact(root, job):
                job.status, job.outputs = "skipped", list(state.outputs(job.output))
                finished(job)
            elif not options.force and cache is not None and cache_has(cache, job.key):
                if options.dry_run:
                    job.status = "would-copy"
                else:
                    copy_from_cache(root, cache, job, state.outputs(job.output))
                    if job.status == "cached":
                        finished(job)
                    else:
                        to_bake.append(job)  # a damaged entry: bake it instead
            else:
                to_bake.append(job)
        if not stop:
            to_bake = start_order(root, to_bake)  # the longest estimated first, on either executor
        if options.dry_run:
            for job in to_bake:
                job.status = "would-bake"
        elif to_bake and not stop and cluster is not None:
            cluster.run(to_bake, options, state, finished)
        elif to_bake and not stop:
            run_workers(root, to_bake, options, cache, state, finished)


def format_text(result: BuildResult, quiet: bool = False) -> str:
    """One line per job (only failures with quiet), then the counts. A dry run lists the bakes it
    would run first, in the order they would start, each with its estimate."""
    lines = []
    planned = sorted((j for j in result.jobs if j.status == "would-bake" and j.order), key=lambda j: j.order)
    first = {id(j) for j in planned}
    for job in planned + [j for j in result.jobs if id(j) not in first]:
        if quiet and job.status != "failed":
            continue
        source = ", ".join(job.inputs) or "-"
        target = job.output or "-"
        line = f"{job.status:10} {job.kind:9} {source} -> {target}"
        if job.status == "would-bake" and job.order:
            estimate = "?" if job.estimated_s is None else f"{job.estimated_s:.2f}"
            line = f"{job.status:10} {job.order:>3}. {job.kind:9} {source} -> {target} (estimated {estimate} s)"
        if job.status in ("baked", "cached"):
            line += f" ({job.seconds:.2f} s)"
        if job.error:
            line += f": {job.error}"
        lines.append(line)
    if not quiet:
        lines.append(", ".join(f"{n} {status}" for status, n in result.counts().items()) or "nothing to do")
    return "\n".join(lines)
