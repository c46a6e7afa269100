"""Stage folders beside each destination, and moving a job's files into place atomically."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
from pathlib import Path

from ..fileio import OutputError, make_folders, no_abort, track_temp
from .manifest import Job

STAGE_PREFIX = ".envbake-stage-"


def new_stage(root: Path, job: Job) -> Path:
    """A fresh stage folder beside the job's destination; its name carries host and pid so a later
    build can tell a dead build's leftovers from a live one's."""
    parent = (root / job.output).parent
    make_folders(parent, root / job.output)
    try:
        with no_abort():  # an interrupt removes it (fileio.abort)
            stage = Path(tempfile.mkdtemp(dir=parent, prefix=f"{STAGE_PREFIX}{_host()}-{os.getpid()}-"))
            track_temp(stage)
    except OSError as exc:
        raise OutputError(root / job.output, exc.strerror or str(exc)) from None
    return stage


def remove_stale_stages(root: Path, jobs: list[Job]) -> None:
    for parent in {(root / j.output).parent for j in jobs if j.output}:
        for stage in parent.glob(f"{STAGE_PREFIX}{_host()}-*-*") if parent.is_dir() else []:
            pid = stage.name[len(STAGE_PREFIX) + len(_host()) + 1:].split("-", 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(stage, ignore_errors=True)


def _host() -> str:
    return "".join(c if c.isalnum() else "_" for c in socket.gethostname())[:40] or "host"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _staged_files(stage: Path) -> list[str]:
    return sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())


def move_into_place(root: Path, stage: Path, job: Job, previous: dict) -> None:
    """Rename each staged file onto its destination (each rename is atomic), then drop outputs the
    job wrote last time but not this time (e.g. a skybox turned off)."""
    parent = (root / job.output).parent
    outputs = []
    with no_abort():  # an interrupt waits for the job's files to be in place together
        for rel in _staged_files(stage):
            target = parent / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / rel, target)
            outputs.append(output_name(root, target))
    shutil.rmtree(stage, ignore_errors=True)
    for old in set(previous) - set(outputs):
        with contextlib.suppress(OSError):
            (root / old).unlink()
    job.outputs = outputs


def output_name(root: Path, target: Path) -> str:
    return target.relative_to(root).as_posix() if target.is_relative_to(root) else str(target)
