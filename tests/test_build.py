"""envbake build: incremental, byte-identical to the single commands, safe under kills and interrupts,
per-bake failures with --keep-going, and a shared cache that concurrent builds cannot corrupt."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import envbake
from envbake import build as eb, containers
from envbake.build import BuildOptions, ManifestError

from .conftest import ROOT, no_constant, run_cli
from .test_cubemap import write_image

CUBE_OBJ = """v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 7 3\nf 4 8 7\nf 1 5 8\nf 1 8 4\nf 2 3 7\nf 2 7 6
"""

CUBEMAP_BAKE = """[[bake]]
kind = "cubemap"
inputs = "hdri/*.exr"
output = "out/{stem}_cube.ktx2"
face_size = 16
"""


def _hdri(path: Path, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_image(path, (rng.random((32, 64, 3)) * 4 + 0.1).astype(np.float32))


def _project(root: Path, manifest: str, hdris=("a", "b")) -> Path:
    for i, name in enumerate(hdris):
        _hdri(root / "hdri" / f"{name}.exr", i)
    (root / "envbake.toml").write_text(manifest)
    return root / "envbake.toml"


def _statuses(result) -> dict[str, str]:
    return {job.output or job.inputs[0]: job.status for job in result.jobs}


def _tree(folder: Path) -> dict[str, str]:
    """Every file under folder -> sha256 (the state file aside)."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != eb.STATE_FILE}


def _no_partial_files(folder: Path):
    stray = [p for p in folder.rglob("*") if p.name.startswith(eb.STAGE_PREFIX) or ".tmp" in p.name]
    assert stray == [], stray


def _build_json(*args, cwd, env=None, check=None):
    proc = run_cli("build", "--json", *args, cwd=cwd, env=env, check=check)
    return proc, json.loads(proc.stdout) if proc.stdout.strip() else None


# ---------------------------------------------------------------------------------------------
# Manifest parsing (no OpenCL)


def test_manifest_errors_name_the_line(tmp_path):
    m = tmp_path / "envbake.toml"
    m.write_text(CUBEMAP_BAKE + '\n[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\noutput = "x.ktx2"\n'
                 'colour = 3\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:11: unknown option 'colour' for cubemap"):
        eb.plan(m)
    m.write_text('[[bake]]\nkind = "cubemap"\ninputs = "a.exr"\noutput = "x.ktx2"\nface_size = "big"\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:5: option 'face_size' must be int, not str"):
        eb.plan(m)
    m.write_text('\n[[bake]]\nkind = "cubemapp"\noutput = "x"\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:3: unknown kind 'cubemapp'"):
        eb.plan(m)
    m.write_text('jobs = 3\n[[bake]]\nkind = "lut"\noutput = "x"\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:1: unknown key 'jobs'"):
        eb.plan(m)
    m.write_text('[[bake]]\nkind = "cubemap"\ninputs = "a.exr"\noutput = "x.ktx2"\nface_size = 12\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:1: cubemap: --size must be a power of two"):
        eb.plan(m)
    m.write_text('[[bake]]\nkind = "cubemap"\ninputs = ["a.exr", "b.exr"]\noutput = "{colour}.ktx2"\n')
    with pytest.raises(ManifestError, match=r"envbake.toml:4: bad output pattern"):
        eb.plan(m)
    m.write_text('[[bake]]\nkind = "cubemap"\ninputs = ["a.exr", "b.exr"]\noutput = "same.ktx2"\n')
    with pytest.raises(ManifestError, match=r"output 'same.ktx2' is also written by the bake at line 1"):
        eb.plan(m)
    m.write_text('[[bake]\nkind = "lut"\n')
    with pytest.raises(ManifestError, match=r"not valid TOML.*line 1"):
        eb.plan(m)


def test_manifest_options_come_from_the_dataclass_fields(tmp_path):
    from envbake.cubemap import CubemapOptions
    from envbake.sdf import SdfOptions

    m = tmp_path / "envbake.toml"
    m.write_text('[[bake]]\nkind = "cubemap"\ninputs = ["x/a.exr", "x/b.exr"]\noutput = "o/{stem}.dds"\n'
                 'face_size = 32\nmips = false\nrotate = 90\nformat = "rgba32f"\n'
                 '[[bake]]\nkind = "sdf"\ninputs = "m.obj"\noutput = "o/{name}.ktx2"\nvoxel-size = 1\n')
    jobs = eb.plan(m, device="cpu")
    assert [(j.kind, j.inputs, j.output, j.line) for j in jobs] == [
        ("cubemap", ["x/a.exr"], "o/a.dds", 1), ("cubemap", ["x/b.exr"], "o/b.dds", 1),
        ("sdf", ["m.obj"], "o/m.obj.ktx2", 9)]
    assert jobs[0].options == CubemapOptions(face_size=32, mips=False, rotate=90.0, format="rgba32f", device="cpu")
    assert jobs[2].options == SdfOptions(voxel_size=1.0, device="cpu")
    assert isinstance(jobs[0].options.rotate, float)


def test_bad_manifest_exits_2_and_keep_going_fails_only_that_bake(tmp_path):
    _project(tmp_path, CUBEMAP_BAKE + '[[bake]]\nkind = "lut"\noutput = "out/lut.ktx2"\nsize = 16\n'
             'colour = "red"\n')
    proc = run_cli("build", cwd=tmp_path, check=2)
    names = ", ".join(f.name for f in dataclasses.fields(envbake.LutOptions))
    assert proc.stderr.strip() == f"envbake: error: envbake.toml:10: unknown option 'colour' for lut (options: {names})"
    assert not (tmp_path / "out").exists()
    proc, doc = _build_json("--dry-run", "not-there.toml", cwd=tmp_path, check=2)
    assert proc.stderr == "envbake: error: not-there.toml: no such file\n"
    assert doc == {"manifest": "not-there.toml", "exit_code": 2, "error": "not-there.toml: no such file", "jobs": []}


# ---------------------------------------------------------------------------------------------
# Incremental


@pytest.mark.slow
def test_second_run_bakes_nothing_and_changes_rebake_only_their_jobs(tmp_path):
    manifest = _project(tmp_path, CUBEMAP_BAKE + '[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\n'
                                                 'output = "out/{stem}_small.ktx2"\nface_size = 8\n')
    opts = BuildOptions(jobs=1)
    first = envbake.build(manifest, opts)
    assert _statuses(first) == {"out/a_cube.ktx2": "baked", "out/b_cube.ktx2": "baked",
                                "out/a_small.ktx2": "baked"}
    assert first.exit_code == 0
    files = _tree(tmp_path / "out")
    assert sorted(files) == ["a_cube.ktx2", "a_cube.ktx2.json", "a_small.ktx2", "a_small.ktx2.json",
                             "b_cube.ktx2", "b_cube.ktx2.json"]

    dry = envbake.build(manifest, BuildOptions(dry_run=True))
    assert set(_statuses(dry).values()) == {"skipped"}
    assert set(_statuses(envbake.build(manifest, opts)).values()) == {"skipped"}
    assert _tree(tmp_path / "out") == files

    _hdri(tmp_path / "hdri" / "b.exr", 7)  # new bytes for b only
    assert _statuses(envbake.build(manifest, BuildOptions(dry_run=True)))["out/b_cube.ktx2"] == "would-bake"
    assert _statuses(envbake.build(manifest, opts)) == {
        "out/a_cube.ktx2": "skipped", "out/b_cube.ktx2": "baked", "out/a_small.ktx2": "skipped"}
    now = _tree(tmp_path / "out")
    assert [k for k in files if files[k] != now[k]] == ["b_cube.ktx2", "b_cube.ktx2.json"]

    manifest.write_text(manifest.read_text().replace("face_size = 8", "face_size = 4"))  # one option
    (tmp_path / "out" / "a_cube.ktx2").write_bytes(b"damaged")  # and one output no longer intact
    assert _statuses(envbake.build(manifest, opts)) == {
        "out/a_cube.ktx2": "baked", "out/b_cube.ktx2": "skipped", "out/a_small.ktx2": "baked"}
    assert _tree(tmp_path / "out")["a_cube.ktx2"] == files["a_cube.ktx2"]
    forced = envbake.build(manifest, BuildOptions(jobs=1, force=True))
    assert set(_statuses(forced).values()) == {"baked"}
    _no_partial_files(tmp_path)


# ---------------------------------------------------------------------------------------------
# Byte-identical to the single commands


@pytest.mark.slow
def test_outputs_are_byte_identical_to_the_single_commands(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "box.obj").write_text(CUBE_OBJ)
    _project(tmp_path, CUBEMAP_BAKE + """
[[bake]]
kind = "prefilter"
inputs = "hdri/a.exr"
output = "out/{stem}_ibl"
face_size = 16
samples = 8
skybox = true

[[bake]]
kind = "sdf"
inputs = "meshes/*.obj"
output = "out/{stem}_sdf.ktx2"
resolution = 8

[[bake]]
kind = "cubemap"
inputs = "hdri/b.exr"
output = "out/{stem}_rot.dds"
face_size = 8
rotate = 30.0
format = "rgb9e5"

[[bake]]
kind = "lut"
output = "out/brdf_lut.ktx2"
size = 16
samples = 4
multiscatter = true
""")
    proc, doc = _build_json(cwd=tmp_path, check=0)
    assert doc["counts"] == {"baked": 6}
    assert [j["status"] for j in doc["jobs"]] == ["baked"] * 6
    assert doc["jobs"][2]["outputs"] == ["out/a_ibl/irradiance.ktx2", "out/a_ibl/manifest.json",
                                         "out/a_ibl/skybox.ktx2", "out/a_ibl/skybox.ktx2.json",
                                         "out/a_ibl/specular.ktx2"]
    ref = tmp_path / "ref"
    for args in (("cubemap", "hdri/a.exr", "-o", "ref/a_cube.ktx2", "--size", 16),
                 ("cubemap", "hdri/b.exr", "-o", "ref/b_cube.ktx2", "--size", 16),
                 ("prefilter", "hdri/a.exr", "-o", "ref/a_ibl", "--size", 16, "--samples", 8, "--skybox"),
                 ("sdf", "meshes/box.obj", "-o", "ref/box_sdf.ktx2", "--resolution", 8),
                 ("cubemap", "hdri/b.exr", "-o", "ref/b_rot.dds", "--size", 8, "--rotate", 30,
                  "--format", "rgb9e5"),
                 ("lut", "-o", "ref/brdf_lut.ktx2", "--size", 16, "--samples", 4, "--multiscatter")):
        run_cli(*args, "--quiet", cwd=tmp_path, check=0)
    built = _tree(tmp_path / "out")
    assert len(built) == 15 and built == _tree(ref)


# ---------------------------------------------------------------------------------------------
# Failures


@pytest.mark.slow
def test_keep_going_fails_each_bad_bake_with_a_clear_message(tmp_path):
    _project(tmp_path, """[[bake]]
kind = "cubemap"
inputs = ["hdri/a.exr", "hdri/missing.exr"]
output = "out/{stem}.ktx2"
face_size = 8

[[bake]]
kind = "cubemap"
inputs = "hdri/corrupt.exr"
output = "out/{stem}.ktx2"

[[bake]]
kind = "cubemap"
inputs = "hdri/b.exr"
output = "out/{stem}.ktx2"
face_sise = 8

[[bake]]
kind = "cubemap"
inputs = "hdri/b.exr"
output = "out/{stem}_ok.ktx2"
face_size = 8
""")
    (tmp_path / "hdri" / "corrupt.exr").write_bytes(b"\x76\x2f\x31\x01" + bytes(range(256)) * 4)
    write_image(tmp_path / "hdri" / "a.exr", np.full((32, 64, 3), -1.0, np.float32))  # a warning, not an error
    proc, doc = _build_json("--keep-going", "--jobs", 1, cwd=tmp_path, check=1)
    assert [(j["inputs"], j["status"]) for j in doc["jobs"]] == [
        (["hdri/a.exr"], "baked"), (["hdri/missing.exr"], "failed"), (["hdri/corrupt.exr"], "failed"),
        (["hdri/b.exr"], "failed"), (["hdri/b.exr"], "baked")]
    errors = [j["error"] for j in doc["jobs"]]
    assert errors[0] is None and "negative" in doc["jobs"][0]["warnings"][0]
    assert "envbake: warning: hdri/a.exr: replaced" in proc.stderr
    assert errors[1] == "hdri/missing.exr: no such file"
    assert errors[2].startswith("hdri/corrupt.exr: not a readable image")
    assert errors[3].startswith("envbake.toml:16: unknown option 'face_sise' for cubemap")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.ktx2", "a.ktx2.json", "b_ok.ktx2",
                                                                     "b_ok.ktx2.json"]
    _no_partial_files(tmp_path)

    # Without --keep-going: the missing input stops the build before anything else bakes.
    (tmp_path / "envbake.toml").write_text(
        '[[bake]]\nkind = "cubemap"\ninputs = ["hdri/missing.exr", "hdri/b.exr"]\noutput = "o2/{stem}.ktx2"\n'
        'face_size = 8\n')
    proc, doc = _build_json(cwd=tmp_path, check=1)
    assert [j["status"] for j in doc["jobs"]] == ["failed", "not-run"]
    assert not (tmp_path / "o2" / "b.ktx2").exists()
    # A corrupt input found while baking: jobs in flight finish, nothing new starts.
    (tmp_path / "envbake.toml").write_text(
        '[[bake]]\nkind = "cubemap"\ninputs = ["hdri/corrupt.exr", "hdri/a.exr", "hdri/b.exr"]\n'
        'output = "o3/{stem}.ktx2"\nface_size = 8\n')
    proc, doc = _build_json("--jobs", 1, cwd=tmp_path, check=1)
    assert [j["status"] for j in doc["jobs"]] == ["failed", "not-run", "not-run"]
    assert "hdri/corrupt.exr: not a readable image" in run_cli("build", "--jobs", 1, cwd=tmp_path).stdout


# ---------------------------------------------------------------------------------------------
# Interrupted builds


def _start_paused_build(root: Path, pause: Path, *args):
    pause.mkdir()
    env = dict(os.environ, **{eb.PAUSE_ENV: str(pause)})
    return subprocess.Popen([sys.executable, "-m", "envbake", "build", "--json", *map(str, args)],
                            cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)


def _wait_for(path: Path, proc, timeout=60.0) -> int:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.05)
    time.sleep(0.05)
    return int(path.read_text())


@pytest.mark.slow
def test_sigkill_of_a_worker_leaves_no_partial_file_and_the_next_run_completes(tmp_path):
    _project(tmp_path, CUBEMAP_BAKE)
    pause = tmp_path / "pause"
    proc = _start_paused_build(tmp_path, pause, "--jobs", 1, "--keep-going")
    worker = _wait_for(pause / "a_cube.ktx2.paused", proc)  # a's outputs are staged, not yet in place
    assert worker != proc.pid
    os.kill(worker, signal.SIGKILL)
    _wait_for(pause / "b_cube.ktx2.paused", proc)  # a replacement worker bakes b
    (pause / "b_cube.ktx2.go").touch()
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    jobs = json.loads(out)["jobs"]
    assert [j["status"] for j in jobs] == ["failed", "baked"]
    assert jobs[0]["error"] == "hdri/a.exr: worker process died (signal 9)"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["b_cube.ktx2", "b_cube.ktx2.json"]
    _no_partial_files(tmp_path)

    proc, doc = _build_json(cwd=tmp_path, check=0)
    assert [j["status"] for j in doc["jobs"]] == ["baked", "skipped"]
    ref = tmp_path / "ref"
    shutil.copytree(tmp_path / "hdri", ref / "hdri")
    (ref / "envbake.toml").write_text(CUBEMAP_BAKE)
    _build_json("--jobs", 1, cwd=ref, check=0)
    assert _tree(tmp_path / "out") == _tree(ref / "out")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_build_keeps_finished_outputs_and_the_next_run_resumes(tmp_path, signum):
    _project(tmp_path, CUBEMAP_BAKE, hdris=("a", "b", "c"))
    pause = tmp_path / "pause"
    proc = _start_paused_build(tmp_path, pause, "--jobs", 1)
    _wait_for(pause / "a_cube.ktx2.paused", proc)
    (pause / "a_cube.ktx2.go").touch()
    _wait_for(pause / "b_cube.ktx2.paused", proc)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signum, err  # 130 SIGINT, 143 SIGTERM
    assert "interrupted" in err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a_cube.ktx2", "a_cube.ktx2.json"]
    _no_partial_files(tmp_path)

    proc, doc = _build_json(cwd=tmp_path, check=0)
    assert [j["status"] for j in doc["jobs"]] == ["skipped", "baked", "baked"]
    _no_partial_files(tmp_path)


# ---------------------------------------------------------------------------------------------
# The shared cache


def _check_cache(cache: Path, keys: set[str]):
    entries = {p.name: p for p in cache.glob("??/*") if p.is_dir()}
    assert set(entries) == keys
    for key, entry in entries.items():
        record = json.loads((entry / "entry.json").read_text())
        assert record["key"] == key and record["files"]
        for rel, digest in record["files"].items():
            assert hashlib.sha256((entry / "files" / rel).read_bytes()).hexdigest() == digest
    assert [p for p in cache.iterdir() if p.name.startswith(".tmp")] == []


@pytest.mark.slow
def test_two_concurrent_builds_share_one_cache(tmp_path):
    cache = tmp_path / "cache"
    manifest = CUBEMAP_BAKE + '[[bake]]\nkind = "cubemap"\ninputs = "hdri/*.exr"\noutput = "out/{stem}.dds"\n' \
                              'face_size = 8\n'
    projects = [tmp_path / name for name in ("p1", "p2", "p3")]
    for p in projects:
        _project(p, manifest)
    procs = [subprocess.Popen([sys.executable, "-m", "envbake", "build", "--json", "--cache", str(cache)],
                              cwd=p, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for p in projects[:2]]
    docs = []
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        docs.append(json.loads(out))
    for doc in docs:
        assert {j["status"] for j in doc["jobs"]} <= {"baked", "cached"}
    assert _tree(projects[0] / "out") == _tree(projects[1] / "out")
    keys = {j["key"] for j in docs[0]["jobs"]}
    assert keys == {j["key"] for j in docs[1]["jobs"]} and len(keys) == 4
    _check_cache(cache, keys)

    third = envbake.build(projects[2] / "envbake.toml", BuildOptions(cache=cache))
    assert set(_statuses(third).values()) == {"cached"}
    assert _tree(projects[2] / "out") == _tree(projects[0] / "out")

    # A damaged entry is not trusted: the job bakes instead, and the result is still right.
    damaged = next(cache.glob("??/*/files/a.dds"))
    damaged.write_bytes(b"bit rot")
    shutil.rmtree(projects[2] / "out")
    again = envbake.build(projects[2] / "envbake.toml", BuildOptions(cache=cache, jobs=1))
    assert _statuses(again) == {"out/a_cube.ktx2": "cached", "out/b_cube.ktx2": "cached",
                                "out/a.dds": "baked", "out/b.dds": "cached"}
    assert _tree(projects[2] / "out") == _tree(projects[0] / "out")
    _check_cache(cache, keys)  # the baked result replaced the damaged entry
    _no_partial_files(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("rel", ["../escaped.txt", "b.dds", "sub/../../escaped.txt"])
def test_a_cache_entry_naming_a_file_its_job_does_not_write_is_never_copied(tmp_path, rel):
    # A shared cache is written by other machines: an entry listing ../x, or another job's output,
    # must not make a build write there. It counts as damaged: the job bakes.
    cache = tmp_path / "cache"
    project = tmp_path / "p"
    _project(project, '[[bake]]\nkind = "cubemap"\ninputs = "hdri/*.exr"\noutput = "out/{stem}.dds"\nface_size = 8\n')
    first = envbake.build(project / "envbake.toml", BuildOptions(cache=cache, jobs=1))
    baked = _tree(project / "out")
    key = next(j.key for j in first.jobs if j.output == "out/a.dds")
    entry = next(cache.glob(f"??/{key}"))
    payload = b"not an envbake output"
    (entry / "files" / rel).parent.mkdir(parents=True, exist_ok=True)
    (entry / "files" / rel).write_bytes(payload)
    record = json.loads((entry / "entry.json").read_text())
    record["files"][rel] = hashlib.sha256(payload).hexdigest()
    (entry / "entry.json").write_text(json.dumps(record))
    shutil.rmtree(project / "out")
    (project / eb.STATE_FILE).unlink()
    again = envbake.build(project / "envbake.toml", BuildOptions(cache=cache, jobs=1))
    assert _statuses(again)["out/a.dds"] == "baked" and _statuses(again)["out/b.dds"] == "cached"
    assert _tree(project / "out") == baked  # b.dds is its own bake's, not the entry's payload
    assert not (project / "escaped.txt").exists() and not (project / "out" / "escaped.txt").exists()
    _no_partial_files(project)


def test_a_cache_that_cannot_be_written_is_a_warning_not_a_failure(tmp_path, caplog):
    manifest = _project(tmp_path, CUBEMAP_BAKE, hdris=("a",))
    blocked = tmp_path / "cache"
    blocked.write_text("a file where the cache folder should be")
    result = envbake.build(manifest, BuildOptions(jobs=1, cache=blocked))
    assert _statuses(result) == {"out/a_cube.ktx2": "baked"} and result.exit_code == 0
    assert any("cannot store out/a_cube.ktx2 in the cache" in r.getMessage() for r in caplog.records)
    _no_partial_files(tmp_path)


def test_default_jobs_suit_the_device(tmp_path):
    (tmp_path / "envbake.toml").write_text('[[bake]]\nkind = "lut"\noutput = "lut.ktx2"\n')
    jobs = eb.plan(tmp_path / "envbake.toml", device="cpu")
    assert eb.workers.default_jobs(jobs) == os.cpu_count()  # one worker per core, POCL_MAX_PTHREAD_COUNT=1 each
    from envbake import runtime

    if any(info.type == "gpu" for info, _ in runtime.list_devices()):
        assert eb.workers.default_jobs(eb.plan(tmp_path / "envbake.toml", device="gpu")) == 1


# ---------------------------------------------------------------------------------------------
# The Python API


@pytest.mark.slow
def test_a_build_that_bakes_nothing_loads_neither_numpy_nor_opencl(tmp_path):
    """Most pipeline runs bake nothing: reading the manifest, hashing and copying must not pay for
    numpy and pyopencl (0.2 s, most of such a run)."""
    manifest = _project(tmp_path / "p", CUBEMAP_BAKE)
    cache = tmp_path / "cache"
    _build_json("--cache", cache, cwd=manifest.parent, check=0)  # bakes; fills the cache and device memo
    shutil.rmtree(manifest.parent / "out")
    code = ("import json, sys\nfrom envbake import cli\nsys.argv = ['envbake', 'build', '--json', '--cache', "
            f"{str(cache)!r}]\ntry:\n    cli.main()\nexcept SystemExit as e:\n    code = e.code\n"
            "print(json.dumps([code, 'numpy' in sys.modules, 'pyopencl' in sys.modules]), file=sys.stderr)")
    from envbake import runtime

    memo = runtime._device_fingerprint(None) is not None  # without a boot id the driver is asked each time
    for expect in ("cached", "skipped"):
        child = subprocess.run([sys.executable, "-c", code], cwd=manifest.parent, capture_output=True, text=True)
        assert json.loads(child.stderr.strip().splitlines()[-1]) == [0, False, not memo], child.stderr
        assert {job["status"] for job in json.loads(child.stdout)["jobs"]} == {expect}


def test_python_api_exposes_the_stages_and_their_options(tmp_path):
    assert set(envbake.__all__) >= {"cubemap", "prefilter", "lut", "sdf", "build", "CubemapOptions",
                                    "PrefilterOptions", "LutOptions", "SdfOptions", "BuildOptions"}
    import envbake.cubemap as cm

    assert cm.CubemapOptions is envbake.CubemapOptions and callable(envbake.cubemap)
    src = _hdri(tmp_path / "sky.exr", 3)
    result = envbake.cubemap(src, tmp_path / "sky.ktx2", envbake.CubemapOptions(face_size=8, mips=False))
    assert result.path == tmp_path / "sky.ktx2" and result.manifest["face_size"] == 8
    assert result.path.read_bytes() == cm.cubemap(src, tmp_path / "sky2.ktx2", cm.CubemapOptions(
        face_size=8, mips=False)).path.read_bytes()
    assert envbake.sdf.SdfOptions is envbake.SdfOptions
    assert envbake.build.BuildOptions is envbake.BuildOptions
    child = subprocess.run([sys.executable, "-c", "import envbake, sys, json; print(json.dumps(sorted(m for m in "
                            "sys.modules if m.startswith(('envbake', 'numpy', 'pyopencl', 'OpenImageIO')))))"],
                           capture_output=True, text=True, check=True)
    # nothing heavy until used: the stage table (envbake.stages and the light modules it reads) only
    assert set(json.loads(child.stdout)) == {"envbake", "envbake.cost", "envbake.errors", "envbake.memory",
                                             "envbake.options", "envbake.presets", "envbake.stages"}


# -- defects the fuzzers (test_fuzz.py) found, each on a file made by hand, failing before its fix ----

@pytest.mark.parametrize("bake,problem", [
    ('kind = ["sdf"]\ninputs = "a.obj"\noutput = "a.ktx2"', "unknown kind"),
    ('kind = "cubemap"\ninputs = "a.exr"\noutput = "a.ktx2"\nrotate = nan', "--rotate must be a finite number"),
    ('kind = "prefilter"\ninputs = "a.exr"\noutput = "a_ibl"\nrotate = -inf', "--rotate must be a finite number"),
    ('kind = "sdf"\ninputs = "a.obj"\noutput = "a.ktx2"\nbeta = inf', "beta must be a finite number"),
], ids=["kind is a list", "rotate nan", "rotate -inf", "beta inf"])
def test_manifest_values_of_the_wrong_type_or_not_finite_are_manifest_errors(tmp_path, bake, problem):
    from envbake import build as eb

    (tmp_path / "envbake.toml").write_text("[[bake]]\n" + bake + "\n")
    with pytest.raises(eb.ManifestError, match=problem) as err:
        eb.plan(tmp_path / "envbake.toml")
    assert str(err.value).startswith(f"{tmp_path / 'envbake.toml'}:")


LUT_BAKE = '[[bake]]\nkind = "lut"\noutput = "lut.ktx2"\nsize = 8\n'


@pytest.mark.parametrize("state", ["[]", '{"version": 1, "outputs": []}', '{"version": 1, "outputs": {"lut.ktx2": 7}}'])
def test_a_damaged_state_file_means_rebake(tmp_path, state):
    """The state file is envbake's own record: whatever it holds, a build reads it as "nothing known"
    (it crashed on a JSON list, or on outputs that are not a table)."""
    from envbake import build as eb

    (tmp_path / "envbake.toml").write_text(LUT_BAKE)
    (tmp_path / eb.STATE_FILE).write_text(state)
    result = eb.build(tmp_path / "envbake.toml", eb.BuildOptions(dry_run=True))
    assert [job.status for job in result.jobs] == ["would-bake"]


def test_a_state_file_cannot_make_a_rebake_delete_another_file_or_write_nan(tmp_path):
    """A build deletes the outputs a job wrote last time and no longer writes; a state file listing
    the manifest's input (or anything else) as such an output made the re-bake delete it. And the
    entries of other outputs were written back as they were, NaN included."""
    from envbake import build as eb

    (tmp_path / "envbake.toml").write_text(LUT_BAKE)
    (tmp_path / "keep.txt").write_text("not an output")
    state = {"version": eb.STATE_VERSION, "outputs": {
        "lut.ktx2": {"key": "0" * 64, "outputs": {"keep.txt": "0" * 64, "../keep.txt": "0" * 64}},
        "other.ktx2": {"key": "0" * 64, "outputs": {"other.ktx2": "0" * 64}, "note": math.nan}}}
    (tmp_path / eb.STATE_FILE).write_text(json.dumps(state))
    result = eb.build(tmp_path / "envbake.toml", eb.BuildOptions(jobs=1))
    assert [job.status for job in result.jobs] == ["baked"]
    assert (tmp_path / "keep.txt").read_text() == "not an output" and (tmp_path / "lut.ktx2").is_file()
    saved = json.loads((tmp_path / eb.STATE_FILE).read_text(), parse_constant=no_constant)["outputs"]
    assert saved["other.ktx2"] == {"key": "0" * 64, "outputs": {"other.ktx2": "0" * 64}}


def test_an_input_that_is_a_device_fails_its_job_instead_of_hashing_forever(tmp_path):
    (tmp_path / "envbake.toml").write_text('[[bake]]\nkind = "sdf"\ninputs = "/dev/zero"\noutput = "z.ktx2"\n')
    code = ("import sys, envbake; r = envbake.build(sys.argv[1], envbake.BuildOptions(dry_run=True)); "
            "print(r.jobs[0].status, r.jobs[0].error)")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "envbake.toml")], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "failed /dev/zero: is not a regular file", proc.stderr


def test_block_formats_in_a_manifest_and_their_quality_in_the_key(tmp_path):
    manifest = _project(tmp_path, '[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\n'
                                  'output = "out/{stem}.ktx2"\nface_size = 16\nformat = "bc6h"\nquality = "fast"\n'
                                  '[[bake]]\nkind = "prefilter"\ninputs = "hdri/b.exr"\noutput = "out/{stem}_ibl"\n'
                                  'face_size = 8\nformat = "astc-hdr-6x6"\nskybox = true\n', hdris=("a", "b"))
    opts = BuildOptions(jobs=1)
    assert envbake.build(manifest, opts).exit_code == 0
    single = tmp_path / "single.ktx2"
    run_cli("cubemap", tmp_path / "hdri" / "a.exr", "--size", 16, "--format", "bc6h", "--quality", "fast",
            "-o", single, "-q", check=0)
    assert (tmp_path / "out" / "a.ktx2").read_bytes() == single.read_bytes()
    assert containers.read(tmp_path / "out" / "b_ibl" / "skybox.ktx2").format == "astc-hdr-6x6"
    manifest.write_text(manifest.read_text().replace('quality = "fast"', 'quality = "best"'))
    assert _statuses(envbake.build(manifest, opts)) == {"out/a.ktx2": "baked", "out/b_ibl": "skipped"}
    manifest.write_text(manifest.read_text().replace('format = "bc6h"', 'format = "bc7"'))
    proc = run_cli("build", manifest, cwd=tmp_path)
    assert proc.returncode == 2 and "--format must be one of" in proc.stderr and "bc7" in proc.stderr
