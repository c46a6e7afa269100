"""Every kernel of every stage on Oclgrind, the OpenCL 1.2 device simulator that checks each memory
access of each work-item (Debian package `oclgrind`): the portability check a CPU-only team can
run, since PoCL forgives out-of-bounds reads, races and writes to read-only buffers that a GPU
driver punishes.

Each case runs the CLI in a child process twice at a tiny size: on Oclgrind, registered beside the
system's drivers through an ICD folder of our own (OCL_ICD_VENDORS, the machine's
/etc/OpenCL/vendors untouched), with its memory checks, OCLGRIND_DATA_RACES=1 and
OCLGRIND_CHECK_API=1; and on the default device (PoCL here). A case fails on any Oclgrind report
(they go to stderr), when a kernel it names did not run, or when an output differs from the
default device's by more than 2e-3 relative. A kernel added to kernels/*.cl needs a line in CASES
(test_every_kernel_has_a_case says so). Each case runs a third time on Oclgrind with
OCLGRIND_UNINITIALIZED=1 (a read of memory no one wrote), around four bugs of Oclgrind 21.10's
plugin (UNINITIALIZED below; docs/runtime.md, Oclgrind).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from envbake import containers, runtime

OCLGRIND_ICD = Path("/usr/lib/oclgrind/liboclgrind-rt-icd.so")  # Debian's path
SYSTEM_VENDORS = Path("/etc/OpenCL/vendors")
RTOL = 2e-3
CHECKS = {"OCLGRIND_DATA_RACES": "1", "OCLGRIND_CHECK_API": "1"}
COUNTS = {"OCLGRIND_INST_COUNTS": "1"}  # the counts name each kernel that ran (on stdout)
# OCLGRIND_UNINITIALIZED=1 (the plugin that flags a value computed from memory nobody wrote) in a run
# of its own, around four bugs of Oclgrind 21.10's plugin, none changing a result (docs/runtime.md,
# Oclgrind; docs/oclgrind_uninitialized.py reproduces each on a minimal kernel):
# 1. its shadow memory pool is per host thread, made with the context: a kernel enqueued from another
#    thread segfaults, and open_early opens the device on one: the context on the main thread;
# 2. it never learns that a USE_HOST_PTR buffer's memory holds values, so every read of one is
#    "uninitialised": wrap copies the array in (COPY_HOST_PTR) and out (to_host), as on a GPU;
# 3. its shufflevector shadow reads out of bounds at an undef mask lane (segfaults or false reports),
#    a shuffle LLVM's optimiser makes of `v.x + v.y` on a float2: kernels built unoptimised;
# 4. a released buffer's shadow stays, and the next buffer in its slot inherits its size (writes
#    past it are lost and read back as uninitialised): no buffer is released.
UNINITIALIZED = {"OCLGRIND_UNINITIALIZED": "1", "OCLGRIND_BUILD_OPTIONS": "-cl-opt-disable"}  # 3
UNINITIALIZED_PRELUDE = """
import sys
from envbake import runtime
runtime.open_early = lambda *args, **kw: None  # 1
runtime.Runtime.wrap = lambda self, array, writable=False: self.to_device(array, writable)  # 2
kept = []  # 4
def keeping(make):
    def make_and_keep(*args, **kwargs):
        kept.append(make(*args, **kwargs))
        return kept[-1]
    return make_and_keep
runtime.Runtime.to_device = keeping(runtime.Runtime.to_device)
runtime.Runtime.empty = keeping(runtime.Runtime.empty)
"""
RUN_CLI = "sys.argv[0] = 'envbake'\nfrom envbake.__main__ import run\nrun()\n"
_RAN = re.compile(r"^Instructions executed for kernel '(\w+)':$", re.MULTILINE)


@dataclass(frozen=True)
class Case:
    name: str
    args: tuple[str, ...]     # after `python -m envbake`; {in}: the inputs folder, {out}: the output
    kernels: frozenset[str]   # kernels this case must run
    output: str = "out.ktx2"  # file or folder name under the run's folder; a folder: every file in it
    script: str = ""          # instead of the CLI: python -c script DEVICE INPUTS OUT (the API, for
                              # kernels no bake reaches at a size the simulator runs in seconds)
    build_options: str = ""   # OCLGRIND_BUILD_OPTIONS for this case's Oclgrind run
    counts: bool = True       # check `kernels` ran by Oclgrind's instruction counts
    uninitialized: bool = True  # also run with OCLGRIND_UNINITIALIZED (False: the reason at its line)


def case(name, args, kernels, **kw):
    return Case(name, tuple(args.split()), frozenset(kernels.split()), **kw)


PACK = "pack_rgb"
CUBE = f"{PACK} resample_to_cube cube_downsample"
PREFILTER = f"{CUBE} cube_texel_table"
# The cascade needs a 32² source and its finest level is the dearest; level 2 of 5 (8², two scales)
# takes a minute on the simulator, the CLI's --size 32 twice that.
CASCADE_SCRIPT = """
import sys, numpy as np
from envbake import cubemap, hdri, prefilter
device = sys.argv[1] or None
chain = cubemap.bake(hdri.read_hdri(sys.argv[2] + "/sky.exr", device=device), 32, device=device)
split = prefilter.split_sun(chain[0], device)
assert prefilter._plan_level(2, 8, prefilter.roughness_of(2, 5) ** 2, 64, 32).method == "cascade"
np.save(sys.argv[3], prefilter.bake_level(split, "ggx", 2, 5, 64, 32, device))
"""
# float_to_half, the half encoder, only takes arrays of formats.HALF_KERNEL_MIN values and more: too
# big for a bake on the simulator, so its case calls the encoder itself.
HALF_SCRIPT = """
import sys, numpy as np
from envbake import formats, runtime
runtime.get(sys.argv[1] or None)  # the device the encoder runs on (it takes the process's runtime)
values = np.random.default_rng(5).standard_normal(formats.HALF_KERNEL_MIN, np.float32) * 3e4
values[:6] = [np.nan, np.inf, -np.inf, 65520.0, 1e-7, -0.0]  # NaN, +-Inf, beyond HALF_MAX, subnormal
open(sys.argv[3], "wb").write(formats.to_half(values).tobytes())
"""
# The sparse bake's kernels (envbake.sparse) through its API: the ball's bricks search the tree, the
# box's list candidate leaves; far blocks vote by their corners' winding numbers.
SPARSE_SCRIPT = """
import sys, numpy as np
from envbake import band, mesh, options
o = options.SdfOptions(resolution=24, device=sys.argv[1] or None)
parts = []
for name, stride, width in (("ball", 8, 1.5), ("box", 7, 2.0)):
    b = band.bake_band(mesh.load_mesh(sys.argv[2] + "/" + name + ".obj"), o, stride, width)
    parts += [b.values.ravel(), b.coords.ravel(), b.inside.ravel()]
np.save(sys.argv[3], np.concatenate(parts).astype(np.float64))
"""
CASES = [
    case("cubemap-scalar", "cubemap {in}/sky.exr --size 16 --format rgba32f -o {out}", CUBE),
    # rgba16f: the kernel writes level 0 in half and level 1 in float and half
    case("cubemap-float8", "cubemap {in}/sky.exr --size 64 -o {out}",
         f"{PACK} resample_equirect8 cube_downsample"),
    case("prefilter-exact-irradiance-sh9", "prefilter {in}/sky.exr --size 8 --format rgba32f -o {out}",
         f"{PREFILTER} prefilter_exact irradiance_row_sums irradiance_face_sums irradiance_rows "
         "project_sh9_rows", output="out"),
    # not under OCLGRIND_UNINITIALIZED: 70 s more unoptimised, and the Beckmann window's case runs
    # the same two kernels with it
    case("prefilter-cascade", "-", f"{PREFILTER} prefilter_scale prefilter_combine", output="out.npy",
         script=CASCADE_SCRIPT, uninitialized=False),
    case("prefilter-beckmann-window", "prefilter {in}/sky.exr --size 8 --ndf beckmann --format rgba32f "
         "--no-irradiance -o {out}", f"{PREFILTER} prefilter_scale prefilter_combine", output="out"),
    case("prefilter-fis", "prefilter {in}/sky.exr --size 16 --levels 2 --method fis --format rgba32f "
         "--no-irradiance -o {out}", f"{PREFILTER} prefilter_fis", output="out"),
    case("lut-ggx-correlated", "lut --size 8 --format rg32f -o {out}", "brdf_lut"),
    case("lut-beckmann-schlick-multiscatter", "lut --size 8 --ndf beckmann --geometry schlick --multiscatter "
         "--format rg32f -o {out}", "brdf_lut"),
    case("sdf-winding", "sdf {in}/ball.obj --resolution 8 --format r32f -o {out}",
         "bvh_morton bvh_radix_tree bvh_lanes sdf_brick_distance sdf_voxel_distance sdf_winding_blocks"),
    # the ball's leaves are small beside its bricks, whose voxels search the tree; the box's are
    # large, and its bricks list candidate leaves: each path of sdf_voxel_distance runs
    case("sdf-parity", "sdf {in}/box.obj --resolution 10 --format r32f --sign parity -o {out}",
         "bvh_morton bvh_radix_tree bvh_lanes sdf_brick_distance sdf_voxel_distance sdf_parity"),
    case("sdf-sparse", "-", "bvh_morton bvh_radix_tree bvh_lanes sdf_point_distance sdf_winding_points "
         "sdf_brick_groups sdf_voxel_distance_list sdf_winding_bricks", output="out.npy", script=SPARSE_SCRIPT),
    # Optimised, Oclgrind 21.10's LLVM turns radical_inverse's bit swaps into llvm.bitreverse.i32,
    # which its interpreter does not implement ("Undefined external function"); GPU compilers do.
    case("preview-ibl", "preview {in}/ibl --lut {in}/lut.ktx2 --size 48x36 --columns 6 --samples 4 -o {out}",
         f"{PACK} preview_split_sum preview_reference", output="out.png", build_options="-cl-opt-disable"),
    # Oclgrind 21.10's instruction counter corrupts its own heap on preview_sdf (abort); the memory
    # and race checks run clean, and the picture must match.
    case("preview-sdf", "preview {in}/ball.ktx2 --size 32x16 -o {out}", "preview_sdf", output="out.png",
         counts=False),
    case("half-encoder", "-", "float_to_half", output="out.bin", script=HALF_SCRIPT),
    # the block encoders at their most thorough: every mode, partition and refinement path runs
    case("bc6h-best", "cubemap {in}/sky.exr --size 8 --format bc6h --quality best -o {out}", f"{CUBE} bc6h_block_luminance bc6h_encode", uninitialized=False),
    case("astc-4x4-best", "cubemap {in}/sky.exr --size 8 --format astc-hdr-4x4 --quality best -o {out}",
         f"{CUBE} astc_hdr_encode_4x4"),
    case("astc-6x6-best", "cubemap {in}/sky.exr --size 8 --format astc-hdr-6x6 --quality best -o {out}",
         f"{CUBE} astc_hdr_encode_6x6"),
]


def _kernel_names() -> set[str]:
    names = set()
    for path in sorted(runtime.kernel_dir().glob("*.cl")):
        names.update(runtime._KERNEL.findall(path.read_text()))
    return names


def test_every_kernel_has_a_case():
    covered = set().union(*(c.kernels for c in CASES))
    missing = _kernel_names() - covered
    assert not missing, f"kernels with no Oclgrind case (add a line to CASES): {sorted(missing)}"


@pytest.fixture(scope="module")
def oclgrind_env(tmp_path_factory):
    """Environment for a child process that sees Oclgrind beside the system's OpenCL drivers."""
    if shutil.which("oclgrind") is None or not OCLGRIND_ICD.is_file():
        pytest.skip("oclgrind is not installed (Debian: apt-get install oclgrind)")
    vendors = tmp_path_factory.mktemp("icd")
    (vendors / "oclgrind.icd").write_text(f"{OCLGRIND_ICD}\n")
    for icd in sorted(SYSTEM_VENDORS.glob("*.icd")) if SYSTEM_VENDORS.is_dir() else []:
        shutil.copy(icd, vendors / icd.name)
    env = dict(os.environ, OCL_ICD_VENDORS=str(vendors))
    env.pop("ENVBAKE_DEVICE", None)
    return env


def _run(args, env, check_clean=False):
    proc = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=600)
    assert proc.returncode == 0, f"{' '.join(args)}: exit {proc.returncode}\n{proc.stderr[-3000:]}"
    if check_clean:
        assert proc.stderr.strip() == "", f"Oclgrind reports:\n{proc.stderr[:6000]}"
    return proc


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, oclgrind_env):
    """A 64 x 32 equirect with a sun (for the sun list), a closed 80-triangle ball, a box, and an IBL folder,
    LUT and SDF baked on the default device for the preview cases."""
    import OpenImageIO as oiio
    import trimesh

    folder = tmp_path_factory.mktemp("oclgrind-inputs")
    h, w = 32, 64
    y, x = np.mgrid[0:h, 0:w]
    sky = np.stack([0.5 + 0.4 * np.sin(0.3 * x) * np.cos(0.2 * y), 0.3 + 0.2 * y / h,
                    0.2 + 0.1 * np.random.default_rng(3).random((h, w))], -1).astype(np.float32)
    sky[h // 4, w // 3] = (400.0, 350.0, 300.0)
    out = oiio.ImageOutput.create(str(folder / "sky.exr"))
    out.open(str(folder / "sky.exr"), oiio.ImageSpec(w, h, 3, "float"))
    out.write_image(sky)
    out.close()
    ball = trimesh.creation.icosphere(subdivisions=1)
    ball.export(folder / "ball.obj")
    trimesh.creation.box().export(folder / "box.obj")
    env = dict(oclgrind_env)
    for args in (f"prefilter {folder}/sky.exr --size 8 -o {folder}/ibl", f"lut --size 16 -o {folder}/lut.ktx2",
                 f"sdf {folder}/ball.obj --resolution 8 -o {folder}/ball.ktx2"):
        _run(["-m", "envbake", *args.split(), "-q"], env)
    return folder


def _case_args(c: Case, inputs: Path, out: Path, device: str | None) -> list[str]:
    if c.script:
        return ["-c", c.script, device or "", str(inputs), str(out)]
    args = [a.replace("{in}", str(inputs)).replace("{out}", str(out)) for a in c.args]
    return ["-m", "envbake", *args, "-q", *(["--device", device] if device else [])]


def _uninitialized_args(args: list[str]) -> list[str]:
    """A case's child command line, with UNINITIALIZED_PRELUDE's work-arounds run first."""
    if args[0] == "-m":  # -m envbake ARGS
        return ["-c", UNINITIALIZED_PRELUDE + RUN_CLI, *args[2:]]
    return ["-c", UNINITIALIZED_PRELUDE + args[1], *args[2:]]


@pytest.fixture(scope="module")
def unoptimised_programs(tmp_path_factory):
    """A program cache for the -cl-opt-disable builds (the cache key does not hold Oclgrind's options)."""
    return tmp_path_factory.mktemp("unoptimised-programs")


def _files(path: Path) -> dict[str, Path]:
    if path.is_dir():
        return {p.relative_to(path).as_posix(): p for p in sorted(path.rglob("*")) if p.is_file()}
    return {path.name: path}


def _numbers(obj, skip=("envbake_version", "source", "file", "path")):
    """The numbers in a sidecar or manifest, flattened (paths and versions left out)."""
    if isinstance(obj, dict):
        return [x for k, v in sorted(obj.items()) if k not in skip for x in _numbers(v, skip)]
    if isinstance(obj, list):
        return [x for v in obj for x in _numbers(v, skip)]
    return [float(obj)] if isinstance(obj, (int, float)) and not isinstance(obj, bool) else []


def _arrays(path: Path) -> list[np.ndarray]:
    if path.suffix in (".ktx2", ".dds", ".exr"):
        return [np.asarray(level, np.float64) for level in containers.read(path).levels]
    if path.suffix == ".json":
        return [np.array(_numbers(json.loads(path.read_text())))]
    if path.suffix == ".npy":
        return [np.load(path).astype(np.float64)]
    if path.suffix == ".png":
        import OpenImageIO as oiio

        return [np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float64)]
    return [np.frombuffer(path.read_bytes(), "<f2").astype(np.float64)]


def _assert_close(got: np.ndarray, want: np.ndarray, what: str, atol_8bit: bool) -> None:
    assert got.shape == want.shape, what
    assert np.isfinite(got).all(), f"{what}: not finite"
    # relative to the texel, with a floor of RTOL of the array's largest value for texels near 0;
    # a PNG's 8-bit steps: one step where PoCL and Oclgrind round either side of it.
    tol = RTOL * np.maximum(np.abs(want), 1e-3 * np.abs(want).max())
    if atol_8bit:
        tol = np.maximum(tol, 1.0 / 255 + 1e-6)
    bad = np.abs(got - want) > tol
    assert not bad.any(), (f"{what}: {int(bad.sum())} of {bad.size} values beyond {RTOL} relative, "
                           f"worst {np.abs(got - want).max():.3g}")


@pytest.mark.oclgrind
@pytest.mark.parametrize("c", CASES, ids=lambda c: c.name)
def test_kernels_clean_on_oclgrind(c, inputs, oclgrind_env, unoptimised_programs, tmp_path):
    runs = ["oclgrind", "uninitialized"] if c.uninitialized else ["oclgrind"]
    for folder in [*runs, "default"]:
        (tmp_path / folder).mkdir()
    checked = dict(oclgrind_env, **CHECKS, **(COUNTS if c.counts else {}))
    if c.build_options:  # and a program cache of its own: the key does not hold these options
        checked.update(OCLGRIND_BUILD_OPTIONS=c.build_options, ENVBAKE_CACHE_DIR=str(tmp_path / "programs"))
    proc = _run(_case_args(c, inputs, tmp_path / "oclgrind" / c.output, "oclgrind"), checked, check_clean=True)
    if c.counts:
        ran = set(_RAN.findall(proc.stdout))
        assert c.kernels <= ran, f"kernels that did not run on Oclgrind: {sorted(c.kernels - ran)}"
    if c.uninitialized:
        uninitialized = dict(oclgrind_env, **UNINITIALIZED, ENVBAKE_CACHE_DIR=str(unoptimised_programs))
        args = _case_args(c, inputs, tmp_path / "uninitialized" / c.output, "oclgrind")
        _run(_uninitialized_args(args), uninitialized, check_clean=True)
    _run(_case_args(c, inputs, tmp_path / "default" / c.output, None), oclgrind_env)
    want = _files(tmp_path / "default" / c.output)
    for run in runs:
        got = _files(tmp_path / run / c.output)
        assert sorted(got) == sorted(want), run
        for name in want:
            if name.endswith(".bin"):  # the half encoder: the same bits as the default device's
                assert got[name].read_bytes() == want[name].read_bytes(), run
                continue
            for k, (g, w) in enumerate(zip(_arrays(got[name]), _arrays(want[name]), strict=True)):
                _assert_close(g, w, f"{c.name} ({run}): {name} [{k}]", atol_8bit=name.endswith(".png"))


@pytest.mark.oclgrind
def test_default_device_is_hardware_with_oclgrind_registered(oclgrind_env):
    """Oclgrind reports itself as a GPU: the default (`*` in `envbake devices`) and `--device gpu`
    still take real hardware (PoCL's CPU device here); the simulator only by name."""
    listing = _run(["-m", "envbake", "devices"], oclgrind_env).stdout.splitlines()
    assert any("Oclgrind" in line for line in listing)
    default = [line for line in listing if line.startswith("*")]
    assert len(default) == 1 and "Oclgrind" not in default[0] and "[cpu]" in default[0], listing
    code = "import sys; from envbake import runtime; print(runtime.choose_device(sys.argv[1] or None)[0].name)"
    assert "Oclgrind" in _run(["-c", code, "oclgrind"], oclgrind_env).stdout
    assert "Oclgrind" not in _run(["-c", code, ""], oclgrind_env).stdout


def test_default_device_skips_simulators_and_software_devices(monkeypatch):
    """With fake device lists: a simulator GPU or a software rasteriser is never the default nor a
    type spec's pick, a real GPU is; only simulators there: an error that says to name one."""
    from envbake.errors import EnvbakeError
    from envbake.runtime import DeviceInfo

    def devices(*specs):
        return [(DeviceInfo(i, 0, platform, name, kind, 1, 1 << 30, "OpenCL 1.2"), object())
                for i, (platform, name, kind) in enumerate(specs)]

    oclgrind = ("Oclgrind", "Oclgrind Simulator", "gpu")
    llvmpipe = ("rusticl", "llvmpipe (LLVM 15.0.6, 256 bits)", "gpu")
    pocl = ("Portable Computing Language", "cpu-haswell-AMD EPYC", "cpu")
    nvidia = ("NVIDIA CUDA", "NVIDIA H100 80GB HBM3", "gpu")
    for found, default in (((oclgrind, llvmpipe, pocl), pocl), ((oclgrind, nvidia, pocl), nvidia)):
        monkeypatch.setattr(runtime, "list_devices", lambda found=found: devices(*found))
        monkeypatch.delenv("ENVBAKE_DEVICE", raising=False)
        assert runtime.choose_device()[0].name == default[1]
        assert runtime.choose_device("oclgrind")[0].name == oclgrind[1]
        assert runtime.choose_device("0:0")[0].name == oclgrind[1]
    assert runtime.choose_device("gpu")[0].name == nvidia[1]
    monkeypatch.setattr(runtime, "list_devices", lambda: devices(oclgrind))
    with pytest.raises(EnvbakeError, match="name one with --device"):
        runtime.choose_device()
    assert runtime.choose_device("Oclgrind")[0].name == oclgrind[1]
