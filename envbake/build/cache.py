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


def _entry_files(entry: Path, target: Path, unhashed: bool = False) -> dict[str, str | None]:
    """A cache entry's files {path relative to the output's folder: sha256}, checked: a shared cache
    is written by other machines, so an entry naming a file its job could not have written (../x,
    another output, an input) is damaged (ValueError), never copied. `unhashed`: digests may be
    None (a private cache's entries, publish_entry(hashed=False))."""
    files = json.loads((entry / "entry.json").read_text())["files"]
    if not isinstance(files, dict) or not all(isinstance(rel, str)
                                              and (isinstance(digest, str) or unhashed and digest is None)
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
    local pool takes its own workers' files: the entry is gone afterwards. Such an entry's files may
    come unhashed (a worker of `local:N` leaves that to this process, as the pool's workers do):
    they are hashed here once renamed."""
    t0 = time.perf_counter()
    entry = _cache_entry(cache, job.key)
    stage = new_stage(root, job)
    try:
        files = _entry_files(entry, root / job.output, unhashed=move)
        digests = {}
        for rel, digest in files.items():
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            if move and _rename(entry / "files" / rel, stage / rel):
                digests[rel] = digest or sha256(stage / rel)
                continue
            shutil.copyfile(entry / "files" / rel, stage / rel)
            digests[rel] = sha256(stage / rel)
            if digest is not None and digests[rel] != digest:
                raise ValueError(f"{rel} does not match its sha256")
        move_into_place(root, stage, job, previous)
        parent = (root / job.output).parent
        job.digests = {output_name(root, parent / rel): digest for rel, digest in digests.items()}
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
    into place as a whole; if another build stored the key first, theirs is kept. The copies'
    sha256 become the job's digests (the state file's), so the outputs are not hashed twice."""
    if keep_existing(cache, job.key, root / job.output):
        return
    cache.mkdir(parents=True, exist_ok=True)
    with no_abort():  # an interrupt removes it (fileio.abort)
        tmp = Path(tempfile.mkdtemp(dir=cache, prefix=".tmp-"))
        track_temp(tmp)
    try:
        parent = (root / job.output).parent
        names = {}
        for out in job.outputs:
            rel = names[out] = (root / out).relative_to(parent).as_posix()
            (tmp / "files" / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(root / out, tmp / "files" / rel)
        files = publish_entry(cache, job.key, job.kind, tmp)
        job.digests.update({out: files[rel] for out, rel in names.items()})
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


def publish_entry(cache: Path, key: str, kind: str, tmp: Path, hashed: bool = True) -> dict[str, str | None]:
    """Make the temp folder `tmp` (inside the cache, holding files/) the entry of `key`: write its
    entry.json, then rename it into place as a whole; if another build stored the key first, theirs
    is kept (the local pool and the cluster's workers both store this way). hashed=False: the
    files' digests are left None, for a cache private to one build whose client hashes them
    (copy_from_cache with move=True); no other build can take such an entry. Returns the files
    {path under files/: sha256 or None}."""
    files = {p.relative_to(tmp / "files").as_posix(): sha256(p) if hashed else None
             for p in sorted((tmp / "files").rglob("*")) if p.is_file()}
    write_json(tmp / "entry.json", {"key": key, "kind": kind, "envbake_version": __version__, "files": files})
    entry = _cache_entry(cache, key)
    entry.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.rename(tmp, entry)
    except OSError:
        pass  # another build won the race: keep its entry
    return files
