"""fileio: atomic writes, so a crash or a bad encode never leaves a half-written output.

Every output is written to a temporary file beside its target, synced, and renamed onto it:
StreamedFile in pieces that are synced while the caller makes the next, write_bytes through it in
one go, atomic_path for writers that want a path.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
from pathlib import Path


def _temp_beside(target: Path) -> tuple[int, str]:
    target.parent.mkdir(parents=True, exist_ok=True)
    return tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp" + target.suffix)


def _install(tmp: str, target: Path) -> None:
    os.chmod(tmp, 0o644)  # mkstemp makes it 0600; an output is an ordinary file
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_path(target):
    """Yield a temporary path beside `target`, for writers that take a path (OpenImageIO); once
    the block succeeds the file is synced and renamed onto `target`, else removed."""
    target = Path(target)
    fd, tmp = _temp_beside(target)
    os.close(fd)
    try:
        yield Path(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _install(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_bytes(target, data) -> Path:
    """Write `data` (bytes, or a list of bytes-like chunks written in order) to `target` atomically;
    big chunks go out as they are, without a joined copy."""
    with StreamedFile(target) as file:
        offset = 0
        for chunk in data if isinstance(data, (list, tuple)) else [data]:
            offset = file.put(offset, chunk)
        return file.commit()


def write_json(target, obj) -> Path:
    return write_bytes(target, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


class StreamedFile:
    """An atomic write in pieces. put(offset, data) writes a piece of a temporary file beside
    `target`, and a thread syncs it to disk while the caller goes on; commit() syncs the rest and
    renames the file onto `target`. So the sync overlaps the work that makes the pieces: on the
    bench machine's disk a sync costs 1.2 ms per MB, 0.08 s of a cube-map bake's 67 MB. Leaving
    the `with` block without commit() (an error) removes the temporary file.

        with StreamedFile("sky.ktx2") as file:
            file.put(4096, first_piece)
            ...
            file.put(0, header)
            file.commit()
    """

    def __init__(self, target):
        self.target = Path(target)
        self._fd, self._tmp = _temp_beside(self.target)
        self._pieces: list[tuple[int, int]] = []
        self._unsynced = self._stopping = False
        self._error: OSError | None = None
        self._wake = threading.Condition()
        self._syncer = threading.Thread(target=self._sync_loop, name="envbake-sync", daemon=True)
        self._syncer.start()

    def put(self, offset: int, data) -> int:
        """Write `data` at `offset`; returns where it ends."""
        view = memoryview(data).cast("B")
        start = offset
        while view:
            written = os.pwrite(self._fd, view, offset)
            view, offset = view[written:], offset + written
        self._pieces.append((start, offset))
        with self._wake:
            self._unsynced = True
            self._wake.notify()
        return offset

    def holds(self, offset: int, length: int) -> bool:
        """Whether put() has written all of [offset, offset + length)."""
        end = offset + length
        for start, stop in sorted(self._pieces):
            if start <= offset < stop:
                offset = stop
        return offset >= end

    def commit(self) -> Path:
        self._stop()
        if self._error is not None:
            raise self._error
        os.fsync(self._fd)
        self._close()
        _install(self._tmp, self.target)
        self._tmp = None
        return self.target

    def _sync_loop(self) -> None:
        while True:
            with self._wake:
                while not self._unsynced and not self._stopping:
                    self._wake.wait()
                if not self._unsynced:
                    return
                self._unsynced = False
            try:
                os.fsync(self._fd)
            except OSError as exc:  # commit() raises it
                self._error = exc
                return

    def _stop(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._syncer.join()

    def _close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "StreamedFile":
        return self

    def __exit__(self, *exc_info) -> None:
        if self._tmp is not None:  # not committed
            self._stop()
            with contextlib.suppress(OSError):
                self._close()
            with contextlib.suppress(OSError):
                os.unlink(self._tmp)
