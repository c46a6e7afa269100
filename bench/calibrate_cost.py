"""Fit envbake.cost's coefficients on this machine: bakes of every kind at a few sizes, each timed in
one process with one PoCL thread (as each worker of `envbake build -j 2` on 2 cores), kernels
compiled beforehand (a tiny bake of each kind first), CPU seconds of the process (every thread: a
busy machine stretches wall time, much less CPU time). Per kind a non-negative least-squares fit
of the relative error over the kind's work amounts (envbake.cost.*_terms); block encoders and
zstd from the extra seconds over the plain bake of the same cube. Prints the constants to paste
into envbake/cost.py and every case's error; `--check` only reports the errors of the constants
cost.py has now. Writes bench/results/cost_calibration.json.

    nice python bench/calibrate_cost.py [--check] [--kinds sdf,lut]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

if os.environ.get("POCL_MAX_PTHREAD_COUNT") != "1":  # before pyopencl is loaded: re-run with one thread
    os.environ["POCL_MAX_PTHREAD_COUNT"] = "1"
    os.execv(sys.executable, [sys.executable, *sys.argv])

from run import HDRI_DIR, ROOT, mesh_files  # noqa: E402

from envbake import cost, memory  # noqa: E402
from envbake.stages import STAGES, job_seconds  # noqa: E402

LONG = 3.0  # seconds: a bake this long is timed once
BLOCKS = [(fmt, q) for fmt in ("bc6h", "astc-hdr-4x4", "astc-hdr-6x6") for q in ("fast", "normal", "best")]


def _resized(source: Path, width: int, folder: Path) -> Path:
    """`source` resampled to width x width / 2 (OpenImageIO), an input of another size."""
    import OpenImageIO as oiio

    out = folder / f"{source.stem}_{width}.exr"
    buf = oiio.ImageBufAlgo.resize(oiio.ImageBuf(str(source)), roi=oiio.ROI(0, width, 0, width // 2, 0, 1, 0, 3))
    assert buf.write(str(out)), oiio.geterror()
    return out


def cases(folder: Path, kinds: set[str]) -> list[tuple[str, str, list[str], dict]]:
    """(kind, label, inputs, options) of every bake to time."""
    hdris = sorted(HDRI_DIR.glob("*.exr"))
    sunset = HDRI_DIR / "sunset.exr"
    small, large = _resized(sunset, 512, folder), _resized(sunset, 2048, folder)
    meshes = list(mesh_files()) + [ROOT / "sample_meshes" / "torus.obj"]
    out = []
    if "lut" in kinds:
        out += [("lut", f"size {n} samples {s}", [], {"size": n, "samples": s})
                for n in (128, 512, 1024) for s in (8, 24)]
    if "cubemap" in kinds:
        out += [("cubemap", f"{p.name} face {n}", [str(p)], {"face_size": n})
                for p in (small, sunset, large) for n in (64, 256, 512, 1024)]
        out += [("cubemap", f"sunset.exr face 128 {f} {q}", [str(sunset)], {"face_size": 128, "format": f, "quality": q})
                for f, q in BLOCKS]
        out.append(("cubemap", "sunset.exr face 512 zstd 3", [str(sunset)], {"face_size": 512, "zstd": 3}))
    if "prefilter" in kinds:
        out += [("prefilter", f"{p.name} face {n}", [str(p)], {"face_size": n})
                for p in hdris for n in (64, 128, 256, 512)]
        out += [("prefilter", f"{p.name} face {n}", [str(p)], {"face_size": n}) for p in (small, large) for n in (128, 512)]
        out += [("prefilter", f"{p.name} face {n} {m}", [str(p)], {"face_size": n, **o})
                for p in (sunset, hdris[0]) for n in (128, 256, 512)
                for m, o in (("fis", {"method": "fis"}), ("beckmann", {"ndf": "beckmann"}))]
    if "sdf" in kinds:
        out += [("sdf", f"{Path(m).name} resolution {n}", [str(m)], {"resolution": n})
                for m in meshes for n in (128, 256, 448)]
    return out


def _warm(folder: Path) -> None:
    """One tiny bake of each kind: kernels compiled and loaded, imports done."""
    sunset, mesh = HDRI_DIR / "sunset.exr", ROOT / "sample_meshes" / "torus.obj"
    for kind, inputs, options in (("lut", [], {"size": 8}), ("cubemap", [sunset], {"face_size": 8}),
                                  ("prefilter", [sunset], {"face_size": 8}), ("sdf", [mesh], {"resolution": 16})):
        _bake(kind, inputs, options, folder)
    for fmt, quality in BLOCKS:
        _bake("cubemap", [sunset], {"face_size": 8, "format": fmt, "quality": quality}, folder)


def _bake(kind: str, inputs: list, options: dict, folder: Path, repeat: int = 1) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one bake, the least of `repeat` runs (other processes on the
    cores stretch a run; nothing makes one shorter)."""
    stage = STAGES[kind]
    output = folder / ("out_ibl" if kind == "prefilter" else "out.ktx2")
    runs = []
    for _ in range(repeat):
        cpu, wall = time.process_time(), time.perf_counter()
        stage.function()(*map(str, inputs), str(output), stage.options(**options))
        runs.append((time.process_time() - cpu, time.perf_counter() - wall))
        if runs[-1][0] > LONG:
            break
    return min(runs)


def _terms(kind: str, inputs: list, options) -> dict[str, float]:
    stage = STAGES[kind]
    if stage.input == "hdri":
        return stage.work(memory.read_header(inputs[0]), options, "ktx2")
    return stage.work(cost.mesh_scan(inputs[0]) if stage.input == "mesh" else None, options, None)


def fit(rows: list[dict]) -> tuple[dict, dict, float]:
    """(SECONDS, ENCODE, ZSTD) from the measured rows."""
    import numpy as np
    from scipy.optimize import nnls

    seconds = {}
    for kind, names in cost.SECONDS.items():
        plain = [r for r in rows if r["kind"] == kind and set(r["terms"]) <= set(names)]
        if not plain:
            seconds[kind] = dict(names)
            continue
        a = np.array([[r["terms"].get(n, 0.0) / r["cpu"] for n in names] for r in plain])
        scale = a.max(axis=0)
        scale[scale == 0] = 1
        x, _ = nnls(a / scale, np.ones(len(plain)))
        seconds[kind] = {n: float(v) for n, v in zip(names, x / scale)}
    encode, zstd = {}, []
    for r in rows:
        extra = {n: v for n, v in r["terms"].items() if n not in cost.SECONDS[r["kind"]]}
        if len(extra) != 1:
            continue
        (name, amount), = extra.items()
        plain = sum(seconds[r["kind"]][n] * v for n, v in r["terms"].items() if n in seconds[r["kind"]])
        rate = max(0.0, r["cpu"] - plain) / amount
        (zstd.append(rate) if name == "zstd bytes" else encode.setdefault(name, []).append(rate))
    return seconds, {n: statistics.median(v) for n, v in encode.items()}, statistics.median(zstd) if zstd else cost.ZSTD


def errors(rows: list[dict]) -> dict[str, dict]:
    """Per kind: median and worst of estimated / measured - 1 (a signed ratio; worst by magnitude)."""
    out = {}
    for kind in sorted({r["kind"] for r in rows}):
        errs = [r["estimated"] / r["cpu"] - 1 for r in rows if r["kind"] == kind]
        out[kind] = {"bakes": len(errs), "median_abs": statistics.median(map(abs, errs)),
                     "worst": max(errs, key=abs)}
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--check", action="store_true", help="report cost.py's constants' errors, fit nothing")
    parser.add_argument("--kinds", default="lut,cubemap,prefilter,sdf")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _warm(folder)
        for kind, label, inputs, options in cases(folder, set(args.kinds.split(","))):
            opts = STAGES[kind].options(**options)
            cpu, wall = _bake(kind, inputs, options, folder, repeat=2)
            rows.append({"kind": kind, "label": label, "cpu": cpu, "wall": wall, "terms": _terms(kind, inputs, opts),
                         "options": options})
            print(f"  {kind:9} {label:40} cpu {cpu:7.3f} s  wall {wall:7.3f} s", flush=True)
        if not args.check:
            cost.SECONDS, cost.ENCODE, cost.ZSTD = fit(rows)
        for r in rows:
            r["estimated"] = cost.estimate(r["terms"], r["kind"])
        # the build's own entry point agrees with the terms timed here
        assert abs(job_seconds("lut", [], "x.ktx2", STAGES["lut"].options(), folder)
                   - cost.estimate(cost.lut_terms(STAGES["lut"].options()), "lut")) < 1e-12
    for r in rows:
        print(f"  {r['kind']:9} {r['label']:40} measured {r['cpu']:7.3f} s  estimated {r['estimated']:7.3f} s  "
              f"{r['estimated'] / r['cpu'] - 1:+.0%}")
    summary = errors(rows)
    for kind, e in summary.items():
        print(f"  {kind}: {e['bakes']} bakes, error median {e['median_abs']:.0%}, worst {e['worst']:+.0%}")
    if not args.check:
        print("SECONDS = " + json.dumps(cost.SECONDS, indent=4).replace("}", "}"))
        print("ENCODE = " + json.dumps(cost.ENCODE, indent=4))
        print(f"ZSTD = {cost.ZSTD:.3g}")
    out = Path(__file__).resolve().parent / "results" / "cost_calibration.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "errors": summary, "load": os.getloadavg(),
                               "constants": {"SECONDS": cost.SECONDS, "ENCODE": cost.ENCODE, "ZSTD": cost.ZSTD}},
                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
