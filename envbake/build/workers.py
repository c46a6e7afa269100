"""The local executor: spawned worker processes, one job at a time each."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

from .. import runtime
from ..errors import EnvbakeError
from ..fileio import on_abort
from .cache import store_in_cache
from .manifest import KINDS, Job
from .stage import move_into_place, new_stage
from .state import State

if TYPE_CHECKING:
    from . import BuildOptions

log = logging.getLogger("envbake")
PAUSE_ENV = "ENVBAKE_BUILD_PAUSE"  # test hook, see _pause_for_tests


def run_workers(root: Path, jobs: list[Job], options: BuildOptions, cache: Path | None, state: State,
                 finished) -> None:
    """Bake `jobs` in worker processes; stop starting jobs after a failure unless keep_going."""
    import multiprocessing  # here, not at the top: a build that bakes nothing stays light
    from multiprocessing.connection import wait as wait_ready

    count = max(1, min(options.jobs or default_jobs(jobs), len(jobs)))
    threads = max(1, (os.cpu_count() or 1) // count)
    ctx = multiprocessing.get_context("spawn")
    queue = deque(jobs)
    workers: list[_Worker] = []
    stop = False
    fits = _MemorySchedule(root, jobs, options.max_memory, count) if count > 1 else None
    # SIGINT / SIGTERM in the command line (fileio.abort, from the main thread): stop them at once
    forget = on_abort(lambda: [worker.kill() for worker in list(workers)])
    settled: list[Job] = []
    try:
        while True:
            workers = [w for w in workers if w.job or w.process.is_alive()]
            while not stop and queue:
                idle = [w for w in workers if not w.job]
                if not idle and len(workers) >= count:
                    break
                if fits and not fits.can_start(queue[0], [w.job for w in workers if w.job]):
                    break
                worker = idle[0] if idle else _Worker(ctx, root, threads)
                if not idle:
                    workers.append(worker)
                worker.start_job(root, queue.popleft())
            for job in settled:  # after the next bakes started: copying, hashing and saving overlap them
                _store(root, job, cache)
                finished(job)
            settled = []
            busy = [w for w in workers if w.job]
            if not busy:
                return
            ready = wait_ready([w.conn for w in busy] + [w.process.sentinel for w in busy])
            for worker in busy:
                error = worker.result(ready)
                if error is _RUNNING:
                    continue
                job = worker.job
                _settle(root, job, worker.stage, error, state)
                if job.status == "failed":
                    stop = stop or not options.keep_going
                shutil.rmtree(worker.stage, ignore_errors=True)
                worker.job = worker.stage = None
                settled.append(job)
    finally:
        forget()
        for worker in workers:
            worker.close()



def _settle(root: Path, job: Job, stage: Path, error: str | None, state: State) -> None:
    """A finished bake: its warnings logged (by the parent, so the CLI's handler and --quiet apply),
    its staged files moved into place, or its error naming the destination."""
    for warning in job.warnings:
        log.warning(warning)
    if error is not None:  # name the destination, not the stage folder
        staged = str(stage / Path(job.output).name)
        job.status, job.error = "failed", error.replace(staged, str(root / job.output))
        return
    try:
        move_into_place(root, stage, job, state.outputs(job.output))
        job.status = "baked"
    except OSError as exc:
        job.status, job.error = "failed", f"{job.output}: cannot move into place: {exc}"


def _store(root: Path, job: Job, cache: Path | None) -> None:
    """A baked job's outputs copied into the cache (their digests kept for the state file)."""
    if cache is not None and job.status == "baked":
        try:
            store_in_cache(root, cache, job)
        except OSError as exc:  # the bake itself succeeded
            log.warning(f"{cache}: cannot store {job.output} in the cache: {exc}")


_RUNNING = object()


class _MemorySchedule:
    """Which bakes may run at once: their estimated peaks (envbake.memory) must fit the memory
    available (or --max-memory) together; a bake alone always starts (its own check refuses it)."""

    def __init__(self, root: Path, jobs: list[Job], max_memory: int | None, count: int):
        from .. import memory
        from ..stages import job_estimate

        self.allowed, self.how = memory.budget(max_memory)
        self.estimates = {id(j): job_estimate(j.kind, j.inputs, j.output, j.options, root) for j in jobs}
        self.count = count
        self.size_text = memory.size_text
        self.warned = False

    def can_start(self, job: Job, running: list[Job]) -> bool:
        need = sum(self.estimates[id(j)] for j in running) + self.estimates[id(job)]
        if not running or need <= self.allowed:
            return True
        if not self.warned:
            self.warned = True
            log.warning(f"build: running {len(running)} bake{'s' if len(running) != 1 else ''} at once, not "
                        f"{self.count}: with {job.output} they would need {self.size_text(need)}, "
                        f"{self.size_text(self.allowed)} {self.how}")
        return False


class _Worker:
    """One spawned process and the pipe it takes jobs from."""

    def __init__(self, ctx, root: Path, threads: int):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, str(root), threads), daemon=True)
        self.process.start()
        child.close()
        self.job: Job | None = None
        self.stage: Path | None = None
        self.started = 0.0

    def start_job(self, root: Path, job: Job):
        self.job, self.stage, self.started = job, new_stage(root, job), time.perf_counter()
        self.conn.send((job.kind, job.inputs, str(self.stage / Path(job.output).name), job.options))

    def result(self, ready):
        """None when the running job finished, its error message when it failed, else _RUNNING."""
        if self.conn not in ready and self.process.sentinel not in ready:
            return _RUNNING
        error = _RUNNING
        with contextlib.suppress(EOFError, OSError):
            if self.conn.poll():
                error, self.job.warnings = self.conn.recv()
        if error is _RUNNING:  # the pipe closed without an answer: the process died
            self.process.join(1.0)
            code = self.process.exitcode
            how = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
            error = f"{self.job.inputs[0] if self.job.inputs else self.job.output}: worker process died ({how})"
        self.job.seconds = time.perf_counter() - self.started
        return error

    def close(self):
        """Stop the process (SIGTERM, then SIGKILL) and drop the stage of a job still running."""
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.process.join(1.0 if self.job is None else 0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
        self.conn.close()

    def kill(self):
        """Stop the process now (SIGKILL: whatever it is in; its files are all in the stage folder,
        which the interrupt removes next) and wait until it is gone."""
        with contextlib.suppress(OSError, ValueError, AttributeError):
            self.process.kill()
            self.process.join(2)


def default_jobs(jobs: list[Job]) -> int:
    with contextlib.suppress(EnvbakeError):
        if runtime.choose_device(getattr(jobs[0].options, "device", None))[0].type == "gpu":
            return 1
    return os.cpu_count() or 1


def _worker_main(conn, root: str, threads: int) -> None:
    """A worker: take (kind, inputs, output, options) tasks from the pipe and answer None or an error."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops
    _die_with_parent()
    # N workers on the PoCL CPU device: each gets cores/N threads instead of one per core.
    os.environ.setdefault("POCL_MAX_PTHREAD_COUNT", str(threads))
    os.chdir(root)
    warnings = _Collect()
    log.addHandler(warnings)
    log.setLevel(logging.WARNING)
    log.propagate = False
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        kind, inputs, output, options = task
        warnings.messages = []
        error = bake_one(kind, inputs, output, options)
        conn.send((error, warnings.messages))


def _die_with_parent() -> None:
    """Linux: have the kernel send SIGKILL to this worker when the build that started it ends
    (even by SIGKILL), so that no worker bakes on as an orphan. Elsewhere workers see the pipe
    close once their job is done."""
    import ctypes
    import sys

    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent was already gone before prctl
            os._exit(1)


def bake_one(kind: str, inputs: list[str], output: str, options) -> str | None:
    """Run one bake (relative inputs read from the working directory); None, or its error message.
    Both executors call it: the local pool's workers and the cluster's tasks (cluster.py)."""
    try:
        KINDS[kind].function()(*inputs, output, options)
        _pause_for_tests(output)
        return None
    except EnvbakeError as exc:
        return str(exc)
    except Exception as exc:  # a bug, not bad input: still one job's failure, not the build's
        return f"{inputs[0] if inputs else output}: internal error: {type(exc).__name__}: {exc}"


class _Collect(logging.Handler):
    """Keeps a worker's warnings, to send back with the job's result."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def _pause_for_tests(output: str) -> None:
    """Test hook: with ENVBAKE_BUILD_PAUSE=DIR, a worker that has staged a job's outputs writes
    DIR/<output name>.paused (holding its pid) and waits for DIR/<output name>.go, so a test can
    kill the worker or interrupt the build at a known point."""
    folder = os.environ.get(PAUSE_ENV)
    if not folder:
        return
    name = Path(output).name
    Path(folder, name + ".paused").write_text(str(os.getpid()))
    while not Path(folder, name + ".go").exists():
        time.sleep(0.05)


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt (as SIGINT does), so both stop workers and remove stages."""
    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, raise_interrupt)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
