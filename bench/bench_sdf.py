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
  sdf_bunny_scaling_N128/256/512  whole process at each N (median of 3), each as a ratio to the
                   previous N, and the load average after its runs; at N = 512 also the process's
                   peak memory (ru_maxrss) beside the size of the file it writes. All taken before
                   any in-process bake of the bench (run_scaling).
  sdf_bunny_kernels_N*  each kernel's time inside one bake in a child process (the queue drained
                   after every launch), the host's share (bake less kernels) and the tiles baked.
  sdf_accuracy_*   every voxel of an N = 32 grid (R32F) against Open3D's exact unsigned distance and
                   the exact winding number (tests/reference/sdf.py, sum of solid angles).
  sdf_bunny1m_*    the bunny subdivided twice with trimesh (1.1M triangles, written as an OBJ under
                   bench/results/meshes): whole process at N = 128 (median of 3) and its peak memory
                   (the child's ru_maxrss) beside Open3D's whole process (load the OBJ, build the
                   scene, compute_signed_distance on the same voxel centres, in a child process);
                   in-process: OBJ parse, from_arrays (alone, and with the topology report its
                   thread computes), grid_for, the BVH build by stage, the
                   distance and winding kernels; exactness on 2000 random voxels (see _bunny1m).
"""

from __future__ import annotations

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


OPEN3D_CHILD = """
import sys
import numpy as np
import open3d as o3d
path, nx, ny, nz, ox, oy, oz, h = sys.argv[1:]
mesh = o3d.io.read_triangle_mesh(path)
scene = o3d.t.geometry.RaycastingScene()
scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
k, j, i = np.meshgrid(np.arange(int(nz)), np.arange(int(ny)), np.arange(int(nx)), indexing="ij")
points = (np.stack([i, j, k], axis=-1).reshape(-1, 3) + 0.5) * float(h) + [float(ox), float(oy), float(oz)]
d = scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
print(float(d.min()))
"""

PEAK_CHILD = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def _peak_gb(args) -> float:
    """Peak resident memory of the process `args` (its ru_maxrss, through a fresh parent), GB."""
    import subprocess
    out = subprocess.run([sys.executable, "-c", PEAK_CHILD, *map(str, args)], check=True,
                         capture_output=True, text=True).stdout
    return int(out.split()[-1]) * 1024 / 1e9


def _bunny1m_obj() -> Path:
    """BUNNY subdivided twice (trimesh's midpoint subdivision: the same surface, 16x the triangles),
    written once as an OBJ under bench/results/meshes."""
    path = HERE / "results" / "meshes" / f"{BUNNY.stem}-subdivided-x2.obj"
    if not path.exists():
        import trimesh
        loaded = trimesh.load(str(BUNNY), process=False, force="mesh")
        v, f = loaded.vertices, loaded.faces
        for _ in range(2):
            v, f = trimesh.remesh.subdivide(v, f)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        trimesh.Trimesh(v, f, process=False).export(str(tmp), file_type="obj")
        tmp.replace(path)
    return path


def _bunny1m(report):
    """The 1.1M-triangle bunny at N = 128: envbake and Open3D whole process, envbake's parts, and
    exactness. The exact references use BUNNY's own triangles: midpoint subdivision keeps the
    surface, so its distances and winding numbers are those of the subdivided mesh, and brute
    force over 69k triangles is affordable."""
    from envbake import bvh, mesh as mesh_module, runtime, sdf
    from tests.reference import sdf as ref

    path = _bunny1m_obj()
    opts = sdf.SdfOptions(resolution=128)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.ktx2"
        cmd = envbake_cmd("sdf", path, "-o", out, "--resolution", 128)
        time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 16), repeat=1)  # program cache
        whole = time_process(cmd, repeat=3)
        peak = _peak_gb(cmd)
        first = out.read_bytes()
        time_process(cmd, repeat=1)
        identical = out.read_bytes() == first
    mesh = mesh_module.load_mesh(path)
    grid = sdf.grid_for(mesh, opts)
    row = {"triangles": mesh.report["triangles"], "obj_mb": path.stat().st_size / 1e6, "envbake_s": whole,
           "envbake_peak_gb": peak, "byte_identical": identical}
    o3d_args = [str(a) for a in (sys.executable, "-c", OPEN3D_CHILD, path, *grid.dims, *grid.origin,
                                 grid.voxel_size)]
    try:
        import open3d  # noqa: F401
        t_o3d = time_process(o3d_args, repeat=1)
        row.update(open3d_s=t_o3d, open3d_over_envbake=t_o3d / whole, open3d_peak_gb=_peak_gb(o3d_args))
    except ImportError as exc:
        row.update(open3d=f"unavailable ({exc})")
    report("sdf_bunny1m_N128", **row)

    # Where the time goes, in-process (medians of 3).
    rt = runtime.get()
    unit = sdf._power_of_two_below(grid.voxel_size)
    centre = 0.5 * (np.asarray(grid.bounds_min) + np.asarray(grid.bounds_max))
    local = (mesh.vertices - centre) / unit
    points = np.zeros((len(local), 4), np.float32)
    points[:, :3] = local
    faces32 = mesh.faces.astype(np.int32)
    device_points = rt.to_device(points)
    order, keys = bvh._morton_order(rt, device_points, faces32, points)
    tree = bvh._radix_tree(rt, keys)
    lanes, packet_start = bvh._collapse(*tree)

    def timed(fn):
        return median_time(lambda: (fn(), rt.finish()), repeat=3)

    vertices, faces = mesh_module._read(path)
    parts = {
        "parse_s": median_time(lambda: mesh_module._read(path), repeat=3),
        "from_arrays_s": median_time(lambda: mesh_module.from_arrays(vertices, faces), repeat=3),
        # the topology report: on a thread that the whole process overlaps with the BVH build
        "from_arrays_and_report_s": median_time(lambda: mesh_module.from_arrays(vertices, faces).report, repeat=3),
        "grid_for_s": median_time(lambda: sdf.grid_for(mesh, opts), repeat=3),
        "bvh_s": timed(lambda: bvh.build_bvh(local, mesh.faces, rt=rt)),
        "bvh_morton_sort_s": timed(lambda: bvh._morton_order(rt, device_points, faces32, points)),
        "bvh_radix_tree_s": timed(lambda: bvh._radix_tree(rt, keys)),
        "bvh_collapse_s": timed(lambda: bvh._collapse(*tree)),
        "bvh_packets_s": timed(lambda: bvh._packets(local, faces32[order], packet_start)),
    }
    parts["bvh_lanes_s"] = parts["bvh_s"] - sum(parts[k] for k in ("bvh_morton_sort_s", "bvh_radix_tree_s",
                                                                   "bvh_collapse_s", "bvh_packets_s"))
    unsigned = median_time(lambda: sdf.bake(mesh, sdf.SdfOptions(resolution=128, sign="none"), grid=grid), repeat=3)
    signed = median_time(lambda: sdf.bake(mesh, opts, grid=grid), repeat=3)
    parts.update(distance_kernels_s=unsigned - parts["bvh_s"], winding_s=signed - unsigned)
    report("sdf_bunny1m_N128_split", **parts)
    report("sdf_bunny1m_kernels_N128", **_kernel_times(mesh, 128))  # each kernel's seconds in one bake

    # Exactness on 2000 random voxels of the N = 128 volume.
    volume, grid = sdf.bake(mesh, sdf.SdfOptions(resolution=128, format="r32f"), grid=grid)
    rng = np.random.default_rng(18)
    pick = rng.integers(0, volume.size, 2000)
    nx, ny, nz = grid.dims
    ijk = np.stack([pick % nx, (pick // nx) % ny, pick // (nx * ny)], axis=1)
    centres = grid.centres(ijk)
    coarse = mesh_module.load_mesh(BUNNY)
    tris = coarse.vertices[coarse.faces]
    exact = ref.distance(centres, tris)
    w = ref.winding_number(centres, tris)
    got = volume.reshape(-1)[pick]
    diag = float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))
    report("sdf_bunny1m_exactness", voxels=len(pick),
           max_dist_err_over_diag=float(np.abs(np.abs(got) - exact).max() / diag),
           sign_agreement=float(((got < 0) == (np.abs(w) > 0.5)).mean()))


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


KERNEL_TIMES_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
import bench_sdf
from envbake.mesh import load_mesh
print(json.dumps(bench_sdf._kernel_times(load_mesh(bench_sdf.BUNNY), int(sys.argv[2]))))
"""


ROUNDS = 5  # whole-process runs at each N, interleaved


def run_scaling(report):
    """The 69k bunny at N = 128, 256, 512: whole process, ratio per doubling, peak memory, kernels.

    Every whole-process time is taken first, in ROUNDS rounds of one run at each N (medians per N),
    so a slow spell of a shared VM (seen to last tens of seconds and double a run) weighs on every N
    alike rather than on one; the kernel times each in a child of their own, so no bake of this
    process (its device context, its arrays) lives beside a timed one. load_1min: the machine's load
    average after the rounds (a 2-core machine shared with other work reads slow there)."""
    import json
    import os
    import statistics
    import subprocess

    runs = {n: [] for n in (128, 256, 512)}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bunny_sdf.ktx2"
        time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 16), repeat=1)  # warm the cache
        for _ in range(ROUNDS):
            for n in runs:
                runs[n].append(time_process(envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", n), repeat=1))
        load = os.getloadavg()[0]
        cmd = envbake_cmd("sdf", BUNNY, "-o", out, "--resolution", 512)
        peak = {"peak_mb": _peak_gb(cmd) * 1e9 / 2 ** 20, "output_file_mb": out.stat().st_size / 2 ** 20}
    previous = None
    for n, times in runs.items():
        t = statistics.median(times)
        row = {"envbake_s": t, "runs_s": " ".join(f"{x:.2f}" for x in times), "load_1min": load}
        if previous:
            row["cost_over_previous_N"] = t / previous
        report(f"sdf_bunny_scaling_N{n}", **row, **(peak if n == 512 else {}))
        previous = t
    for n in runs:
        kernels = subprocess.run([sys.executable, "-c", KERNEL_TIMES_CHILD, str(HERE), str(n)], check=True,
                                 capture_output=True, text=True, cwd=ROOT).stdout
        report(f"sdf_bunny_kernels_N{n}", **json.loads(kernels.splitlines()[-1]))


def run(report):
    run_scaling(report)  # first: whole-process times before this process opens a device (_bunny1m's split)
    _bunny1m(report)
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
