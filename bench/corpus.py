"""Bake a corpus covering every command, format, container, preset and sign method, and record a
digest of each output file, so a refactor can show that every output is unchanged.

    python bench/corpus.py OUT_DIR            # bake OUT_DIR/<case>/..., write OUT_DIR/digests.json
    python bench/corpus.py --compare A B      # list the files whose bytes differ between two corpora

Run it with the checkout to test first on PYTHONPATH (e.g. a `git worktree` of the old commit), then
with the new one, and compare. Byte equality is stricter than equal decoded texels; a file that
differs is decoded by OpenImageIO where it can be (EXR, DDS, HDR, PNG) and its texel difference shown.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# copied into the corpus and named relative to it, so sidecars (which record the source's path) agree
INPUTS = {"sunset.exr": ROOT / "sample_hdris" / "sunset.exr", "studio.exr": ROOT / "tests" / "data" / "hdri" / "studio.exr",
          "torus.obj": ROOT / "sample_meshes" / "torus.obj", "spot.obj": ROOT / "tests" / "data" / "meshes" / "spot.obj"}
SUN, STUDIO, TORUS, SPOT = (f"inputs/{name}" for name in INPUTS)

# case name -> envbake arguments ({out} is the case's folder)
CASES: dict[str, list[str]] = {}
for fmt in ("rgba16f", "rgba32f", "rgb9e5", "b10g11r11"):
    for container in ("ktx2", "dds", "exr"):
        if container == "exr" and fmt in ("rgb9e5", "b10g11r11"):
            continue
        CASES[f"cubemap_{fmt}_{container}"] = ["cubemap", SUN, "--size", "64", "--format", fmt,
                                               "--container", container, "-o", "{out}/cube." + container]
CASES["cubemap_nomips_rotate_zstd"] = ["cubemap", STUDIO, "--size", "32", "--no-mips", "--rotate", "30",
                                       "--zstd", "5", "-o", "{out}/cube.ktx2"]
CASES["cubemap_three"] = ["cubemap", SUN, "--size", "32", "--preset", "three", "-o", "{out}/three"]
CASES["cubemap_from_cube_layout"] = ["cubemap", "{corpus}/prefilter_exr/skybox.exr", "--layout", "cube",
                                     "--size", "16", "-o", "{out}/recube.ktx2"]
for ndf in ("ggx", "beckmann"):
    for container in ("ktx2", "dds", "exr"):
        CASES[f"prefilter_{ndf}_{container}"] = ["prefilter", SUN, "--size", "32", "--ndf", ndf,
                                                 "--container", container, "--skybox", "-o", "{out}/ibl"]
CASES["prefilter_exr"] = ["prefilter", SUN, "--size", "32", "--container", "exr", "--skybox", "-o", "{out}"]
CASES["prefilter_fis_rgb9e5_noirr"] = ["prefilter", STUDIO, "--size", "32", "--method", "fis", "--samples", "32",
                                       "--format", "rgb9e5", "--no-irradiance", "--levels", "4", "--rotate", "45",
                                       "-o", "{out}/ibl"]
CASES["prefilter_b10g11r11_zstd"] = ["prefilter", SUN, "--size", "32", "--format", "b10g11r11", "--zstd", "3",
                                     "-o", "{out}/ibl"]
CASES["prefilter_filament"] = ["prefilter", SUN, "--size", "64", "--preset", "filament", "-o", "{out}/fil"]
CASES["prefilter_babylon"] = ["prefilter", SUN, "--size", "64", "--preset", "babylon", "-o", "{out}/sun.env"]
for ndf in ("ggx", "beckmann"):
    for geometry in ("correlated", "schlick"):
        CASES[f"lut_{ndf}_{geometry}"] = ["lut", "--size", "32", "--ndf", ndf, "--geometry", geometry,
                                          "-o", "{out}/lut.ktx2"]
CASES["lut_multiscatter_rg32f"] = ["lut", "--size", "32", "--multiscatter", "--format", "rg32f", "-o", "{out}/lut.ktx2"]
CASES["lut_dds"] = ["lut", "--size", "32", "-o", "{out}/lut.dds"]
CASES["lut_exr"] = ["lut", "--size", "32", "-o", "{out}/lut.exr"]
for fmt in ("r16f", "r32f", "r8"):
    for sign in ("winding", "parity", "none"):
        CASES[f"sdf_{fmt}_{sign}"] = ["sdf", TORUS, "--resolution", "32", "--format", fmt, "--sign", sign,
                                      "-o", "{out}/sdf.ktx2"]
CASES["sdf_spot_dds"] = ["sdf", SPOT, "--resolution", "48", "-o", "{out}/sdf.dds"]
CASES["sdf_spot_raw_voxel"] = ["sdf", SPOT, "--voxel-size", "0.05", "--padding", "3", "-o", "{out}/sdf.raw"]
CASES["preview_ibl_png"] = ["preview", "{corpus}/prefilter_ggx_ktx2/ibl", "--lut", "{corpus}/lut_ggx_correlated/lut.ktx2",
                            "--size", "256x128", "--samples", "16", "-o", "{out}/ibl.png"]
CASES["preview_ibl_html"] = ["preview", "{corpus}/prefilter_ggx_ktx2/ibl", "--lut",
                             "{corpus}/lut_ggx_correlated/lut.ktx2", "--size", "256x128", "--samples", "16",
                             "-o", "{out}/ibl.html"]
CASES["preview_sdf"] = ["preview", "{corpus}/sdf_r16f_winding/sdf.ktx2", "--size", "256x128", "-o", "{out}/sdf.png"]
CASES["preview_lut"] = ["preview", "{corpus}/lut_ggx_correlated/lut.ktx2", "-o", "{out}/lut.png"]
# info --json of one file of each container and kind
INFO = ["cubemap_rgba16f_ktx2/cube.ktx2", "cubemap_rgb9e5_dds/cube.dds", "cubemap_rgba32f_exr/cube.exr",
        "prefilter_filament/fil", "lut_ggx_correlated/lut.ktx2", "sdf_r8_winding/sdf.ktx2", "sdf_spot_raw_voxel/sdf.raw"]


def bake(corpus: Path) -> None:
    (corpus / "inputs").mkdir(parents=True, exist_ok=True)
    for name, path in INPUTS.items():
        shutil.copyfile(path, corpus / "inputs" / name)
    env = dict(os.environ, PYTHONHASHSEED="0")
    order = sorted(CASES, key=lambda c: (c.startswith(("preview", "cubemap_from")), c))
    for case in order:
        (corpus / case).mkdir(exist_ok=True)
        args = [str(a).format(out=case, corpus=".") for a in CASES[case]]
        run = subprocess.run([sys.executable, "-m", "envbake", *args, "--quiet"], env=env, capture_output=True,
                             text=True, cwd=corpus)
        out = corpus / case
        (out / "_exit").write_text(f"{run.returncode}\n{run.stderr}")
        print(f"{case}: exit {run.returncode}", flush=True)
    for rel in INFO:
        target = corpus / rel
        if target.is_dir():
            target = next(p for p in sorted(target.iterdir()) if p.suffix == ".ktx")
        run = subprocess.run([sys.executable, "-m", "envbake", "info", "--json", str(target.relative_to(corpus))],
                             env=env, capture_output=True, text=True, cwd=corpus)
        (corpus / (rel.replace("/", "__") + ".info.json")).write_text(f"{run.returncode}\n{run.stdout}{run.stderr}")
    digests = {str(p.relative_to(corpus)): hashlib.sha256(p.read_bytes()).hexdigest()
               for p in sorted(corpus.rglob("*")) if p.is_file() and p.name != "digests.json" and p.parent.name != "inputs"}
    (corpus / "digests.json").write_text(json.dumps(digests, indent=1))
    print(f"{len(digests)} files")


def _decoded(path: Path) -> list:
    """The file's texels as float arrays: textures through envbake.containers.read, a Babylon .env's
    face PNGs and other images through OpenImageIO; None for files that hold no texels."""
    import numpy as np

    if path.suffix in (".ktx2", ".ktx", ".dds", ".exr"):
        from envbake import containers

        return [np.asarray(level, np.float64) for level in containers.read(path).levels]
    if path.suffix == ".env":
        data = path.read_bytes()
        starts = [i for i in range(len(data)) if data.startswith(b"\x89PNG", i)]
        return [_oiio_pixels(data[i:j]) for i, j in zip(starts, starts[1:] + [len(data)])]
    if path.suffix in (".png", ".hdr"):
        return [_oiio_pixels(path.read_bytes())]
    return None


def _oiio_pixels(data: bytes):
    import tempfile

    import OpenImageIO as oiio

    with tempfile.NamedTemporaryFile(suffix=".png" if data.startswith(b"\x89PNG") else ".hdr") as f:
        f.write(data)
        f.flush()
        return oiio.ImageBuf(f.name).get_pixels(oiio.FLOAT)


def _difference(a: Path, b: Path) -> str:
    """What differs between two files of the same name: texels, or the keys of a JSON document."""
    import numpy as np

    if a.suffix == ".json" or a.name == "_exit":
        def load(path):  # an info record starts with the command's exit code on a line of its own
            text = path.read_text()
            return json.loads(text.split("\n", 1)[-1] if path.name.endswith(".info.json") else text)
        try:
            ja, jb = load(a), load(b)
        except ValueError:
            return "text differs"
        keys = sorted(k for k in set(ja) | set(jb) if ja.get(k) != jb.get(k)) if isinstance(ja, dict) else []
        return f"JSON keys differ: {', '.join(keys)}"
    da, db = _decoded(a), _decoded(b)
    if da is None:
        return "bytes differ"
    if len(da) != len(db) or any(x.shape != y.shape for x, y in zip(da, db)):
        return "texel shapes differ"
    differing = [int((x != y).sum()) for x, y in zip(da, db)]
    worst = max(float(np.abs(x - y).max()) for x, y in zip(da, db))
    if not any(differing):
        return f"decoded texels identical ({len(da)} images/levels)"
    return f"texels differing: {sum(differing)} of {sum(x.size for x in da)}, max {worst:.3g}"


def compare(a: Path, b: Path) -> int:
    da, db = (json.loads((c / "digests.json").read_text()) for c in (a, b))
    differing = 0
    for name in sorted(set(da) | set(db)):
        if da.get(name) != db.get(name):
            differing += 1
            extra = _difference(a / name, b / name) if name in da and name in db else "missing on one side"
            print(f"DIFFERS {name} {extra}")
    print(f"{len(da)} vs {len(db)} files, {differing} differ")
    return 1 if differing else 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    parser.add_argument("corpus", nargs="?", type=Path)
    ns = parser.parse_args()
    sys.exit(compare(*ns.compare) if ns.compare else bake(ns.corpus))
