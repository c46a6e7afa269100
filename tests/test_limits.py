"""Real limits, not mocks: a file size limit (RLIMIT_FSIZE), a full disk and a read-only one (small
tmpfs mounts), a path through a file, and SIGINT / SIGTERM at several points of a bake that takes
seconds. Each ends in exit 1 with one line naming the path and the cause (130 / 143 for the
signals, within a second), and leaves nothing behind: no temporary file, no folder the command
made, no stage folder, no process."""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from envbake.build import STAGE_PREFIX

from .conftest import SAMPLE_HDRI, run_cli


def _one_error_line(proc, *parts: str) -> str:
    """The stderr of a failed command: exactly one line, 'envbake: error: ...' holding `parts`."""
    lines = [line for line in proc.stderr.strip().splitlines() if not line.startswith("envbake: warning: ")]
    assert proc.returncode == 1, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("envbake: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


def _leftovers(folder: Path) -> list[str]:
    """Temporary files and stage folders anywhere under `folder`."""
    return sorted(str(p) for p in folder.rglob("*") if ".tmp" in p.name or p.name.startswith(STAGE_PREFIX))


# ---------------------------------------------------------------------------------------------
# A file size limit: SIGXFSZ ignored, so the write that crosses it fails with EFBIG


def _limit_file_size(limit: int):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # kept across exec: writes fail instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def _run_limited(limit: int, *args, cwd):
    return subprocess.run([sys.executable, "-m", "envbake", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, preexec_fn=_limit_file_size(limit))


def test_a_file_size_limit_is_one_line_and_leaves_nothing(tmp_path):
    # a 64² cube with mips: 262 kB, over the 100 kB limit
    proc = _run_limited(100_000, "cubemap", SAMPLE_HDRI, "--size", 64, "-o", "out/sky.ktx2", cwd=tmp_path)
    _one_error_line(proc, "out/sky.ktx2: cannot write: File too large")
    assert list(tmp_path.iterdir()) == []  # out/ was made by the command: gone too


@pytest.mark.slow
def test_a_failure_after_the_first_file_takes_back_the_files_and_the_folder(tmp_path):
    # prefilter --size 16: specular.ktx2 (16 kB) is in place before irradiance.ktx2 (49 kB) fails
    proc = _run_limited(30_000, "prefilter", SAMPLE_HDRI, "--size", 16, "-o", "ibl", cwd=tmp_path)
    _one_error_line(proc, "ibl/irradiance.ktx2: cannot write: File too large")
    assert list(tmp_path.iterdir()) == []
    # in a folder that was there before: the folder stays, the finished specular.ktx2 goes
    (tmp_path / "ibl").mkdir()
    (tmp_path / "ibl" / "notes.txt").write_text("mine")
    proc = _run_limited(30_000, "prefilter", SAMPLE_HDRI, "--size", 16, "-o", "ibl", cwd=tmp_path)
    _one_error_line(proc, "File too large")
    assert [p.name for p in (tmp_path / "ibl").iterdir()] == ["notes.txt"]


# ---------------------------------------------------------------------------------------------
# Small tmpfs mounts: a full disk, a read-only one


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs at tmp_path/disk (unmounted afterwards)."""
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs")
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"needs root to mount a tmpfs (mount: {mounted.stderr.strip()})")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


@pytest.mark.slow
def test_an_uncompressed_output_larger_than_the_free_space_is_refused_before_writing(small_disk):
    # a 256² rgba16f cube with mips: 4.2 MB on a 2 MB disk
    proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 256, "-o", small_disk / "sky.ktx2")
    line = _one_error_line(proc, f"{small_disk}/sky.ktx2: cannot write: no space left on device: needs 4.0 MiB, ")
    assert line.endswith(" free")
    # prefilter made its output folder, then found no room: the folder goes (it stayed before)
    proc = run_cli("prefilter", SAMPLE_HDRI, "--size", 512, "-o", small_disk / "ibl")
    _one_error_line(proc, f"{small_disk}/ibl/specular.ktx2: cannot write: no space left on device")
    assert list(small_disk.iterdir()) == []


@pytest.mark.slow
def test_a_nearly_full_disk_is_one_line_and_leaves_nothing(small_disk):
    filler = small_disk / "filler"
    with contextlib.suppress(OSError), open(filler, "wb") as f:  # fill it, then give 8 kB back
        while True:
            f.write(b"\1" * 65536)
    os.truncate(filler, filler.stat().st_size - 8192)
    # compressed KTX2: refused once its size is known; EXR: refused unless its texels fit
    # uncompressed (OpenImageIO's tiled EXR writer hangs on a full disk)
    for args, out in ((("--zstd", 3), "out/sky.ktx2"), (("--container", "exr"), "out/sky.exr")):
        proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 64, *args, "-o", small_disk / out)
        _one_error_line(proc, f"{small_disk / out}: cannot write: no space left on device: needs ", "kiB free")
        assert [p.name for p in small_disk.iterdir()] == ["filler"]
    # Radiance faces (three): no size up front, the write itself fails
    proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 64, "--preset", "three", "-o", small_disk / "three")
    _one_error_line(proc, f"{small_disk}/three/px.hdr: cannot write a Radiance HDR file: ")
    assert [p.name for p in small_disk.iterdir()] == ["filler"]


def test_a_read_only_disk_is_one_line_and_leaves_nothing(small_disk):
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 8, "-o", small_disk / "sky.ktx2")
    _one_error_line(proc, f"{small_disk}/sky.ktx2: cannot write: Read-only file system")
    proc = run_cli("lut", "--size", 16, "-o", small_disk / "sub" / "lut.ktx2")
    _one_error_line(proc, f"{small_disk}/sub/lut.ktx2: cannot write: {small_disk}/sub: Read-only file system")
    assert list(small_disk.iterdir()) == []


def test_a_folder_no_one_may_write_to_is_one_line_and_leaves_nothing(tmp_path):
    """chmod does not stop root; the immutable flag does (EPERM)."""
    import shutil

    if shutil.which("chattr") is None or os.geteuid() != 0:
        pytest.skip("needs chattr (e2fsprogs) and root to make a folder immutable")
    locked = tmp_path / "locked"
    locked.mkdir()
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
        pytest.skip("needs chattr +i, which this file system refuses (tmpfs); ext4 takes it")
    try:
        proc = run_cli("lut", "--size", 16, "-o", locked / "lut.ktx2")
        _one_error_line(proc, f"{locked}/lut.ktx2: cannot write: Operation not permitted")
        proc = run_cli("lut", "--size", 16, "-o", locked / "sub" / "lut.ktx2")
        _one_error_line(proc, f"{locked}/sub/lut.ktx2: cannot write: {locked}/sub: Operation not permitted")
        assert list(locked.iterdir()) == []
    finally:
        subprocess.run(["chattr", "-i", str(locked)], check=False)


@pytest.mark.slow
def test_a_path_through_a_file_is_one_line_and_leaves_nothing(tmp_path):
    (tmp_path / "notes").write_text("a file")
    proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 8, "-o", "notes/deeper/sky.ktx2", cwd=tmp_path)
    _one_error_line(proc, "notes/deeper/sky.ktx2: cannot write: notes is a file, not a folder")
    proc = run_cli("cubemap", SAMPLE_HDRI, "--size", 8, "-o", "notes/sky.ktx2", cwd=tmp_path)
    _one_error_line(proc, "notes/sky.ktx2: cannot write: notes is a file, not a folder")
    proc = run_cli("prefilter", SAMPLE_HDRI, "--size", 8, "-o", "notes/ibl", cwd=tmp_path)
    _one_error_line(proc, "notes/ibl/specular.ktx2: cannot write: notes is a file, not a folder")
    assert [p.name for p in tmp_path.iterdir()] == ["notes"]


# ---------------------------------------------------------------------------------------------
# SIGINT and SIGTERM


@pytest.fixture(scope="module")
def big_hdri(tmp_path_factory) -> Path:
    """An 8192 x 4096 HDRI (RLE, 57 MB): a prefilter of it takes a few seconds, one second of
    them reading it."""
    import numpy as np
    import OpenImageIO as oiio

    path = tmp_path_factory.mktemp("big") / "big.exr"
    w, h = 8192, 4096
    x = np.linspace(0, 1, w, dtype=np.float32)
    y = np.linspace(0, 1, h, dtype=np.float32)[:, None]
    img = np.empty((h, w, 3), np.float16)
    img[..., 0], img[..., 1], img[..., 2] = x, y, (x * 7 % 1) * (y * 5 % 1)
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(w, h, 3, oiio.HALF)
    spec.attribute("compression", "rle")
    assert out.open(str(path), spec) and out.write_image(img) and out.close()
    return path


def _open_files(pid: int) -> set[str]:
    with contextlib.suppress(OSError):
        return {os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")}
    return set()


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError, ValueError, IndexError):
                ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie no longer runs: its parent (init) has yet to reap it


def _interrupt(cmd: list, cwd: Path, signum: int, ready, timeout: float = 120.0):
    """Start `cmd`, send `signum` once ready(pid) holds, and return (proc, stderr, seconds from the
    signal to the exit, the pids of the processes it had started still running 1 s after its exit)."""
    proc = subprocess.Popen([sys.executable, "-m", "envbake", *map(str, cmd)], cwd=cwd, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen: set[int] = set()
    end = time.monotonic() + timeout
    try:
        while not ready(proc.pid):
            seen |= _descendants(proc.pid)
            assert proc.poll() is None, f"ended before the signal: {proc.stderr.read()}"
            assert time.monotonic() < end, "never got to the point to interrupt"
            time.sleep(0.01)
        seen |= _descendants(proc.pid)
        sent = time.monotonic()
        proc.send_signal(signum)
        proc.wait(timeout=30)  # a hang guard only; the time is reported
        stopped = time.monotonic() - sent
        assert seen or cmd[0] != "build", "no worker seen"
        # before reading stderr: an orphan holding it open would keep the read waiting until it ends
        end = time.monotonic() + 1.0
        while any(_alive(p) for p in seen) and time.monotonic() < end:
            time.sleep(0.02)
        orphans = [p for p in seen if _alive(p)]
        for pid in orphans:
            os.kill(pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, proc.stderr.read(), stopped, orphans


def _report(what: str, signum: int, seconds: float) -> None:
    print(f"\n{what}: {signal.Signals(signum).name} stopped it in {seconds:.2f} s")


def _check_stopped(proc, err: str, signum: int, stopped: float, orphans: list[int]):
    assert proc.returncode == 128 + signum, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("envbake: interrupted"), err
    assert stopped < 3.0, f"took {stopped:.2f} s to stop"  # a hang guard, not a speed test
    assert not orphans, "processes left running"


def _after(seconds: float, condition):
    """ready(pid): `condition(pid)` has held for `seconds`."""
    since = []

    def ready(pid):
        if not condition(pid):
            since.clear()
            return False
        since.append(since[0] if since else time.monotonic())
        return time.monotonic() - since[0] >= seconds
    return ready


def _temps_open(pid: int) -> list[str]:
    return [f for f in _open_files(pid) if ".tmp" in os.path.basename(f)]


CASES = {
    # (command, when to send the signal)
    "reading": (["prefilter", "{src}", "-o", "out/ibl"], lambda src: _after(0.1, lambda pid: src in _open_files(pid))),
    "device": (["prefilter", "{src}", "-o", "out/ibl"],  # the source read and closed, no output opened yet
               lambda src: _after(0.5, lambda pid: bool(_open_files(pid)) and src not in _open_files(pid)
                                  and not _temps_open(pid))),
    "encoding an EXR": (["cubemap", "{src}", "--size", 1024, "--format", "rgba32f", "--container", "exr",
                         "-o", "out/sky.exr"], lambda src: _after(0.3, lambda pid: bool(_temps_open(pid)))),
    "streaming a KTX2": (["cubemap", "{src}", "--size", 1024, "-o", "out/sky.ktx2"],  # level 0 faces as they bake
                         lambda src: _after(0.1, lambda pid: bool(_temps_open(pid)))),
}


@pytest.mark.slow
@pytest.mark.parametrize("case, signum", [("reading", signal.SIGINT), ("device", signal.SIGTERM),
                                          ("encoding an EXR", signal.SIGINT), ("streaming a KTX2", signal.SIGTERM)])
def test_a_signal_stops_a_bake_at_once_and_leaves_nothing(tmp_path, big_hdri, case, signum):
    args, when = CASES[case]
    src = os.path.realpath(big_hdri)
    proc, err, stopped, orphans = _interrupt([a.format(src=src) if isinstance(a, str) else a for a in args],
                                             tmp_path, signum, when(src))
    _report(case, signum, stopped)
    _check_stopped(proc, err, signum, stopped, orphans)
    assert list(tmp_path.iterdir()) == []  # out/ was the command's: gone with what was in it


BIG_BUILD = """
[[bake]]
kind = "prefilter"
inputs = "hdri/*.exr"
output = "out/{stem}_ibl"
"""


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_build_and_its_workers_at_once(tmp_path, big_hdri, signum):
    (tmp_path / "hdri").mkdir()
    for name in ("a", "b"):
        os.link(big_hdri, tmp_path / "hdri" / f"{name}.exr")
    (tmp_path / "envbake.toml").write_text(BIG_BUILD)
    inputs = {str(tmp_path / "hdri" / f"{name}.exr") for name in ("a", "b")}

    def both_reading(pid):  # each worker has its input open
        return inputs <= set().union(*(_open_files(child) for child in _descendants(pid)))

    proc, err, stopped, orphans = _interrupt(["build", "-j", 2], tmp_path, signum, _after(0.1, both_reading))
    _report("build -j 2, both workers reading", signum, stopped)
    _check_stopped(proc, err, signum, stopped, orphans)
    assert "finished outputs are kept" in err
    assert _leftovers(tmp_path) == []
    assert not (tmp_path / "out").exists()  # made for the stage folders, left empty: gone


def test_a_build_killed_outright_leaves_no_worker_baking_on(tmp_path, big_hdri):
    (tmp_path / "hdri").mkdir()
    os.link(big_hdri, tmp_path / "hdri" / "a.exr")
    (tmp_path / "envbake.toml").write_text(BIG_BUILD)
    source = str(tmp_path / "hdri" / "a.exr")

    def reading(pid):
        return any(source in _open_files(child) for child in _descendants(pid))

    proc, err, stopped, orphans = _interrupt(["build", "-j", 1], tmp_path, signal.SIGKILL, _after(0.1, reading))
    assert proc.returncode == -signal.SIGKILL
    # PR_SET_PDEATHSIG: the kernel kills the worker with its build (its bake alone takes seconds more)
    assert not orphans, "a worker bakes on as an orphan"
