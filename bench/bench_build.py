"""envbake build over the test HDRIs (prefilter each, default options) and six meshes (sdf each,
default options; run.mesh_files): cold (empty --cache) vs warm (the same cache, a fresh project folder: every bake
copied) vs up to date (the cold project run again: every bake skipped), beside the same bakes run as
single commands one after another (the reference; its outputs must be byte-identical to the
build's). Whole processes, start-up included.
The issue's bar: the warm run costs under 5 % of the cold one.
run_cluster: `--scheduler local:2` against `-j 2` on one manifest of 16 bakes of over 1 s each, in
one run (bar: the cluster's wall time at most 1.15x the pool's), and Dask's cost per task."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from run import HDRI_DIR, envbake_cmd, mesh_files, time_process

WARM_REPEAT = 3


def _manifest(hdris: list[Path], meshes: list[Path]) -> str:
    text = ""
    if hdris and importlib.util.find_spec("envbake.prefilter"):
        text += ('[[bake]]\nkind = "prefilter"\ninputs = [' + ", ".join(f'"{p}"' for p in hdris) + ']\n'
                 'output = "out/{stem}_ibl"\n\n')
    if meshes and importlib.util.find_spec("envbake.sdf"):
        text += ('[[bake]]\nkind = "sdf"\ninputs = [' + ", ".join(f'"{p}"' for p in meshes) + ']\n'
                 'output = "out/{stem}_sdf.ktx2"\n\n')
    return text


def _single_commands(hdris, meshes, out: Path) -> list[list[str]]:
    cmds = []
    if importlib.util.find_spec("envbake.prefilter"):
        cmds += [envbake_cmd("prefilter", p, "-o", out / f"{p.stem}_ibl") for p in hdris]
    if importlib.util.find_spec("envbake.sdf"):
        cmds += [envbake_cmd("sdf", p, "-o", out / f"{p.stem}_sdf.ktx2") for p in meshes]
    return cmds


def _tree(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _timed(args, cwd) -> float:
    t = time.perf_counter()
    subprocess.run(args, check=True, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def _timed_build(cwd, cache) -> tuple[float, dict]:
    """Seconds of one `envbake build --json --cache` process, and its status counts."""
    t = time.perf_counter()
    proc = subprocess.run(envbake_cmd("build", "--json", "--cache", cache), check=True, cwd=cwd,
                          capture_output=True, text=True)
    return time.perf_counter() - t, json.loads(proc.stdout)["counts"]


def run(report):
    hdris = sorted(HDRI_DIR.glob("*.exr"))
    meshes = mesh_files()
    manifest = _manifest(hdris, meshes)
    if not manifest:
        print("  no prefilter/sdf stage; skipped")
        return
    bakes = (len(hdris) if "prefilter" in manifest else 0) + (len(meshes) if "sdf" in manifest else 0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"

        def project(name: str) -> Path:
            folder = tmp / name
            folder.mkdir()
            (folder / "envbake.toml").write_text(manifest)
            return folder

        ref = project("single")
        single = sum(_timed(cmd, ref) for cmd in _single_commands(hdris, meshes, ref / "out"))
        cold_dir = project("cold")
        cold, cold_counts = _timed_build(cold_dir, cache)
        warm_times = []
        for i in range(WARM_REPEAT):
            warm_dir = project(f"warm{i}")
            seconds, warm_counts = _timed_build(warm_dir, cache)
            warm_times.append(seconds)
        warm = statistics.median(warm_times)
        noop = time_process(envbake_cmd("build", "--cache", cache), repeat=WARM_REPEAT, cwd=cold_dir)
        cold_files = _tree(cold_dir / "out")
        same = cold_files == _tree(warm_dir / "out")
        single_files = _tree(ref / "out")
        differing = sorted(k for k in cold_files.keys() | single_files.keys()
                           if cold_files.get(k) != single_files.get(k))
    report("build cold (empty cache)", bakes=bakes, statuses=_counts(cold_counts), seconds=cold,
           single_commands_s=single, ratio_vs_single=cold / single, identical_to_single=not differing,
           **({"differing": " ".join(differing[:6])} if differing else {}))
    report("build warm cache (fresh folder)", statuses=_counts(warm_counts), seconds=warm,
           ratio_vs_cold=warm / cold, identical=same)
    report("build up to date (all skipped)", seconds=noop, ratio_vs_cold=noop / cold)
    run_cluster(report)


def _counts(counts: dict) -> str:
    return " ".join(f"{n} {status}" for status, n in sorted(counts.items()))


CLUSTER_REPEAT = 3


def _cluster_manifest(hdris: list[Path], meshes: list[Path]) -> str:
    """16 bakes of over 1 s each on one of two workers: every HDRI prefiltered at 512², every
    mesh's SDF at 256³ and at 288³ (at 224³ the smallest meshes bake in 0.9-1.0 s)."""
    hdri_list = ", ".join(f'"{p}"' for p in hdris)
    mesh_list = ", ".join(f'"{p}"' for p in meshes)
    text = f'[[bake]]\nkind = "prefilter"\ninputs = [{hdri_list}]\noutput = "out/{{stem}}_ibl"\nface_size = 512\n\n'
    for resolution in (256, 288):
        text += (f'[[bake]]\nkind = "sdf"\ninputs = [{mesh_list}]\noutput = "out/{{stem}}_{resolution}_sdf.ktx2"\n'
                 f'resolution = {resolution}\n\n')
    return text


def _noop_costs(tasks: int = 400, round_trips: int = 50) -> tuple[float, float]:
    """Dask's own cost per task on a LocalCluster of 2 worker processes, in ms: the median round trip
    of one no-op task submitted alone (latency), and the wall time per task of `tasks` no-op tasks
    in flight together (the scheduler's throughput)."""
    import distributed

    from envbake.build.cluster import start_local_cluster

    with start_local_cluster(2) as cluster, distributed.Client(cluster) as client:
        client.submit(int, 0, pure=False).result()  # connections up
        trips = []
        for i in range(round_trips):
            t = time.perf_counter()
            client.submit(int, i, pure=False).result()
            trips.append(time.perf_counter() - t)
        t = time.perf_counter()
        client.gather(client.map(int, range(tasks), pure=False))
        batch = (time.perf_counter() - t) / tasks
    return statistics.median(trips) * 1e3, batch * 1e3


def run_cluster(report):
    """`envbake build --scheduler local:2` against `-j 2`: the same manifest on the same machine in
    one run, alternating which goes first, CLUSTER_REPEAT times each; wall times (whole processes,
    the LocalCluster's start included) as medians, and the cluster's cost per task."""
    if importlib.util.find_spec("distributed") is None:
        print("  distributed not installed (pip install 'envbake[cluster]'); skipped")
        return
    if not (importlib.util.find_spec("envbake.prefilter") and importlib.util.find_spec("envbake.sdf")):
        print("  no prefilter/sdf stage; skipped")
        return
    manifest = _cluster_manifest(sorted(HDRI_DIR.glob("*.exr")), mesh_files())
    runs: dict[str, list] = {"pool": [], "cluster": []}
    args = {"pool": ["-j", "2"], "cluster": ["--scheduler", "local:2"]}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for i in range(CLUSTER_REPEAT):
            for mode in ("pool", "cluster") if i % 2 == 0 else ("cluster", "pool"):
                folder = Path(tmp) / f"{mode}{i}"
                folder.mkdir()
                (folder / "envbake.toml").write_text(manifest)
                t = time.perf_counter()
                proc = subprocess.run(envbake_cmd("build", "--json", *args[mode]), check=True, cwd=folder,
                                      capture_output=True, text=True)
                runs[mode].append((time.perf_counter() - t, json.loads(proc.stdout)))
                trees[mode] = _tree(folder / "out")
        # The client's share per bake: materialising from a warm cache (copy + sha256), as the
        # cluster's client does for every bake.
        warm = Path(tmp) / "warm"
        warm.mkdir()
        (warm / "envbake.toml").write_text(manifest)
        subprocess.run(envbake_cmd("build", "--cache", Path(tmp) / "cache", "-j", "2"), check=True, cwd=warm,
                       capture_output=True)
        shutil.rmtree(warm / "out")
        (warm / ".envbake-build.json").unlink()
        proc = subprocess.run(envbake_cmd("build", "--json", "--cache", Path(tmp) / "cache"), check=True, cwd=warm,
                              capture_output=True, text=True)
        copies = [j["seconds"] for j in json.loads(proc.stdout)["jobs"]]
        megabytes = sum(p.stat().st_size for p in (warm / "out").rglob("*") if p.is_file()) / 1e6
    latency, batch = _noop_costs()
    pool = statistics.median(s for s, _ in runs["pool"])
    cluster = statistics.median(s for s, _ in runs["cluster"])
    docs = runs["cluster"][-1][1]["jobs"]
    bakes = len(docs)
    shortest = min(j["seconds"] for mode in runs for _, doc in runs[mode] for j in doc["jobs"])
    queue = statistics.median(j["queue_s"] for _, doc in runs["cluster"] for j in doc["jobs"])
    run = statistics.median(j["run_s"] for _, doc in runs["cluster"] for j in doc["jobs"])
    report("build --scheduler local:2 vs -j 2", bakes=bakes, pool_s=pool, cluster_s=cluster,
           ratio=cluster / pool, shortest_bake_s=shortest, identical=trees["pool"] == trees["cluster"],
           extra_per_bake_ms=(cluster - pool) / bakes * 1e3, median_run_s=run, median_queue_s=queue)
    report("dask per-task cost (LocalCluster, 2 workers)", noop_round_trip_ms=latency, noop_in_flight_ms=batch,
           materialise_per_bake_ms=statistics.median(copies) * 1e3, output_mb_per_bake=megabytes / bakes)
