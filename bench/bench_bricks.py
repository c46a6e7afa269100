"""bench_bricks: `envbake sdf --sparse` (brick volume, r8, band 4, 3 mips) on the Stanford bunny (from
../shared; else its stand-in of tests/meshes.py) beside the dense r16f file at the same N.

    python bench/bench_bricks.py [N ...]          (default 128 256 512)

Per N, two whole processes of each (the wall time of both, so a loaded machine shows), the child's
peak memory (ru_maxrss), the bytes of every file and the bricks per mip (from the sidecar), and the
load average. Prints one JSON row per N.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from run import envbake_cmd, mesh_files  # noqa: E402

# ../shared from the main checkout or a worktree beside it (ENVBAKE_MESH names another mesh)
SHARED = [Path(os.environ["ENVBAKE_MESH"])] if "ENVBAKE_MESH" in os.environ else \
    [p / "shared" / "meshes" / "stanford-bunny.obj" for p in (HERE.parents[1], HERE.parents[2])]
BUNNY = next((p for p in SHARED if p.is_file()), None) or \
    next(p for p in mesh_files() if p.stem in ("stanford-bunny", "scan-with-holes"))


def run(args) -> tuple[float, int]:
    """(wall seconds, peak RSS bytes) of one child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if status:
        raise SystemExit(f"{' '.join(map(str, args))} failed: {proc.stderr.read().decode()}")
    return wall, usage.ru_maxrss * 1024


def row(n: int, folder: Path) -> dict:
    out = folder / f"bunny{n}.ktx2"
    sparse = [run(envbake_cmd("sdf", BUNNY, "--sparse", "--format", "r8", "--band", 4, "--mips", 3,
                              "--resolution", n, "-o", out)) for _ in range(2)]
    record = json.loads((folder / f"bunny{n}.ktx2.json").read_text())
    files = {record["atlas"]["file"]: 0, **{m["file"]: 0 for m in record["mips"]}, out.name + ".json": 0}
    for name in files:
        files[name] = (folder / name).stat().st_size
    dense_path = folder / f"dense{n}.ktx2"
    dense = [run(envbake_cmd("sdf", BUNNY, "--format", "r16f", "--resolution", n, "--max-voxels", 2 ** 31,
                             "-o", dense_path)) for _ in range(2)]
    dense_bytes = dense_path.stat().st_size
    dense_path.unlink()
    total = sum(files.values())
    return {"name": f"bricks_bunny_N{n}", "mesh": BUNNY.name, "sparse_s": [round(t, 2) for t, _ in sparse],
            "sparse_peak_mib": round(max(m for _, m in sparse) / 2 ** 20), "dense_r16f_s": [round(t, 2) for t, _ in dense],
            "dense_peak_mib": round(max(m for _, m in dense) / 2 ** 20), "files": files, "sparse_bytes": total,
            "dense_r16f_bytes": dense_bytes, "ratio": round(dense_bytes / total, 1),
            "bricks_per_mip": [m["count"] for m in record["mips"]], "atlas": record["atlas"]["size"],
            "load_avg": [round(x, 2) for x in os.getloadavg()]}


def main(argv: list[str]) -> int:
    sizes = [int(a) for a in argv] or [128, 256, 512]
    with tempfile.TemporaryDirectory() as folder:
        for n in sizes:
            print(json.dumps(row(n, Path(folder))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
