"""The order bakes start in: the longest estimated first, on both executors.

Each bake's seconds are estimated before any work (envbake.cost, from the facts the memory model
reads: the input's header, a mesh file's triangles and bounds, the options), and the bakes start
longest first (longest-processing-time order, LPT): list scheduling of n bakes on m workers then
ends within 4/3 - 1/(3m) of the best possible makespan, where manifest order can leave one worker
baking the longest bake alone at the end. The local pool takes them in this order (within its
memory budget: it waits for the next bake to fit rather than start a shorter one past it); a Dask
cluster gets it as task priorities, so its own scheduler keeps placement and retries.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from ..errors import EnvbakeError
from .manifest import Job


def start_order(root: Path, jobs: list[Job]) -> list[Job]:
    """`jobs` in the order to start them, each job's estimated_s and order (1 = first) set. Ties
    keep the manifest's order; a bake whose input cannot be read for an estimate goes first (it
    most likely fails at once, and a build without --keep-going starts nothing after a failure)."""
    from ..stages import job_seconds

    for job in jobs:
        job.estimated_s = None
        with contextlib.suppress(EnvbakeError, OSError, ValueError, ArithmeticError):  # advisory: never fails a build
            job.estimated_s = job_seconds(job.kind, job.inputs, job.output, job.options, root)
    ordered = sorted(jobs, key=lambda j: (j.estimated_s is not None, -(j.estimated_s or 0.0)))
    for rank, job in enumerate(ordered, 1):
        job.order = rank
    return ordered


def priorities(jobs: list[Job]) -> list[int]:
    """Dask task priorities for `jobs` in start order: higher runs first, so the first job gets
    len(jobs), the last 1 (ranks, not seconds: distinct, and no float precision to lose)."""
    return [len(jobs) - i for i in range(len(jobs))]
