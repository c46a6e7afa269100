"""envbake build over the test HDRIs (prefilter each, default options) and six meshes (sdf each,
default options; run.mesh_files): cold (empty --cache) vs warm (the same cache, a fresh project folder: every bake
copied) vs up to date (the cold project run again: every bake skipped), beside the same bakes run as
single commands one after another (the reference; its outputs must be byte-identical to the
build's). Whole processes, start-up included.
The issue's bar: the warm run costs under 5 % of the cold one.
run_cluster: `--scheduler local:2` against `-j 2` on one manifest of 16 bakes of over 1 s each, in
one run (bar: the cluster's wall time at most 1.15x the pool's), and Dask's cost per task.
run_order: the longest estimated bakes first (issue 29), on a manifest of mixed kinds whose longest
bakes are listed last (a LUT, 3 cube maps, 3 HDRIs prefiltered at 512², 6 small meshes' SDFs at
448³: 0.05 s to about 10 s a bake), `-j 2` and `--scheduler local:2` side by side: wall time
against max(sum of the bakes' own seconds / 2, the longest bake) (bar: 1.10x each), the cluster
against the pool (bar: 1.05x), and the estimate's error per kind. `python bench/bench_build.py
order` runs only that."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from run import HDRI_DIR, ROOT, envbake_cmd, mesh_files, time_process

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
    run_order(report)


def _counts(counts: dict) -> str:
    return " ".join(f"{n} {status}" for status, n in sorted(counts.items()))


CLUSTER_REPEAT = 3


EXECUTORS = {"pool": ["-j", "2"], "cluster": ["--scheduler", "local:2"]}


def _pool_and_cluster(tmp: Path, manifest: str, repeat: int) -> tuple[dict[str, list], dict[str, dict]]:
    """`manifest` built `repeat` times by each of EXECUTORS in fresh folders under `tmp`, alternating
    which goes first: per executor a list of (wall s, its --json, 1-minute load before), and the
    sha256 of the last run's outputs."""
    runs: dict[str, list] = {"pool": [], "cluster": []}
    trees = {}
    for i in range(repeat):
        for mode in ("pool", "cluster") if i % 2 == 0 else ("cluster", "pool"):
            folder = tmp / f"{mode}{i}"
            folder.mkdir()
            (folder / "envbake.toml").write_text(manifest)
            load = os.getloadavg()[0]
            t = time.perf_counter()
            proc = subprocess.run(envbake_cmd("build", "--json", *EXECUTORS[mode]), check=True, cwd=folder,
                                  capture_output=True, text=True)
            runs[mode].append((time.perf_counter() - t, json.loads(proc.stdout), load))
            trees[mode] = _tree(folder / "out")
    return runs, trees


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
    with tempfile.TemporaryDirectory() as tmp:
        runs, trees = _pool_and_cluster(Path(tmp), manifest, CLUSTER_REPEAT)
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
    pool = statistics.median(s for s, _, _ in runs["pool"])
    cluster = statistics.median(s for s, _, _ in runs["cluster"])
    docs = runs["cluster"][-1][1]["jobs"]
    bakes = len(docs)
    shortest = min(j["seconds"] for mode in runs for _, doc, _ in runs[mode] for j in doc["jobs"])
    queue = statistics.median(j["queue_s"] for _, doc, _ in runs["cluster"] for j in doc["jobs"])
    run = statistics.median(j["run_s"] for _, doc, _ in runs["cluster"] for j in doc["jobs"])
    report("build --scheduler local:2 vs -j 2", bakes=bakes, pool_s=pool, cluster_s=cluster,
           ratio=cluster / pool, shortest_bake_s=shortest, identical=trees["pool"] == trees["cluster"],
           extra_per_bake_ms=(cluster - pool) / bakes * 1e3, median_run_s=run, median_queue_s=queue)
    report("dask per-task cost (LocalCluster, 2 workers)", noop_round_trip_ms=latency, noop_in_flight_ms=batch,
           materialise_per_bake_ms=statistics.median(copies) * 1e3, output_mb_per_bake=megabytes / bakes)


ORDER_REPEAT = 2  # each executor twice, alternating which goes first (a build takes 20-100 s on 2 cores)


def _order_manifest(hdris: list[Path], meshes: list[Path], face: int = 512, resolution: int = 448,
                    lut: int = 512) -> str:
    """The issue's manifest, shortest bakes first and the longest last: manifest order is then the
    worst order to start them in."""
    images = ", ".join(f'"{p}"' for p in hdris)
    models = ", ".join(f'"{p}"' for p in meshes)
    return (f'[[bake]]\nkind = "lut"\noutput = "out/brdf_lut.ktx2"\nsize = {lut}\n\n'
            f'[[bake]]\nkind = "cubemap"\ninputs = [{images}]\noutput = "out/{{stem}}_cube.ktx2"\n\n'
            f'[[bake]]\nkind = "prefilter"\ninputs = [{images}]\noutput = "out/{{stem}}_ibl"\nface_size = {face}\n\n'
            f'[[bake]]\nkind = "sdf"\ninputs = [{models}]\noutput = "out/{{stem}}_sdf.ktx2"\n'
            f'resolution = {resolution}\n')


def _small_meshes() -> list[Path]:
    """Six meshes of at most 20k triangles (the scanned bunny's 70k make a 16 s bake at 448³),
    fewest triangles first: run.mesh_files' and the repo's torus."""
    from envbake.memory import mesh_triangles

    found = [m for m in mesh_files() if mesh_triangles(m) <= 20000] + [ROOT / "sample_meshes" / "torus.obj"]
    return sorted(found[:6], key=mesh_triangles)


def _own_seconds(doc: dict, mode: str) -> list[float]:
    return [j["run_s"] if mode == "cluster" else j["seconds"] for j in doc["jobs"]]


def _estimate_errors(docs: list[dict], mode_of) -> dict[str, str]:
    """Per kind: the median and the worst of estimated / measured - 1 over every baked job, as
    estimated (seconds on an idle core of the calibration) and scaled by the run's median
    measured / estimated over all bakes (what a busy or another machine does to every bake alike;
    the order needs only the ratios)."""
    pairs = [(job["kind"], job["estimated_s"], seconds) for doc in docs
             for job, seconds in zip(doc["jobs"], _own_seconds(doc, mode_of(doc)))
             if job["status"] == "baked" and job["estimated_s"] and seconds > 0]
    scale = statistics.median(m / e for _, e, m in pairs)
    out = {"scale": f"{scale:.2f}"}
    for kind in sorted({k for k, _, _ in pairs}):
        raw = [e / m - 1 for k, e, m in pairs if k == kind]
        scaled = [e * scale / m - 1 for k, e, m in pairs if k == kind]
        out[kind] = (f"median {statistics.median(map(abs, raw)):.0%} worst {max(raw, key=abs):+.0%}; scaled median "
                     f"{statistics.median(map(abs, scaled)):.0%} worst {max(scaled, key=abs):+.0%} ({len(raw)})")
    return out


def run_order(report):
    """-j 2 and --scheduler local:2 on the issue's manifest, alternating which goes first; every
    bake's kernels compiled beforehand (a small build of each kind); whole processes."""
    if importlib.util.find_spec("distributed") is None:
        print("  distributed not installed (pip install 'envbake[cluster]'); skipped")
        return
    hdris, meshes = sorted(HDRI_DIR.glob("*.exr"))[:3], _small_meshes()
    manifest = _order_manifest(hdris, meshes)
    with tempfile.TemporaryDirectory() as tmp:
        warm = Path(tmp) / "warm"
        warm.mkdir()
        (warm / "envbake.toml").write_text(_order_manifest(hdris, meshes, face=8, resolution=16, lut=8))
        subprocess.run(envbake_cmd("build", "-j", "1"), check=True, cwd=warm, capture_output=True)
        runs, trees = _pool_and_cluster(Path(tmp), manifest, ORDER_REPEAT)
    figures, against_ideal = {}, {}
    for mode in ("pool", "cluster"):
        wall = statistics.median(w for w, _, _ in runs[mode])
        own = [_own_seconds(doc, mode) for _, doc, _ in runs[mode]]
        total = statistics.median(sum(o) for o in own)
        longest = statistics.median(max(o) for o in own)
        ideal = max(total / 2, longest)
        figures[mode] = wall
        against_ideal[mode] = statistics.median(w / max(sum(o) / 2, max(o)) for (w, _, _), o in zip(runs[mode], own))
        report(f"build order {' '.join(EXECUTORS[mode])}", bakes=len(own[0]), wall_s=wall, sum_of_bakes_s=total,
               longest_s=longest, ideal_s=ideal, ratio_vs_ideal=against_ideal[mode],
               walls=" ".join(f"{w:.1f}" for w, _, _ in runs[mode]),
               load_1min=" ".join(f"{x:.1f}" for _, _, x in runs[mode]),
               start_order=" ".join(Path(j["outputs"][0] if j["outputs"] else j["inputs"][0]).parts[1][:8]
                                    for j in sorted(runs[mode][-1][1]["jobs"], key=lambda j: j["order"] or 0)))
    pool_sum = statistics.median(sum(_own_seconds(d, "pool")) for _, d, _ in runs["pool"])
    cluster_sum = statistics.median(sum(_own_seconds(d, "cluster")) for _, d, _ in runs["cluster"])
    # On shared cores the load moves between runs: each executor against its own run's work too
    report("build order: cluster vs pool", ratio=figures["cluster"] / figures["pool"],
           sum_ratio=cluster_sum / pool_sum, ratio_of_ratios_vs_ideal=against_ideal["cluster"] / against_ideal["pool"],
           identical=trees["pool"] == trees["cluster"])
    docs = [d for mode in runs for _, d, _ in runs[mode]]
    report("build order: estimate error", **_estimate_errors(docs, lambda d: "cluster" if "worker" in d["jobs"][0]
                                                             else "pool"))


if __name__ == "__main__":
    import sys

    from run import main

    sys.exit(main(["build"]) if sys.argv[1:] != ["order"] else run_order(
        lambda name, **f: print("  " + name + ": " + ", ".join(
            f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in f.items()), flush=True)))
