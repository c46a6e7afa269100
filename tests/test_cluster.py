"""envbake build --scheduler: the same bytes as a local build from a Dask LocalCluster of 2 worker
processes, skipped and cached runs, a killed worker losing nothing, a bad input failing once, and a
one-line error without the extra. One cluster serves the module (its start costs seconds)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from envbake import build as eb
from envbake.build import BuildOptions, cluster as eb_cluster
from envbake.build.state import STATE_FILE

from .conftest import run_cli
from .test_build import CUBE_OBJ, _hdri, _no_partial_files, _tree

distributed = pytest.importorskip("distributed", reason="needs Dask's distributed (pip install 'envbake[cluster]')")

# Ten bakes of the four kinds, small enough to bake in well under a second each.
MANIFEST = """[[bake]]
kind = "cubemap"
inputs = "hdri/*.exr"
output = "out/{stem}_cube.ktx2"
face_size = 16

[[bake]]
kind = "prefilter"
inputs = ["hdri/a.exr", "hdri/b.exr"]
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
kind = "lut"
output = "out/brdf_lut.ktx2"
size = 16
samples = 4
"""
BAKES = 10


def _mesh(path: Path, scale: float) -> None:
    """The unit cube of test_build, stretched along x."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {float(line.split()[1]) * scale} {' '.join(line.split()[2:])}" if line.startswith("v ") else line
             for line in CUBE_OBJ.splitlines()]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> Path:
    """The input files, written once (their sha256 is in the sidecars)."""
    folder = tmp_path_factory.mktemp("inputs")
    for i, name in enumerate("abcd"):
        _hdri(folder / "hdri" / f"{name}.exr", i)
    for i, name in enumerate(("box", "slab", "tall")):
        _mesh(folder / "meshes" / f"{name}.obj", 1.0 + 0.5 * i)
    return folder


def _project(root: Path, sources: Path, manifest: str = MANIFEST) -> Path:
    shutil.copytree(sources, root, dirs_exist_ok=True)
    (root / "envbake.toml").write_text(manifest)
    return root / "envbake.toml"


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 worker processes, one thread each, as `--scheduler local:2` starts it."""
    cluster = eb_cluster.start_local_cluster(2)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory, sources):
    """The manifest's outputs from a local build with -j 2."""
    root = tmp_path_factory.mktemp("local")
    result = eb.build(_project(root, sources), BuildOptions(jobs=2))
    assert result.counts() == {"baked": BAKES}
    return _tree(root / "out")


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


def _statuses(result) -> list[str]:
    return [job.status for job in result.jobs]


def _entries(cache: Path) -> list[Path]:
    return sorted(p for p in cache.glob("??/*") if p.is_dir())


@pytest.mark.cluster
def test_outputs_match_a_local_build_then_skip_then_copy_from_a_warm_cache(tmp_path, sources, client, reference):
    manifest = _project(tmp_path / "p", sources)
    cache = tmp_path / "cache"
    result = eb.build(manifest, BuildOptions(scheduler=client, cache=cache))
    assert _statuses(result) == ["baked"] * BAKES
    assert len(reference) == 26 and _tree(tmp_path / "p" / "out") == reference
    assert {job.worker for job in result.jobs} <= set(map(str, client.cluster.workers))
    record = result.jobs[0].record()
    assert record["run_s"] > 0 and record["queue_s"] >= 0 and record["worker"]
    assert len(_entries(cache)) == BAKES
    _no_partial_files(tmp_path)

    # The state file is written as a local build writes it: a second run skips everything.
    assert _statuses(eb.build(manifest, BuildOptions(scheduler=client, cache=cache))) == ["skipped"] * BAKES
    # A warm cache and no outputs: every bake is copied, none reaches the cluster.
    shutil.rmtree(tmp_path / "p" / "out")
    (tmp_path / "p" / STATE_FILE).unlink()
    result = eb.build(manifest, BuildOptions(scheduler=client, cache=cache))
    assert _statuses(result) == ["cached"] * BAKES and all(job.worker is None for job in result.jobs)
    assert _tree(tmp_path / "p" / "out") == reference


@pytest.mark.cluster
def test_bakes_go_to_dask_longest_estimate_first_as_task_priorities(tmp_path, sources, client, monkeypatch):
    """Each bake is submitted in the planned order (schedule.start_order) with a priority that falls
    along it, so the cluster's own scheduler starts the longest estimated first; the manifest here
    lists its cube maps first, and they are not."""
    submitted = []
    submit = client.submit

    def recording(fn, *args, **kwargs):
        submitted.append((args[3], kwargs.get("priority")))  # bake_task(root, kind, inputs, output, ...)
        return submit(fn, *args, **kwargs)

    monkeypatch.setattr(client, "submit", recording)
    result = eb.build(_project(tmp_path / "p", sources), BuildOptions(scheduler=client, cache=tmp_path / "cache"))
    assert _statuses(result) == ["baked"] * BAKES
    planned = sorted(result.jobs, key=lambda j: j.order)
    assert [output for output, _ in submitted] == [j.output for j in planned]
    assert [priority for _, priority in submitted] == list(range(BAKES, 0, -1))
    estimates = [j.estimated_s for j in planned]
    assert estimates == sorted(estimates, reverse=True) and planned[0].kind != "cubemap"
    assert [j.kind for j in result.jobs][:4] == ["cubemap"] * 4  # the manifest's own order is kept in reports
    # `local:N`'s scheduler gives a one-thread worker one bake at a time (Dask's 1.1 would give it two)
    assert client.cluster.scheduler.WORKER_SATURATION == 1.0


@pytest.mark.cluster
def test_the_cli_with_local_n_needs_no_cache_and_reports_workers_in_json(tmp_path, sources, reference):
    _project(tmp_path, sources)
    proc = run_cli("build", "--json", "--scheduler", "local:2", cwd=tmp_path, check=0)
    doc = json.loads(proc.stdout)
    assert doc["counts"] == {"baked": BAKES}
    assert all(j["worker"] and j["run_s"] > 0 and j["queue_s"] >= 0 and j["estimated_s"] > 0 for j in doc["jobs"])
    assert sorted(j["order"] for j in doc["jobs"]) == list(range(1, BAKES + 1))
    assert len({j["worker"] for j in doc["jobs"]}) == 2
    assert _tree(tmp_path / "out") == reference
    assert sorted(p.name for p in tmp_path.iterdir()) == [STATE_FILE, "envbake.toml", "hdri", "meshes", "out"]
    # the workers left the private cache's files unhashed; the client hashed them into the state
    assert json.loads(run_cli("build", "--json", "--scheduler", "local:2", cwd=tmp_path, check=0).stdout)["counts"] \
        == {"skipped": BAKES}


@pytest.mark.cluster
def test_a_killed_worker_loses_nothing_and_nothing_is_placed_twice(tmp_path, sources, client, reference, monkeypatch):
    manifest = _project(tmp_path / "p", sources)
    cache, pause = tmp_path / "cache", tmp_path / "pause"
    pause.mkdir()
    names = [Path(job.output).name for job in eb.plan(manifest)]
    victim = "a_ibl"  # every other bake goes through the pause hook at once
    for name in names:
        if name != victim:
            (pause / f"{name}.go").touch()
    placed: list[str] = []
    copy = eb_cluster.copy_from_cache

    def counting_copy(root, cache_, job, previous, **how):
        placed.append(job.output)
        return copy(root, cache_, job, previous, **how)

    monkeypatch.setattr(eb_cluster, "copy_from_cache", counting_copy)
    name = eb.PAUSE_ENV  # a lambda, pickled by value: os.environ.__setitem__ would set a copy's
    client.run(lambda: os.environ.__setitem__(name, str(pause)))
    try:
        box: dict = {}

        def build():
            try:
                box["result"] = eb.build(manifest, BuildOptions(scheduler=client, cache=cache))
            except BaseException as exc:  # noqa: BLE001 - reported by the asserts below
                box["error"] = exc

        thread = threading.Thread(target=build)
        thread.start()
        paused = pause / f"{victim}.paused"
        end = time.monotonic() + 90
        while not paused.exists():
            assert time.monotonic() < end and thread.is_alive(), f"the bake never paused: {box}"
            time.sleep(0.05)
        time.sleep(0.1)
        pid = int(paused.read_text())
        assert pid != os.getpid()
        os.kill(pid, signal.SIGKILL)  # its outputs are written into a temp folder in the cache
        paused.unlink()
        end = time.monotonic() + 90
        while not paused.exists():  # the task runs again, on a worker that holds the pause hook too
            assert time.monotonic() < end and thread.is_alive(), f"the bake did not run again: {box}"
            time.sleep(0.05)
        assert int(paused.read_text()) != pid
        (pause / f"{victim}.go").touch()
        thread.join(120)
        assert not thread.is_alive()
    finally:
        client.run(lambda: os.environ.pop(name, None))
    result = box["result"]
    assert _statuses(result) == ["baked"] * BAKES
    assert sorted(placed) == sorted(job.output for job in result.jobs)  # each placed exactly once
    assert _tree(tmp_path / "p" / "out") == reference
    assert len(_entries(cache)) == BAKES
    _no_partial_files(tmp_path)  # neither the outputs nor the cache holds a stage or a temp folder
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed one: later tests have two


@pytest.mark.cluster
def test_a_corrupt_mesh_fails_once_with_its_message_and_keep_going_finishes_the_rest(tmp_path, sources, client,
                                                                                    reference):
    manifest = _project(tmp_path / "p", sources)
    (tmp_path / "p" / "meshes" / "slab.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    result = eb.build(manifest, BuildOptions(scheduler=client, cache=tmp_path / "cache", keep_going=True))
    assert result.exit_code == 1
    failed = [job for job in result.jobs if job.status == "failed"]
    assert [job.output for job in failed] == ["out/slab_sdf.ktx2"]
    assert failed[0].error == "meshes/slab.obj: a face refers to a vertex that does not exist"
    assert failed[0].worker  # it ran on a worker, once: Dask saw a value, not an exception to retry
    assert _statuses(result).count("baked") == BAKES - 1
    built = _tree(tmp_path / "p" / "out")
    assert built == {k: v for k, v in reference.items() if not k.startswith("slab_sdf")}

    # The CLI: that error on stderr, exit 1.
    proc = run_cli("build", "--keep-going", "--scheduler", client.scheduler.address, "--cache", tmp_path / "cache",
                   cwd=tmp_path / "p", check=1)
    assert "envbake: error: meshes/slab.obj: a face refers to a vertex that does not exist" in proc.stderr
    assert proc.stdout.splitlines()[-1] == f"{BAKES - 1} skipped, 1 failed"


@pytest.mark.cluster
def test_a_bakes_warnings_reach_the_client_as_a_local_builds_do(tmp_path, sources, client):
    """A mesh with one face missing bakes with a warning (not watertight): the cluster's --json
    reports it for that bake, word for word as a local build does."""
    manifest = _project(tmp_path / "p", sources)
    open_box = "\n".join(line for line in (tmp_path / "p" / "meshes" / "box.obj").read_text().splitlines()
                         if line != "f 1 3 2")
    (tmp_path / "p" / "meshes" / "box.obj").write_text(open_box + "\n")
    local = eb.build(manifest, BuildOptions(jobs=1))
    expected = {job.output: job.warnings for job in local.jobs}
    assert any("watertight" in w for w in expected["out/box_sdf.ktx2"])
    shutil.rmtree(tmp_path / "p" / "out")
    (tmp_path / "p" / STATE_FILE).unlink()
    result = eb.build(manifest, BuildOptions(scheduler=client, cache=tmp_path / "cache"))
    assert {job.output: job.warnings for job in result.jobs} == expected


@pytest.mark.cluster
def test_keys_record_the_workers_device_not_the_clients(tmp_path, sources, client, monkeypatch):
    lut = '[[bake]]\nkind = "lut"\noutput = "lut.ktx2"\nsize = 8\nsamples = 2\n'
    manifest = _project(tmp_path / "local", sources, lut)
    local = eb.build(manifest, BuildOptions(jobs=1))
    # The client believes it has another device; the workers bake on theirs, and the key says theirs.
    real = eb_cluster.runtime.device_identity
    monkeypatch.setattr(eb.state.runtime, "device_identity", lambda spec=None: {**real(spec), "name": "client GPU"})
    remote = eb.build(manifest, BuildOptions(scheduler=client, cache=tmp_path / "cache", force=True))
    assert remote.jobs[0].status == "baked" and remote.jobs[0].key == local.jobs[0].key
    jobs = eb.plan(manifest)
    eb.state.compute_keys(manifest.parent, jobs)
    assert jobs[0].key != local.jobs[0].key  # what the client alone would have keyed

    # A task on a worker whose device is not the one its key names refuses to bake.
    job = remote.jobs[0]
    expect = {"envbake": eb.__version__, "kernels": eb.kernel_sources_hash(), "device": {**real(None), "name": "other"}}
    answer = client.submit(eb_cluster.bake_task, str(tmp_path / "local"), job.kind, [], job.output, job.options,
                           "0" * 64, str(tmp_path / "cache2"), expect, pure=False).result()
    assert answer["error"].startswith("lut.ktx2: worker ") and "has another device" in answer["error"]
    assert not (tmp_path / "cache2").exists()


@pytest.mark.slow
def test_scheduler_errors_are_one_line(tmp_path, sources):
    _project(tmp_path, sources)
    proc = run_cli("build", "--scheduler", "tcp://127.0.0.1:1", cwd=tmp_path, check=2)
    assert proc.stderr.strip().splitlines() == [
        "envbake: error: --scheduler: a remote cluster needs --cache, a folder every worker and this machine "
        "reach at the same path"]
    proc = run_cli("build", "--scheduler", "lokal:2", cwd=tmp_path, check=2)
    assert proc.stderr.strip().splitlines() == [
        "envbake: error: --scheduler: expected tcp://HOST:PORT, local:N or a distributed.Client, not 'lokal:2'"]
    proc = run_cli("build", "--scheduler", "local:2", "--jobs", "2", cwd=tmp_path, check=2)
    assert "--jobs" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_without_distributed_the_scheduler_is_a_one_line_error_naming_the_extra(tmp_path, sources):
    _project(tmp_path, sources)
    code = ("import sys; sys.modules['distributed'] = None; sys.argv = ['envbake', *sys.argv[1:]]; "
            "from envbake.__main__ import run; run()")
    proc = subprocess.run([sys.executable, "-c", code, "build", "--scheduler", "local:2"], cwd=tmp_path,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "envbake: error: --scheduler needs Dask's distributed: pip install 'envbake[cluster]'"]
    assert not (tmp_path / "out").exists()
    # A local build needs no distributed.
    proc = subprocess.run([sys.executable, "-c", code, "build", "-j", "1", "--quiet"], cwd=tmp_path,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.cluster
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_client_cancels_the_rest_and_leaves_outputs_complete_or_absent(tmp_path, sources, signum):
    _project(tmp_path, sources, MANIFEST.split("[[bake]]\nkind = \"prefilter\"")[0])  # the four cubemaps
    pause = tmp_path / "pause"
    pause.mkdir()
    for name in ("a", "b"):
        (pause / f"{name}_cube.ktx2.go").touch()
    env = dict(os.environ, **{eb.PAUSE_ENV: str(pause)})  # the LocalCluster's workers inherit it
    proc = subprocess.Popen([sys.executable, "-m", "envbake", "build", "--json", "--scheduler", "local:1"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    end = time.monotonic() + 90
    state = tmp_path / STATE_FILE
    while not (pause / "c_cube.ktx2.paused").exists() or '"out/b_cube.ktx2"' not in _read(state):
        assert proc.poll() is None and time.monotonic() < end, proc.communicate()  # a and b placed, c staged
        time.sleep(0.05)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err  # 130 SIGINT, 143 SIGTERM
    assert "interrupted" in err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "a_cube.ktx2", "a_cube.ktx2.json", "b_cube.ktx2", "b_cube.ktx2.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [STATE_FILE, "envbake.toml", "hdri", "meshes", "out", "pause"]
    _no_partial_files(tmp_path)
    shutil.rmtree(pause)
    doc = json.loads(run_cli("build", "--json", "--scheduler", "local:1", cwd=tmp_path, check=0).stdout)
    assert [j["status"] for j in doc["jobs"]] == ["skipped", "skipped", "baked", "baked"]
