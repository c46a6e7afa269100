"""bench_sdf: `envbake sdf` on the Stanford bunny (from ../shared; else its 62k-triangle stand-in of
tests/meshes.py) beside Open3D and mesh2sdf, plus full-grid accuracy on six meshes (run.mesh_files).

Rows:
  sdf_bunny_N128   whole process (python -m envbake sdf ...), median of 3, beside Open3D's
                   RaycastingScene.compute_signed_distance (exact distance, parity sign) and mesh2sdf
                   on the same voxel centres (mesh2sdf: its own N^3 cube at the same N), in-process
                   times that include building their scenes; ratios are reference / envbake.
  sdf_bunny_N256   whole process at N = 256 and its cost relative to N = 128.
  sdf_bunny_N128_split  where the N = 128 time goes, in-process (median of 3): start-up and imports
                   (a process that only imports envbake.cli), mesh load, BVH build, distance kernels
                   (bake without sign less the BVH), winding sign (bake less bake without sign), and
                   encode + write (sdf() less bake).
  sdf_bunny_scaling_N128/256/512  whole process at each N (median of 3; 1 at N = 512), each as a
                   ratio to the previous N; at N = 512 also the process's peak memory (ru_maxrss)
                   beside the size of the file it writes.
  sdf_bunny_kernels_N*  each kernel's time inside one in-process bake (the queue drained after
                   every launch), the host's share (bake less kernels) and the tiles baked.
  sdf_accuracy_*   every voxel of an N = 32 grid (R32F) against Open3D's exact unsigned distance and
                   the exact winding number (tests/reference/sdf.py, sum of solid angles).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
from run import envbake_cmd, median_time, mesh_files, time_process  # noqa: E402

MESH_FILES = mesh_files()
BUNNY = next(p for p in MESH_FILES if p.stem in ("stanford-bunny", "scan-with-holes"))


def _voxel_centres(grid) -> np.ndarray:
    nx, ny, nz = grid.dims
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return grid.centres(np.stack([i, j, k], axis=-1)).reshape(-1, 3)


def _open3d_signed(vertices, faces, points):
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    return scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _open3d_unsigned(vertices, faces, points):
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _mesh2sdf(vertices, faces, n):
    import mesh2sdf
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    scale = 1.8 / (hi - lo).max()  # mesh2sdf wants the mesh inside [-1, 1]
    v = (vertices - 0.5 * (lo + hi)) * scale
    return mesh2sdf.compute(v, faces, n, fix=False, level=2.0 / n)


def _split(mesh) -> dict:
    from envbake import sdf
    from envbake.mesh import load_mesh

    opts = sdf.SdfOptions(resolution=128)
    grid = sdf.make_grid(mesh.vertices[np.unique(mesh.faces)], opts)
    centre = 0.5 * (np.asarray(grid.bounds_min) + np.asarray(grid.bounds_max))
    with tempfile.TemporaryDirectory() as tmp:
        t = {"startup_imports_s": time_process([sys.executable, "-c", "import envbake.cli"], repeat=3),
             "load_s": median_time(lambda: load_mesh(BUNNY), repeat=3),
             "bvh_s": median_time(lambda: sdf.build_bvh(mesh.vertices - centre, mesh.faces), repeat=3)}
        unsigned = median_time(lambda: sdf.bake(mesh, sdf.SdfOptions(resolution=128, sign="none")), repeat=3)
        signed = median_time(lambda: sdf.bake(mesh, opts), repeat=3)
        whole = median_time(lambda: sdf.sdf(mesh, Path(tmp) / "b.ktx2", opts), repeat=3)
    t.update(distance_s=unsigned - t["bvh_s"], winding_s=signed - unsigned, encode_write_s=whole - signed)
    return t


_PEAK = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
         "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)")


def _kernel_times(mesh, n) -> dict:
    """Seconds per kernel in one bake at N = n (each launch waited for), and the rest (host)."""
    from envbake import runtime, sdf

    rt = runtime.get()
    plain, spent = rt.run, {}

    def timed(name, *args, **kw):
        rt.finish()
        t = time.perf_counter()
        event = plain(name, *args, **kw)
        rt.finish()
        spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
        return event

    tiles = []
    rt.run = timed
    try:
        t = time.perf_counter()
        sdf.bake(mesh, sdf.SdfOptions(resolution=n), progress=lambda done, total: tiles.append(done))
        whole = time.perf_counter() - t
    finally:
        rt.run = plain
    return {**{f"{k}_s": v for k, v in spent.items()}, "host_s": whole - sum(spent.values()),
            "bake_s": whole, "tiles": len(tiles)}


def run_scaling(report):
    """The 69k bunny at N = 128, 256, 512: whole process, ratio per doubling, peak memory, kernels."""
    from envbake.mesh import load_mesh

    mesh = load_mesh(BUNNY)
    previous = None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bunny_sdf.ktx2"
        time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 16), repeat=1)  # warm the cache
        for n in (128, 256, 512):
            cmd = envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", n)
            t = time_process(cmd, repeat=3 if n < 512 else 1)
            row = {"envbake_s": t}
            if previous:
                row["cost_over_previous_N"] = t / previous
            if n == 512:
                peak = subprocess.run([sys.executable, "-c", _PEAK, *map(str, cmd)], check=True,
                                      capture_output=True, text=True).stdout
                row.update(peak_mb=int(peak.split()[-1]) / 2 ** 20, output_file_mb=out.stat().st_size / 2 ** 20)
            report(f"sdf_bunny_scaling_N{n}", **row)
            report(f"sdf_bunny_kernels_N{n}", **_kernel_times(mesh, n))
            previous = t


def run(report):
    run_scaling(report)
    from envbake import sdf
    from envbake.mesh import load_mesh

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bunny_sdf.ktx2"
        # warm the OpenCL program cache once, as a user's second run would find it
        time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 16), repeat=1)
        t128 = time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 128), repeat=3)
        t256 = time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 256), repeat=1)

    mesh = load_mesh(BUNNY)
    _, grid = sdf.bake(mesh, sdf.SdfOptions(resolution=16))
    grid = sdf.make_grid(mesh.vertices[np.unique(mesh.faces)], sdf.SdfOptions(resolution=128))
    points = _voxel_centres(grid)
    row = {"envbake_s": t128, "voxels": int(np.prod(grid.dims)), "triangles": mesh.report["triangles"]}
    try:
        t_o3d = median_time(lambda: _open3d_signed(mesh.vertices, mesh.faces, points), repeat=1)
        row.update(open3d_s=t_o3d, open3d_over_envbake=t_o3d / t128)
    except ImportError as exc:
        row.update(open3d=f"unavailable ({exc})")
    try:
        t_m2s = median_time(lambda: _mesh2sdf(mesh.vertices, mesh.faces, 128), repeat=1)
        row.update(mesh2sdf_s=t_m2s, mesh2sdf_over_envbake=t_m2s / t128)
    except ImportError as exc:
        row.update(mesh2sdf=f"unavailable ({exc})")
    report("sdf_bunny_N128", **row)
    report("sdf_bunny_N256", envbake_s=t256, cost_over_N128=t256 / t128)
    report("sdf_bunny_N128_split", **_split(mesh))

    from tests.reference import sdf as ref
    for path in MESH_FILES:
        name = path.stem
        mesh = load_mesh(path)
        t = time.perf_counter()
        volume, grid = sdf.bake(mesh, sdf.SdfOptions(resolution=32, format="r32f"))
        bake_s = time.perf_counter() - t
        points = _voxel_centres(grid)
        got = volume.reshape(-1)
        diag = float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))
        try:
            exact = _open3d_unsigned(mesh.vertices, mesh.faces, points)
        except ImportError:
            exact = ref.distance(points, mesh.vertices[mesh.faces])
        w = ref.winding_number(points, mesh.vertices[mesh.faces])
        far = exact > 0.5 * grid.voxel_size
        agree = float(((got < 0) == (np.abs(w) > 0.5))[far].mean())
        report(f"sdf_accuracy_{name}", voxels=len(got), max_dist_err_over_diag=float(np.abs(np.abs(got) - exact).max() / diag),
               sign_agreement=agree, sign_disagreeing=int(((got < 0) != (np.abs(w) > 0.5))[far].sum()),
               bake_s=bake_s)
