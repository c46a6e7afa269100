"""bench_vdb: `envbake sdf MESH -o NAME.vdb` beside OpenVDB's FloatGrid.createLevelSetFromPolygons
(Debian python3-openvdb, through the system python: bench/openvdb_level_set.py) on the Stanford
bunny (../shared/meshes, or ENVBAKE_BENCH_MESH; else the test suite's stand-in), band 3 voxels, at
N = 128, 256, 512 (ENVBAKE_BENCH_VDB_N="128 256" to choose), both at envbake's voxel size with
their voxels on envbake's voxel centres.

Rows vdb_bunny_N*:
  envbake_s, openvdb_s  whole process (start-up, OBJ read, conversion, write), median of 2 runs each,
                        interleaved; openvdb_convert_s its createLevelSetFromPolygons alone.
  *_mb, *_half_mb       file sizes (float; half floats: envbake --format r16f, OpenVDB saveFloatAsHalf).
  *_active              active voxels.
  openvdb_sign_vs_envbake  share of OpenVDB's active voxels whose sign is envbake's (winding number).
  *_sign_exact, *_max_err_voxels  on SAMPLE random active voxels of each file: share whose sign is
                        the exact winding number's (|w| > 0.5 inside, float64 brute force,
                        tests/reference/sdf.py), and the largest |value| - exact distance, in voxels.
  load                  the 1-minute load average after the row's runs (2 cores, shared).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
from run import SHARED_MESHES, envbake_cmd, median_time  # noqa: E402

SYSTEM_PYTHON = "/usr/bin/python3"
SAMPLE = 600        # voxels per file checked against the float64 brute-force reference
HALF_WIDTH = 3.0


def _mesh() -> Path:
    if os.environ.get("ENVBAKE_BENCH_MESH"):
        return Path(os.environ["ENVBAKE_BENCH_MESH"])
    bunny = SHARED_MESHES / "stanford-bunny.obj"
    if bunny.exists():
        return bunny
    from tests import meshes
    folder = HERE / "results" / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    return meshes.obj_path("scan-with-holes", folder)


def _openvdb_args(mesh: Path, side: dict, out: Path, *extra) -> list[str]:
    h = side["voxel_size"]
    first = [o + 0.5 * h for o in side["origin"]]   # envbake's voxel (0, 0, 0) centre is index (0, 0, 0)
    return [SYSTEM_PYTHON, str(HERE / "openvdb_level_set.py"), str(mesh), repr(h), *map(repr, first),
            str(HALF_WIDTH), str(out), *map(str, extra)]


def _probe_dense(path: Path, dims, folder: Path) -> np.ndarray:
    """Every voxel of envbake's .vdb as pyopenvdb reads it, (x, y, z)."""
    req, out = folder / "probe.json", folder / "probe.npz"
    req.write_text(json.dumps({"file": str(path), "grid": json.loads(Path(f"{path}.json").read_text())["grid_name"],
                               "dense": list(dims)}))
    subprocess.run([SYSTEM_PYTHON, str(ROOT / "tests" / "openvdb_probe.py"), str(req), str(out)], check=True)
    with np.load(out) as data:
        return data["dense"]


def _exact(mesh: Path, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float64 brute force: unsigned distance and winding number at `centres`."""
    from envbake.mesh import load_mesh
    from tests.reference.sdf import distance, winding_number

    m = load_mesh(mesh)
    triangles = m.vertices.astype(np.float64)[m.faces]
    return distance(centres, triangles, chunk=4_000_000), winding_number(centres, triangles, chunk=4_000_000)


def _sample_errors(mesh, coords, values, side, rng) -> dict:
    pick = rng.choice(len(coords), min(SAMPLE, len(coords)), replace=False)
    h = side["voxel_size"]
    centres = np.asarray(side["origin"]) + (coords[pick] + 0.5) * h
    dist, wind = _exact(mesh, centres)
    v = values[pick].astype(np.float64)
    return {"sign_exact": float(np.mean((v < 0) == (np.abs(wind) > 0.5))),
            "max_err_voxels": float(np.abs(np.abs(v) - dist).max() / h)}


def _row(mesh: Path, n: int, folder: Path) -> dict:
    ours, theirs = folder / f"envbake_{n}.vdb", folder / f"openvdb_{n}.vdb"
    run = lambda args: subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # noqa
    envbake = envbake_cmd("sdf", mesh, "-o", ours, "--resolution", n)
    run(envbake)  # the sidecar gives OpenVDB the voxel size and origin
    side = json.loads(Path(f"{ours}.json").read_text())
    openvdb = _openvdb_args(mesh, side, theirs)
    times = {"envbake": [], "openvdb": []}
    for _ in range(2):
        times["envbake"].append(median_time(lambda: run(envbake), 1))
        times["openvdb"].append(median_time(lambda: run(openvdb), 1))
    half, theirs_half, dump = folder / f"envbake_{n}_half.vdb", folder / f"openvdb_{n}_half.vdb", folder / "ov.npz"
    run(envbake_cmd("sdf", mesh, "-o", half, "--resolution", n, "--format", "r16f"))
    converted = json.loads(subprocess.run(_openvdb_args(mesh, side, theirs, "--half", theirs_half, "--dump", dump),
                                          check=True, capture_output=True, text=True).stdout.splitlines()[-1])
    row = {"envbake_s": float(np.median(times["envbake"])), "openvdb_s": float(np.median(times["openvdb"])),
           "openvdb_convert_s": converted["convert_s"]}
    row["openvdb_over_envbake"] = row["openvdb_s"] / row["envbake_s"]
    row |= {"envbake_mb": ours.stat().st_size / 1e6, "openvdb_mb": theirs.stat().st_size / 1e6,
            "envbake_half_mb": half.stat().st_size / 1e6, "openvdb_half_mb": theirs_half.stat().st_size / 1e6}
    dense = _probe_dense(ours, side["dims"], folder)                        # [x][y][z]
    with np.load(dump) as d:
        ov_coords, ov_values = d["coords"], d["values"]
    inside_grid = np.all((ov_coords >= 0) & (ov_coords < np.array(side["dims"])), axis=1)
    c = ov_coords[inside_grid]
    row["openvdb_sign_vs_envbake"] = float(np.mean((ov_values[inside_grid] < 0) == (dense[c[:, 0], c[:, 1], c[:, 2]] < 0)))
    active = np.argwhere(np.abs(dense) < np.float32(HALF_WIDTH * side["voxel_size"]))
    row |= {"envbake_active": len(active), "openvdb_active": converted["active_voxels"]}
    rng = np.random.default_rng(n)
    for name, (coords, values) in {"envbake": (active, dense[tuple(active.T)]), "openvdb": (ov_coords, ov_values)}.items():
        row |= {f"{name}_{k}": v for k, v in _sample_errors(mesh, coords, values, side, rng).items()}
    row["load"] = os.getloadavg()[0]
    return row


def run(report):
    if not Path(SYSTEM_PYTHON).exists() or subprocess.run([SYSTEM_PYTHON, "-c", "import pyopenvdb"]).returncode:
        print("  bench_vdb: skipped: python3-openvdb (pyopenvdb for /usr/bin/python3) is not installed")
        return
    mesh = _mesh()
    sizes = [int(n) for n in os.environ.get("ENVBAKE_BENCH_VDB_N", "128 256 512").split()]
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            report(f"vdb_{mesh.stem}_N{n}", **_row(mesh, n, Path(tmp)))
