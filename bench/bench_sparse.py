"""bench_sparse: the narrow band baked directly (envbake.sparse.bake_band) on the Stanford bunny (from
../shared; else its 62k-triangle stand-in), beside the dense bake on the same grid.

Rows (each bake a child process: interpreter start, imports, mesh load and bake; no file written,
the writers being the CLI's):
  sparse_bunny_N*_s*_b*   whole process time (best of 2) and its CPU time, peak memory (ru_maxrss),
                          band blocks of all blocks, and at N <= 512 the dense bake's whole process
                          (sdf.bake on the same grid) with its peak; the load average after.
  sparse_accuracy_N512_*  on 4000 voxels drawn from the band (|d| < band): the largest distance error
                          against the exact point-triangle distance and the sign's agreement with the
                          exact winding number (tests/reference/sdf.py, brute force, float64).
  sparse_bunny1m_N1024    the bunny subdivided twice (1.1M triangles, trimesh), band 3 stride 8:
                          whole process and peak; `python bench/bench_sparse.py 2048` adds N = 2048.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
from run import mesh_files  # noqa: E402

BAKE = """
import json, resource, sys, time
from envbake import band, mesh, sdf
from envbake.options import SdfOptions
path, n, stride, width, dense = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] == "1"
m = mesh.load_mesh(path)
options = SdfOptions(resolution=n)
grid = band.grid_for(m, options, stride, width)
if dense:
    volume, _ = sdf.bake(m, options, grid=grid)
    count = len(band.from_dense(volume, grid, width, stride).coords)
else:
    count = len(band.bake_band(m, options, stride, width, grid=grid).coords)
print(json.dumps({"band_blocks": count, "blocks": int(__import__("numpy").prod(band.blocks_for(grid.dims, stride, 8)))}))
"""


def _child(path, n, stride, width, dense=False) -> dict:
    """One bake in a child process: its wall time, CPU time (user + system), peak memory, counts."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", BAKE, str(path), str(n), str(stride), str(width), "1" if dense else "0"],
                          capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    wall = time.perf_counter() - t
    if done.returncode:
        raise RuntimeError(done.stderr[-2000:])
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = json.loads(done.stdout.splitlines()[-1])
    out.update(wall=wall, cpu=(after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
               peak_mib=after.ru_maxrss / 1024)  # the largest child so far: bakes run smallest first
    return out


def _best_of(runs: int, *args, **kw) -> dict:
    results = [_child(*args, **kw) for _ in range(runs)]
    best = min(results, key=lambda r: r["wall"])
    best["walls"] = [round(r["wall"], 2) for r in results]
    return best


def _accuracy(report, path, n, stride, width, samples=4000):
    from envbake import band, mesh
    from envbake.options import SdfOptions
    from tests.reference import sdf as reference

    m = mesh.load_mesh(path)
    b = band.bake_band(m, SdfOptions(resolution=n), stride, width)
    limit = np.float32(width * b.grid.voxel_size)
    block, z, y, x = np.nonzero(np.abs(b.values) < limit)  # the band's (active) voxels
    pick = np.random.default_rng(28).choice(len(block), min(samples, len(block)), replace=False)
    ijk = b.coords[block[pick]] * stride + np.stack([x[pick], y[pick], z[pick]], 1)
    points = b.grid.centres(ijk)
    triangles = m.vertices[m.faces]
    exact = reference.distance(points, triangles)
    inside = np.abs(reference.winding_number(points, triangles)) > 0.5
    got = b.values[block[pick], z[pick], y[pick], x[pick]].astype(np.float64)
    report(f"sparse_accuracy_N{n}_s{stride}_b{width:g}", voxels_sampled=len(pick), active_voxels=len(block),
           max_error_voxels=float(np.abs(np.abs(got) - exact).max() / b.grid.voxel_size),
           sign_agreement=float(((got < 0) == inside).mean()))


def _bunny1m() -> Path:
    out = HERE / "results" / "meshes" / "bunny-subdivided-2.obj"
    if not out.exists():
        import trimesh
        out.parent.mkdir(parents=True, exist_ok=True)
        bunny = trimesh.load(BUNNY, process=False)
        bunny.subdivide().subdivide().export(out)
    return out


BUNNY = next(p for p in mesh_files() if p.stem in ("stanford-bunny", "scan-with-holes"))


def run(report, sizes=(128, 256, 512, 1024), big=(1024,)):
    for stride, width in ((8, 3.0), (7, 4.0)):
        for n in sizes:
            row = {}
            sparse = _best_of(2, BUNNY, n, stride, width)
            row.update(whole_process_s=sparse["wall"], walls=sparse["walls"], cpu_s=sparse["cpu"],
                       peak_mib=sparse["peak_mib"], band_blocks=sparse["band_blocks"], blocks=sparse["blocks"])
            if n <= 512:
                dense = _best_of(1, BUNNY, n, stride, width, dense=True)
                row.update(dense_whole_process_s=dense["wall"], dense_cpu_s=dense["cpu"],
                           dense_peak_mib=dense["peak_mib"], same_band_blocks=dense["band_blocks"] == sparse["band_blocks"])
            report(f"sparse_bunny_N{n}_s{stride}_b{width:g}", **row, load=os.getloadavg()[0])
    for stride, width in ((8, 3.0), (7, 4.0)):
        _accuracy(report, BUNNY, 512, stride, width)
    path = _bunny1m()
    for n in big:
        r = _child(path, n, 8, 3.0)
        report(f"sparse_bunny1m_N{n}_s8_b3", whole_process_s=r["wall"], cpu_s=r["cpu"], peak_mib=r["peak_mib"],
               band_blocks=r["band_blocks"], blocks=r["blocks"], load=os.getloadavg()[0])


if __name__ == "__main__":
    def _print(name, **figures):
        print(name + ": " + json.dumps(figures), flush=True)
    if sys.argv[1:] == ["2048"]:
        run(_print, sizes=(), big=(2048,))
    else:
        run(_print)
