"""Job keys (what a bake depends on) and the state file (what the last build wrote)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from .. import __version__
from .. import runtime  # numpy-free; it loads pyopencl only when a device is opened
from ..errors import EnvbakeError, InputError
from ..fileio import write_json
from .manifest import Job, written_by

STATE_FILE = ".envbake-build.json"
STATE_VERSION = 1


def compute_keys(root: Path, jobs: list[Job], device_identity=None) -> None:
    """Each job's key; a job whose input cannot be read fails here, naming the file.
    `device_identity(spec)` names the device the bakes will run on (a cluster asks its workers)."""
    kernels = kernel_sources_hash()
    device_identity = device_identity or runtime.device_identity
    devices: dict[str | None, dict] = {}
    contents: dict[str, str] = {}
    for job in jobs:
        if job.status == "failed":
            continue
        try:
            hashes = []
            for rel in job.inputs:
                if rel not in contents:
                    contents[rel] = _input_hash(root / rel, rel)
                hashes.append([rel, contents[rel]])
            spec = getattr(job.options, "device", None)
            if spec not in devices:
                devices[spec] = device_identity(spec)  # outputs are byte-identical per device
        except EnvbakeError as exc:
            job.status, job.error = "failed", str(exc)
            continue
        options = {k: v for k, v in dataclasses.asdict(job.options).items()
                   if k not in ("device", "max_memory")}  # neither changes the output's bytes
        payload = {"envbake": __version__, "kernels": kernels, "device": devices[spec], "kind": job.kind,
                   "options": options, "inputs": hashes, "output": job.output}
        job.key = hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def kernel_sources_hash() -> str:
    """sha256 over every file of envbake.runtime.kernel_dir(), names and contents."""
    h = hashlib.sha256()
    for path in sorted(runtime.kernel_dir().iterdir()):
        if path.is_file() and path.suffix in (".cl", ".h"):
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _input_hash(path: Path, rel: str) -> str:
    if not path.exists():
        raise InputError(rel, "no such file")
    if path.is_dir():
        raise InputError(rel, "is a folder, not an input file")
    if not path.is_file():  # a device or a pipe: its hash might never end
        raise InputError(rel, "is not a regular file")
    try:
        return sha256(path)
    except OSError as exc:
        raise InputError(rel, f"cannot read: {exc.strerror}") from None


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class State:
    """The state file: output -> {key, outputs: {path: sha256}}. Saved atomically after every job,
    merged with what is on disk so builds of other manifests in the same folder keep their entries."""

    def __init__(self, path: Path):
        self.path = path
        self.entries = self._load()
        self.changed: dict[str, dict] = {}

    def _load(self) -> dict:
        """The file's entries. A missing or unreadable file, another version, or a damaged entry
        holds nothing (those jobs re-bake); so does an entry listing a file its output could not
        have written, since a re-bake deletes the listed files it no longer writes."""
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):  # ValueError: not JSON, or not UTF-8
            return {}
        if not isinstance(data, dict) or data.get("version") != STATE_VERSION or not isinstance(data.get("outputs"), dict):
            return {}
        # Only the two fields save() writes: anything else in an entry would be written back as it is.
        return {output: {"key": entry["key"], "outputs": entry["outputs"]}
                for output, entry in data["outputs"].items() if self._valid(output, entry)}

    def _valid(self, output: str, entry) -> bool:
        """Whether `entry` is {key: str, outputs: {path: sha256}} as save() writes it, each path the
        output itself, its sidecar or a file inside it (a prefilter folder)."""
        if not (isinstance(entry, dict) and isinstance(entry.get("key"), str) and isinstance(entry.get("outputs"), dict)):
            return False
        root = self.path.parent
        return all(isinstance(digest, str) and written_by(root / output, root / rel)
                   for rel, digest in entry["outputs"].items())

    def intact(self, root: Path, job: Job) -> bool:
        entry = self.entries.get(job.output)
        if not entry or entry.get("key") != job.key or not entry.get("outputs"):
            return False
        for rel, digest in entry["outputs"].items():
            if not (root / rel).is_file() or sha256(root / rel) != digest:
                return False
        return True

    def outputs(self, output: str) -> dict:
        return self.entries.get(output, {}).get("outputs", {})

    def set(self, output: str, key: str, outputs: dict):
        self.entries[output] = self.changed[output] = {"key": key, "outputs": outputs}

    def save(self):
        merged = {**self._load(), **self.changed}
        write_json(self.path, {"version": STATE_VERSION, "envbake_version": __version__, "outputs": merged})
