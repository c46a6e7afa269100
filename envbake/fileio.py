"""fileio: atomic writes, so a crash or a bad encode never leaves a half-written output.

Every output is written to a temporary file beside its target, synced, and renamed onto it:
StreamedFile in pieces that are synced while the caller makes the next, write_bytes through it in
one go, atomic_path for writers that want a path. Big pieces whose memory lines up with their place
in the file (StreamedFile.buffer makes such arrays) go to the disk directly (O_DIRECT), past the
page cache: no copy into it, and nothing of theirs left for the final sync.

Failures leave nothing: a write the file system refuses (no space, read-only, no permission, a
path component that is a file, an I/O error) raises OutputError, one line naming the output and
the cause, and removes the temporary file. Inside undo_on_failure() (what a command runs in) a
failure also removes the outputs the command had already renamed into place and the folders it
made. abort() does the same from another thread, for a signal that stops the process: temporary
files and folders in flight (build's stage folders too, with track_temp) are removed, and blocks
under no_abort() (renames into place) finish first.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
from pathlib import Path

from .errors import EnvbakeError

DIRECT_ALIGN = 4096  # a page: direct ranges never share one with the buffered writes around them
DIRECT_MIN = 1 << 20  # smaller pieces go through the page cache


class OutputError(EnvbakeError, OSError):
    """The file system refused an output: the message names the output and the cause. Also an
    OSError, so that code which gets by without a write (a cache) still catches it as before."""

    def __init__(self, target, cause: str):
        super().__init__(f"{target}: cannot write: {cause}")


def os_error_text(exc: OSError, path=None) -> str:
    """One line for an OSError: the path (`path`, else the error's own) and the system's reason."""
    where = path if path is not None else exc.filename
    if where is not None and exc.filename2 is not None and path is None:
        where = f"{where} -> {exc.filename2}"
    cause = exc.strerror or str(exc) or type(exc).__name__
    return f"{where}: {cause}" if where is not None else cause


# What abort() removes, and what a failure inside undo_on_failure() takes back. One lock orders
# them with the writes: abort() takes it and never lets go (the process exits), so no temporary
# file appears and no rename happens after it has looked.
_lock = threading.RLock()
_temps: set[str] = set()  # temporary files and folders in flight
_undo: list[tuple[str, str]] | None = None  # ("file" | "folder", path) made by the running command
_on_abort: list = []  # callables, run first by abort() (build: stop the worker processes)
_made: list[str] = []  # every folder make_folders made: abort() removes those left empty


def track_temp(path) -> None:
    """Have abort() remove `path` (a temporary file or folder) if it still exists then."""
    with _lock:
        _temps.add(str(path))


def on_abort(callback):
    """Run `callback()` first when abort() runs; returns a function that takes it off again."""
    with _lock:
        _on_abort.append(callback)
    return lambda: _on_abort.remove(callback) if callback in _on_abort else None


@contextlib.contextmanager
def no_abort():
    """A block that abort() waits for (renames into place, so that a job's files are moved together)."""
    with _lock:
        yield


def _record(kind: str, path) -> None:
    if _undo is not None:
        _undo.append((kind, str(path)))


def make_folders(folder: Path, target) -> None:
    """Make `folder` and its missing parents (each one recorded for undo); a component that is a
    file is an OutputError naming `target` and the component."""
    folder = Path(folder)
    missing = []
    probe = folder
    while not probe.is_dir():
        if probe.exists() or probe.is_symlink():
            raise OutputError(target, f"{probe} is a file, not a folder")
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    for path in reversed(missing):
        with _lock:
            try:
                os.mkdir(path)
            except FileExistsError:
                if not path.is_dir():
                    raise OutputError(target, f"{path} is a file, not a folder") from None
                continue
            except OSError as exc:
                raise OutputError(target, os_error_text(exc, path)) from None
            _record("folder", path)
            _made.append(str(path))


def free_bytes(folder: Path) -> int:
    """Bytes this process may still write on `folder`'s file system (root may use the blocks
    ext4 keeps back for it)."""
    probe = Path(folder)
    while not probe.is_dir() and probe.parent != probe:
        probe = probe.parent
    st = os.statvfs(probe)
    return (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def _bytes(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def check_space(target, size: int) -> None:
    """Refuse (OutputError) before writing `size` bytes to `target` when its disk has less free."""
    target = Path(target)
    try:
        free = free_bytes(target.parent)
    except OSError:  # a file system that cannot say: the write itself will tell
        return
    if size > free:
        raise OutputError(target, f"no space left on device: needs {_bytes(size)}, {_bytes(free)} free")


def _temp_beside(target: Path) -> tuple[int, str]:
    make_folders(target.parent, target)
    with _lock:
        try:
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp" + target.suffix)
        except OSError as exc:
            raise OutputError(target, exc.strerror or str(exc)) from None
        _temps.add(tmp)
    return fd, tmp


def _install(tmp: str, target: Path) -> None:
    with _lock:
        try:
            os.chmod(tmp, 0o644)  # mkstemp makes it 0600; an output is an ordinary file
            os.replace(tmp, target)
        except OSError as exc:
            raise OutputError(target, exc.strerror or str(exc)) from None
        _temps.discard(tmp)
        _record("file", target)


def _remove_temp(tmp: str) -> None:
    with _lock:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _temps.discard(tmp)


def _take_back(undo: list[tuple[str, str]]) -> None:
    """Remove what a failed command made, newest first: its outputs, then its (now empty) folders."""
    for kind, path in reversed(undo):
        with contextlib.suppress(OSError):
            if kind == "file":
                os.unlink(path)
            else:
                os.rmdir(path)  # only if empty: never what someone else put there


@contextlib.contextmanager
def undo_on_failure():
    """A command's writes: if the block raises (or abort() stops it), the outputs it renamed into
    place and the folders it made are removed again, so a failed command leaves none of its outputs."""
    global _undo
    if _undo is not None:  # already inside one
        yield
        return
    with _lock:
        _undo = []
    try:
        yield
    except BaseException:
        with _lock:
            _take_back(_undo)
        raise
    finally:
        with _lock:
            _undo = None


def abort() -> None:
    """Stop writing for good (the caller exits next): run the on_abort callbacks, remove every
    temporary file and folder in flight and, inside undo_on_failure(), what the command made.
    The lock stays held, so the threads still baking cannot write anything more."""
    import shutil

    _lock.acquire()
    for callback in list(_on_abort):
        with contextlib.suppress(Exception):
            callback()
    for path in list(_temps):
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(path)
    if _undo is not None:
        _take_back(_undo)
    for folder in reversed(_made):  # build's output folders that no finished job filled
        with contextlib.suppress(OSError):
            os.rmdir(folder)


@contextlib.contextmanager
def atomic_path(target):
    """Yield a temporary path beside `target`, for writers that take a path (OpenImageIO); once
    the block succeeds the file is synced and renamed onto `target`, else removed."""
    target = Path(target)
    fd, tmp = _temp_beside(target)
    os.close(fd)
    try:
        yield Path(tmp)
        try:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise OutputError(target, exc.strerror or str(exc)) from None
        _install(tmp, target)
    except BaseException:
        _remove_temp(tmp)
        raise


def write_bytes(target, data) -> Path:
    """Write `data` (bytes, or a list of bytes-like chunks written in order) to `target` atomically;
    big chunks go out as they are, without a joined copy. A disk without room for it all is
    refused before anything is written."""
    chunks = data if isinstance(data, (list, tuple)) else [data]
    with StreamedFile(target, size=sum(memoryview(c).nbytes for c in chunks)) as file:
        offset = 0
        for chunk in chunks:
            offset = file.put(offset, chunk)
        return file.commit()


def write_json(target, obj) -> Path:
    """Write `obj` as JSON atomically. NaN and Inf are not JSON (Python would write them as bare
    words few readers take): they are refused before anything is written."""
    try:
        text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False)
    except ValueError as exc:
        raise EnvbakeError(f"internal: {target}: refusing to write a NaN or Inf into JSON ({exc})") from None
    return write_bytes(target, (text + "\n").encode())


def refuse_inputs(outputs, inputs) -> None:
    """Raise OptionError if one of `outputs` is one of `inputs`: the same path once symlinks are
    followed, or the same file through a hard link. A bake never writes over its own source."""
    from .errors import OptionError

    seen = {}
    for path in inputs:
        for key in identities(path):
            seen.setdefault(key, path)
    for path in outputs:
        for key in identities(path):
            if key in seen:
                raise OptionError(f"{path}: is the input {seen[key]}; refusing to write over it "
                                  "(choose another output)")


def identities(path) -> list:
    """What makes two paths the same file: the resolved path, and (device, inode) if it exists."""
    keys = [os.path.realpath(path)]
    with contextlib.suppress(OSError, ValueError):
        st = os.stat(path)
        keys.append((st.st_dev, st.st_ino))
    return keys


def _pwrite(fd: int, view, offset: int) -> None:
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


def _address(view, skip: int) -> int:
    """Where byte `skip` of `view` sits in memory."""
    import numpy as np

    return np.frombuffer(view, np.uint8).ctypes.data + skip


class StreamedFile:
    """An atomic write in pieces. put(offset, data) writes a piece of a temporary file beside
    `target`, and a thread syncs it to disk while the caller goes on; commit() syncs the rest and
    renames the file onto `target`. So the sync overlaps the work that makes the pieces, instead of
    waiting for the disk at the end. Leaving
    the `with` block without commit() (an error) removes the temporary file. A piece made in
    buffer(shape, dtype, offset) goes to the disk directly where the file system allows it.

        with StreamedFile("sky.ktx2") as file:
            file.put(4096, first_piece)
            ...
            file.put(0, header)
            file.commit()
    """

    def __init__(self, target, size: int | None = None):
        """`size`: the file's bytes where known up front; a disk with less free is refused here."""
        self.target = Path(target)
        if size is not None:
            check_space(self.target, size)
        self._fd, self._tmp = _temp_beside(self.target)
        self._direct_fd: int | None = None  # opened on the first direct write; -1 where refused
        self.direct_bytes = 0  # written past the page cache
        self._pieces: list[tuple[int, int]] = []
        self._unsynced = self._stopping = False
        self._error: OSError | None = None
        self._wake = threading.Condition()
        self._syncer = threading.Thread(target=self._sync_loop, name="envbake-sync", daemon=True)
        self._syncer.start()

    @staticmethod
    def buffer(shape, dtype, offset: int):
        """An empty array for the piece that will go at `offset`, placed in memory so that put()
        can write it directly (its pages line up with the file's)."""
        import numpy as np

        dtype = np.dtype(dtype)
        nbytes = int(np.prod(shape)) * dtype.itemsize
        raw = np.empty(nbytes + DIRECT_ALIGN, np.uint8)
        start = (offset - raw.ctypes.data) % DIRECT_ALIGN
        if start % dtype.itemsize:  # an offset the dtype cannot sit at: an ordinary array
            start = (-raw.ctypes.data) % dtype.itemsize
        return raw[start:start + nbytes].view(dtype).reshape(shape)

    def put(self, offset: int, data) -> int:
        """Write `data` at `offset`; returns where it ends."""
        try:
            return self._put(offset, data)
        except OSError as exc:  # os.pwrite names no file
            raise OutputError(self.target, exc.strerror or str(exc)) from None

    def _put(self, offset: int, data) -> int:
        view = memoryview(data).cast("B")
        end = offset + len(view)
        first = -(-offset // DIRECT_ALIGN) * DIRECT_ALIGN  # the whole pages inside the piece
        last = end // DIRECT_ALIGN * DIRECT_ALIGN
        if last - first >= DIRECT_MIN and _address(view, first - offset) % DIRECT_ALIGN == 0 \
                and self._write_direct(view[first - offset:last - offset], first):
            _pwrite(self._fd, view[:first - offset], offset)
            _pwrite(self._fd, view[last - offset:], last)
        else:
            _pwrite(self._fd, view, offset)
        self._pieces.append((offset, end))
        with self._wake:
            self._unsynced = True
            self._wake.notify()
        return end

    def _write_direct(self, view, offset: int) -> bool:
        """Write whole pages past the page cache; False (nothing lost) where the system or the
        file system refuses it, and the caller writes them as usual."""
        if self._direct_fd is None:
            try:
                self._direct_fd = os.open(self._tmp, os.O_WRONLY | os.O_DIRECT)
            except (AttributeError, OSError):  # no O_DIRECT (macOS), or a file system without it (tmpfs)
                self._direct_fd = -1
        if self._direct_fd < 0:
            return False
        try:
            _pwrite(self._direct_fd, view, offset)
        except OSError:  # e.g. EINVAL: the device wants a larger alignment
            return False
        self.direct_bytes += len(view)
        return True

    def holds(self, offset: int, length: int) -> bool:
        """Whether put() has written all of [offset, offset + length)."""
        end = offset + length
        for start, stop in sorted(self._pieces):
            if start <= offset < stop:
                offset = stop
        return offset >= end

    def commit(self) -> Path:
        self._stop()
        try:
            if self._error is not None:
                raise self._error
            os.fsync(self._fd)
            self._close()
        except OSError as exc:
            raise OutputError(self.target, exc.strerror or str(exc)) from None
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
        if self._direct_fd is not None and self._direct_fd >= 0:
            os.close(self._direct_fd)
            self._direct_fd = None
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
            _remove_temp(self._tmp)
