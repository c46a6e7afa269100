"""The content-addressed cache: key -> a job's files, shared between builds and machines."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from .. import __version__
from ..fileio import no_abort, track_temp, write_json
from .manifest import Job, written_by
from .stage import move_into_place, new_stage, output_name
from .state import sha256


def _cache_entry(cache: Path, key: str) -> Path:
    return cache / key[:2] / key


def cache_has(cache: Path, key: str) -> bool:
    return (_cache_entry(cache, key) / "entry.json").is_file()


def _entry_files(entry: Path, target: Path) -> dict[str, str]:
    """A cache entry's files {path relative to the output's folder: sha256}, checked: a shared cache
    is written by other machines, so an entry naming a file its job could not have written (../x,
    another output, an input) is damaged (ValueError), never copied."""
    files = json.loads((entry / "entry.json").read_text())["files"]
    if not isinstance(files, dict) or not all(isinstance(rel, str) and isinstance(digest, str)
                                              and written_by(target, target.parent / rel)
                                              for rel, digest in files.items()):
        raise ValueError(f"{entry}: a damaged entry")
    return files


def _cache_entry_intact(entry: Path, target: Path) -> bool:
    try:
        return all(sha256(entry / "files" / rel) == digest for rel, digest in _entry_files(entry, target).items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


def copy_from_cache(root: Path, cache: Path, job: Job, previous: dict, move: bool = False) -> None:
    """Copy a cache entry through a stage folder into place; a damaged entry leaves the job to bake.
    move=True (a cache private to this build, on this machine: `--scheduler local:N` without
    --cache) renames the entry's files instead and takes their sha256 from its entry.json, as the
    local pool takes its own workers' files: the entry is gone afterwards."""
    t0 = time.perf_counter()
    entry = _cache_entry(cache, job.key)
    stage = new_stage(root, job)
    try:
        files = _entry_files(entry, root / job.output)
        for rel, digest in files.items():
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            if move and _rename(entry / "files" / rel, stage / rel):
                continue
            shutil.copyfile(entry / "files" / rel, stage / rel)
            if sha256(stage / rel) != digest:
                raise ValueError(f"{rel} does not match its sha256")
        move_into_place(root, stage, job, previous)
        parent = (root / job.output).parent
        job.digests = {output_name(root, parent / rel): digest for rel, digest in files.items()}
        job.status, job.seconds = "cached", time.perf_counter() - t0
    except (OSError, ValueError, KeyError, TypeError):
        pass
    finally:  # also on an interrupt: no stage is left behind
        shutil.rmtree(stage, ignore_errors=True)
        if move:
            shutil.rmtree(entry, ignore_errors=True)


def _rename(source: Path, target: Path) -> bool:
    try:
        os.replace(source, target)
        return True
    except OSError:  # another file system: copy and check instead
        return False


def store_in_cache(root: Path, cache: Path, job: Job) -> None:
    """Copy a job's outputs into the cache: staged in a temp folder inside the cache, then renamed
    into place as a whole; if another build stored the key first, theirs is kept."""
    if keep_existing(cache, job.key, root / job.output):
        return
    cache.mkdir(parents=True, exist_ok=True)
    with no_abort():  # an interrupt removes it (fileio.abort)
        tmp = Path(tempfile.mkdtemp(dir=cache, prefix=".tmp-"))
        track_temp(tmp)
    try:
        parent = (root / job.output).parent
        for out in job.outputs:
            rel = (root / out).relative_to(parent).as_posix()
            (tmp / "files" / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(root / out, tmp / "files" / rel)
        publish_entry(cache, job.key, job.kind, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def keep_existing(cache: Path, key: str, target: Path) -> bool:
    """Whether the cache holds an intact entry for `key` (a job with output `target`); a damaged
    one is moved aside (atomically) so that a new one can take its place."""
    entry = _cache_entry(cache, key)
    if (entry / "entry.json").is_file():
        if _cache_entry_intact(entry, target):
            return True
        with contextlib.suppress(OSError):
            aside = Path(tempfile.mkdtemp(dir=cache, prefix=".tmp-damaged-"))
            os.rename(entry, aside / "entry")
            shutil.rmtree(aside, ignore_errors=True)
    return False


def publish_entry(cache: Path, key: str, kind: str, tmp: Path) -> None:
    """Make the temp folder `tmp` (inside the cache, holding files/) the entry of `key`: write its
    entry.json, then rename it into place as a whole; if another build stored the key first, theirs
    is kept (the local pool and the cluster's workers both store this way)."""
    files = {p.relative_to(tmp / "files").as_posix(): sha256(p)
             for p in sorted((tmp / "files").rglob("*")) if p.is_file()}
    write_json(tmp / "entry.json", {"key": key, "kind": kind, "envbake_version": __version__, "files": files})
    entry = _cache_entry(cache, key)
    entry.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.rename(tmp, entry)
    except OSError:
        pass  # another build won the race: keep its entry
