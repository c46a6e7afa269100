"""The cluster executor: every bake one task on a Dask `distributed` cluster, the cache the meeting point.

A task bakes with the local pool's code (workers.bake_one), reading the inputs from the manifest's
folder (the same path on every worker: a shared project folder) and writing into a temp folder
inside the cache, which it renames into the job's entry. The client then copies each entry into
place through a stage folder (cache.copy_from_cache) and records the state as a local build does.

- A worker that dies mid-bake loses nothing: Dask reruns the task on another worker (up to its
  distributed.scheduler.allowed-failures); a rerun finds an entry an earlier try stored and bakes
  nothing, and a dead try's temp folder is never an entry.
- A bake that fails for a real reason returns its error as a value: Dask retries only exceptions,
  so it is reported once.
- Keys name the device the bakes run on: the workers' (asked once per device spec), not the
  client's; each task checks its own worker still matches, with the envbake version and kernels.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

from .. import __version__, runtime
from ..errors import EnvbakeError, OptionError
from ..fileio import no_abort, on_abort, track_temp
from .cache import copy_from_cache, keep_existing, publish_entry
from .manifest import Job
from .schedule import priorities
from .stage import _alive, _host
from .state import State, kernel_sources_hash
from .workers import _Collect, bake_one

if TYPE_CHECKING:
    from . import BuildOptions

log = logging.getLogger("envbake")
EXTRA = "envbake[cluster]"
TMP_PREFIX = ".tmp-bake-"
WAIT_FOR_WORKERS_S = 120  # an adaptive farm (dask-jobqueue) may start its first worker only now
_ADDRESS = re.compile(r"tcp://[^\s:/]+:\d+")


def check_scheduler(scheduler, cache) -> None:
    """Refuse a scheduler that is neither tcp://HOST:PORT, local:N nor a distributed.Client, and a
    remote one without a cache (OptionError); refuse any without `distributed` (EnvbakeError)."""
    try:
        import distributed
    except ImportError:
        raise EnvbakeError(f"--scheduler needs Dask's distributed: pip install '{EXTRA}'") from None
    if isinstance(scheduler, distributed.Client):
        remote = True
    elif isinstance(scheduler, str) and re.fullmatch(r"local:[1-9]\d*", scheduler):
        remote = False
    elif isinstance(scheduler, str) and _ADDRESS.fullmatch(scheduler):
        remote = True
    else:
        raise OptionError(f"--scheduler: expected tcp://HOST:PORT, local:N or a distributed.Client, "
                          f"not {scheduler!r}")
    if remote and cache is None:
        raise OptionError("--scheduler: a remote cluster needs --cache, a folder every worker and this "
                          "machine reach at the same path")


def start_local_cluster(workers: int):
    """The LocalCluster of `--scheduler local:N`: N worker processes of one thread each, every one
    with cores/N PoCL threads (as the local pool's). Workers fork from a forkserver that has
    imported distributed once: on 2 busy cores that started 2 workers in 1.8-2.0 s against 3.5-9 s
    spawned, and closed them in 0.05 s against 1.3-1.9 s. Dask's logs are silenced: a worker's
    death or failure is reported as its bake's result."""
    import dask
    import distributed

    threads = max(1, (os.cpu_count() or 1) // workers)
    cfg = {"distributed.worker.multiprocessing-method": "forkserver",
           # one task per worker thread: a worker holds no second bake that another worker, free
           # sooner, should have started (list scheduling in the build's order; Dask's default 1.1
           # rounds up to two tasks a one-thread worker)
           "distributed.scheduler.worker-saturation": 1.0,
           # Dask's own monitoring wakes every 10-500 ms for a dashboard no one sees here, taking
           # cores from the bakes (docs/build.md)
           "distributed.worker.profile.enabled": False,
           "distributed.admin.system-monitor.interval": "10s",
           "distributed.admin.tick.interval": "500ms",
           "distributed.worker.memory.monitor-interval": "500ms",
           # the local pool's workers' environment: Dask's MALLOC_TRIM_THRESHOLD_ (it returns freed
           # memory to the system at once) makes a large bake fault its pages in again and again
           "distributed.nanny.pre-spawn-environ": {
               k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()
               if k != "MALLOC_TRIM_THRESHOLD_"}}
    with dask.config.set(cfg):
        return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None,
                                        silence_logs=logging.CRITICAL,
                                        env={"POCL_MAX_PTHREAD_COUNT": str(threads)})


class Cluster:
    """A Dask client for one build: connected to `scheduler`, or a LocalCluster of N worker
    processes started on first use (a build that bakes nothing starts none)."""

    def __init__(self, scheduler, root: Path, cache: Path | None):
        self.scheduler, self.root = scheduler, root
        self._client = self._local = None
        self._identities: dict[str | None, dict] = {}
        self.cache = cache
        self._own_cache = cache is None  # local:N without --cache: a private one, removed at the end

    @property
    def local(self) -> bool:
        return isinstance(self.scheduler, str) and self.scheduler.startswith("local:")

    def client(self):
        if self._client is None:
            import distributed

            if not isinstance(self.scheduler, str):
                self._client = self.scheduler
            elif self.local:
                self._local = start_local_cluster(int(self.scheduler.split(":", 1)[1]))
                self._client = distributed.Client(self._local)
            else:
                try:
                    self._client = distributed.Client(self.scheduler, timeout=30)
                except OSError as exc:
                    raise EnvbakeError(f"--scheduler {self.scheduler}: cannot reach it: {exc}") from None
        return self._client

    def device_identity(self, spec: str | None) -> dict:
        """The identity of the device `spec` picks on the cluster's workers (keys record it). For
        local:N that is this machine's; a remote cluster's workers are asked, and must agree."""
        if self.local:
            return runtime.device_identity(spec)
        if spec not in self._identities:
            client = self.client()
            try:
                client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
            except TimeoutError:
                raise EnvbakeError(f"--scheduler {self.scheduler}: no worker joined in "
                                   f"{WAIT_FOR_WORKERS_S} s") from None
            found = client.run(_worker_identity, spec)
            kinds = {repr(sorted(i.items())): i for i in found.values()}
            if len(kinds) > 1:
                seen = "; ".join(f"{w}: {i.get('name')} ({i.get('driver')})" for w, i in sorted(found.items()))
                raise EnvbakeError(f"--scheduler {self.scheduler}: the workers' OpenCL devices differ ({seen}); "
                                   "outputs are byte-identical per device only: pin one with --device")
            identity = next(iter(kinds.values()))
            if "error" in identity:
                raise EnvbakeError(f"--scheduler {self.scheduler}: a worker has no usable device: {identity['error']}")
            self._identities[spec] = identity
        return self._identities[spec]

    def run(self, jobs: list[Job], options: BuildOptions, state: State, finished) -> None:
        """Bake `jobs` as one task each; place each result as it arrives; after a failure cancel
        what has not finished unless keep_going. An interrupt cancels every outstanding task."""
        import distributed

        client = self.client()
        if self.cache is None:
            with no_abort():  # an interrupt removes it (fileio.abort)
                self.cache = Path(tempfile.mkdtemp(dir=self.root, prefix=".envbake-cluster-cache-"))
                track_temp(self.cache)
        self.cache.mkdir(parents=True, exist_ok=True)
        expect = {"envbake": __version__, "kernels": kernel_sources_hash()}
        futures: dict = {}
        submitted: dict = {}
        # `jobs` come in start order (schedule.start_order): the scheduler runs higher priorities first
        for job, priority in zip(jobs, priorities(jobs)):
            spec = getattr(job.options, "device", None)
            task_expect = {**expect, "device": self.device_identity(spec)}
            future = client.submit(bake_task, str(self.root), job.kind, job.inputs, job.output, job.options,
                                   job.key, str(self.cache), task_expect, hashed=not self._own_cache,
                                   pure=False, retries=0, priority=priority,
                                   key=f"envbake-bake-{Path(job.output).name}-{uuid.uuid4().hex[:8]}")
            futures[future] = job
            submitted[future] = time.perf_counter()
        outstanding = set(futures)
        # SIGINT / SIGTERM in the command line (fileio.abort, from the main thread, before the process
        # exits): cancel what is still running and stop a local cluster's worker processes
        forget = on_abort(lambda: self._stop(client, list(outstanding)))
        try:
            for future in distributed.as_completed(list(futures)):
                outstanding.discard(future)
                job = futures[future]
                try:
                    result = future.result()
                except Exception as exc:  # the worker died allowed-failures times, or the task raised
                    result = {"error": f"{job.inputs[0] if job.inputs else job.output}: {type(exc).__name__}: {exc}",
                              "warnings": [], "worker": None, "run_s": 0.0}
                self._place(job, result, time.perf_counter() - submitted[future], state)
                finished(job)
                if job.status == "failed" and not options.keep_going:
                    break  # the rest are cancelled below and report not-run
        finally:  # normal end: nothing is outstanding; a failure, an interrupt or an error: stop the rest
            forget()
            if outstanding:
                with contextlib.suppress(Exception):
                    client.cancel(list(outstanding), force=True)

    def _stop(self, client, outstanding: list) -> None:
        """Cancel `outstanding` and SIGKILL a local cluster's worker processes (no orphan bakes on)."""
        with contextlib.suppress(Exception):
            client.cancel(outstanding, force=True)
        for nanny in (self._local.workers.values() if self._local is not None else ()):
            with contextlib.suppress(Exception):
                os.kill(nanny.process.pid, 9)

    def _place(self, job: Job, result: dict, wall: float, state: State) -> None:
        job.warnings = list(result["warnings"])  # --json reports them per bake, as a local build's
        for warning in job.warnings:  # logged here, so the CLI's handler and --quiet apply
            log.warning(warning)
        job.worker = result["worker"] or ""
        job.run_seconds = job.seconds = result["run_s"]
        job.queue_seconds = max(0.0, wall - result["run_s"])
        if result["error"] is not None:
            job.status, job.error = "failed", result["error"]
            return
        copy_from_cache(self.root, self.cache, job, state.outputs(job.output), move=self._own_cache)
        if job.status == "cached":
            job.status, job.seconds = "baked", result["run_s"]
        else:
            job.status = "failed"
            job.error = f"{job.output}: the cache entry {job.key[:12]}… a worker stored cannot be copied"

    def close(self) -> None:
        if self._local is not None:
            with contextlib.suppress(Exception):
                self._client.close()
            with contextlib.suppress(Exception):
                self._local.close()
        elif self._client is not None and isinstance(self.scheduler, str):
            with contextlib.suppress(Exception):
                self._client.close()
        if self._own_cache and self.cache is not None:
            shutil.rmtree(self.cache, ignore_errors=True)


# What runs on a worker. One bake at a time per worker process: a bake changes the working directory
# (the sidecars record input paths relative to the manifest's folder, as `envbake <kind>` run there).
_BAKE_LOCK = threading.Lock()


def bake_task(root: str, kind: str, inputs: list[str], output: str, options, key: str, cache: str,
              expect: dict, hashed: bool = True) -> dict:
    """Bake one job into the cache entry `key`; {error (None or the message), warnings, worker,
    run_s}. Idempotent: an intact entry already there (an earlier try stored it) is kept.
    hashed=False (a cache private to the build, `local:N`): the entry's files are not hashed here
    but by the client once it has renamed them into place, as the local pool's parent hashes its
    workers' files, so the worker starts its next bake that much sooner (a 448³ SDF's 180 MB took
    it 0.1-0.35 s of a 4-8 s bake)."""
    t0 = time.perf_counter()
    worker = _worker_name()
    with _BAKE_LOCK:
        error, warnings = _bake_into_cache(Path(root), kind, inputs, output, options, key, Path(cache), expect,
                                           worker, hashed)
    return {"error": error, "warnings": warnings, "worker": worker, "run_s": time.perf_counter() - t0}


def _bake_into_cache(root: Path, kind, inputs, output, options, key, cache: Path, expect: dict, worker: str,
                     hashed: bool = True):
    target = root / output
    where = inputs[0] if inputs else output
    mine = {"envbake": __version__, "kernels": _kernels(),
            "device": _worker_identity(getattr(options, "device", None))}
    for what, value in mine.items():
        if value != expect[what]:
            return (f"{where}: worker {worker} has another {what} ({_short(value)}) than the key was made for "
                    f"({_short(expect[what])})"), []
    if keep_existing(cache, key, target):
        return None, []
    _remove_dead_tries(cache)
    tmp = Path(tempfile.mkdtemp(dir=cache, prefix=f"{TMP_PREFIX}{_host()}-{os.getpid()}-"))
    collect = _Collect()
    log.addHandler(collect)
    previous = os.getcwd()
    try:
        staged = tmp / "files" / target.name
        staged.parent.mkdir(parents=True)
        os.chdir(root)
        try:
            error = bake_one(kind, inputs, str(staged), options)
        finally:
            os.chdir(previous)
        if error is not None:  # name the destination, not the temp folder
            return error.replace(str(staged), str(target)), collect.messages
        publish_entry(cache, key, kind, tmp, hashed=hashed)
        return None, collect.messages
    finally:
        log.removeHandler(collect)
        shutil.rmtree(tmp, ignore_errors=True)


def _remove_dead_tries(cache: Path) -> None:
    """Temp folders of tries on this host whose process died (a killed worker's): never entries."""
    for tmp in cache.glob(f"{TMP_PREFIX}{_host()}-*-*"):
        pid = tmp.name[len(TMP_PREFIX) + len(_host()) + 1:].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(tmp, ignore_errors=True)


def _worker_name() -> str:
    with contextlib.suppress(Exception):
        from distributed import get_worker

        worker = get_worker()
        return str(worker.name if worker.name is not None else worker.address)
    return f"{_host()}-{os.getpid()}"


def _worker_identity(spec: str | None) -> dict:
    try:
        return runtime.device_identity(spec)
    except EnvbakeError as exc:
        return {"error": str(exc)}


@functools.cache
def _kernels() -> str:
    return kernel_sources_hash()


def _short(value) -> str:
    if isinstance(value, dict):
        return value.get("name") or value.get("error") or str(value)
    return str(value)[:16]

