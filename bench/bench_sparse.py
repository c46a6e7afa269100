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
  openvdb_bunny_N*_b3     OpenVDB's whole process (Debian python3-openvdb, the system python: read the OBJ,
                          createLevelSetFromPolygons at the sparse grid's voxel size, half-width 3),
                          best of 2, and its peak; left out where /usr/bin/python3 has no pyopenvdb.
  sparse_bunny1m_N1024    the bunny subdivided twice (1.1M triangles, trimesh), band 3 stride 8:
                          whole process and peak; `python bench/bench_sparse.py 2048` adds N = 2048.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
blocks = band.blocks_for(grid.dims, stride, 8)
print(json.dumps({"band_blocks": count, "blocks": blocks[0] * blocks[1] * blocks[2]}))
"""


# Runs its arguments as its one child and prints that child's wall time, CPU time and peak memory
# (ru_maxrss of its children: of that one process alone) after the child's last line.
MEASURE = """
import json, resource, subprocess, sys, time
t = time.perf_counter()
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t
sys.stderr.write(done.stderr)
r = resource.getrusage(resource.RUSAGE_CHILDREN)
print(done.stdout.strip().splitlines()[-1] if done.stdout.strip() else "")
print(json.dumps({"wall": wall, "cpu": r.ru_utime + r.ru_stime, "peak_mib": r.ru_maxrss / 1024}))
sys.exit(done.returncode)
"""


def _measured(args) -> tuple[str, dict]:
    """(the child's last line of output, its wall and CPU time and peak memory)."""
    done = subprocess.run([sys.executable, "-c", MEASURE, *map(str, args)], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    if done.returncode:
        raise RuntimeError(done.stderr[-2000:])
    line, figures = done.stdout.strip().splitlines()[-2:]
    return line, json.loads(figures)


def _child(path, n, stride, width, dense=False) -> dict:
    """One bake in a child process: its wall time, CPU time (user + system), peak memory, counts."""
    line, figures = _measured([sys.executable, "-c", BAKE, path, n, stride, width, "1" if dense else "0"])
    return {**json.loads(line), **figures}


OPENVDB = """
import sys, numpy as np, pyopenvdb as vdb
lines = open(sys.argv[1]).read().split("\\n")
v = np.array([l.split()[1:4] for l in lines if l.startswith("v ")], float)
f = np.array([[int(t.split("/")[0]) - 1 for t in l.split()[1:4]] for l in lines if l.startswith("f ")], np.int32)
grid = vdb.FloatGrid.createLevelSetFromPolygons(v, triangles=f, transform=vdb.createLinearTransform(float(sys.argv[2])),
                                                halfWidth=float(sys.argv[3]))
print(grid.activeVoxelCount())
"""
SYSTEM_PYTHON = "/usr/bin/python3"


def _openvdb(path, voxel_size: float, width: float) -> dict | None:
    """OpenVDB's level set of the mesh in a child process of the system python (None: no pyopenvdb)."""
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import pyopenvdb"], capture_output=True)
    if probe.returncode:
        return None
    runs = [_measured([SYSTEM_PYTHON, "-c", OPENVDB, path, repr(voxel_size), width]) for _ in range(2)]
    line, best = min(runs, key=lambda r: r[1]["wall"])
    return {"whole_process_s": best["wall"], "walls": [round(r[1]["wall"], 2) for r in runs], "cpu_s": best["cpu"],
            "peak_mib": best["peak_mib"], "active_voxels": int(line)}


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


# the shared folder beside the checkout (bench/run.py), or beside the worktrees' folder
_SHARED = [ROOT.parent / "shared" / "meshes" / "stanford-bunny.obj", ROOT.parent.parent / "shared" / "meshes" /
           "stanford-bunny.obj"]
BUNNY = next((p for p in _SHARED if p.is_file()), None) or next(p for p in mesh_files() if p.stem == "scan-with-holes")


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
                           dense_peak_mib=dense["peak_mib"],
                           same_band_blocks=dense["band_blocks"] == sparse["band_blocks"])
            report(f"sparse_bunny_N{n}_s{stride}_b{width:g}", **row, load=os.getloadavg()[0])
            if stride == 8:
                from envbake import band, mesh
                from envbake.options import SdfOptions
                grid = band.grid_for(mesh.load_mesh(BUNNY), SdfOptions(resolution=n), stride, width)
                vdb = _openvdb(BUNNY, grid.voxel_size, width)
                if vdb:
                    report(f"openvdb_bunny_N{n}_b{width:g}", **vdb, load=os.getloadavg()[0])
    for stride, width in ((8, 3.0), (7, 4.0)) if 512 in sizes else ():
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
