"""envbake build starts the longest estimated bakes first: the estimates (envbake.cost) from headers,
options and mesh files, the planned order, the local pool following it, --dry-run printing it and
--json reporting estimated_s. No timings are asserted: only facts of order and of the work counted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import envbake
from envbake import build as eb, cost, memory
from envbake.build import BuildOptions
from envbake.build.schedule import priorities, start_order
from envbake.stages import STAGES, job_seconds

from .conftest import ROOT, run_cli
from .test_build import CUBE_OBJ, _hdri

MESHES = ROOT / "tests" / "data" / "meshes"


def _stretched(path: Path, x: float, y: float, z: float) -> Path:
    """test_build's unit cube scaled by (x, y, z): a box of that extent."""
    lines = []
    for line in CUBE_OBJ.splitlines():
        if line.startswith("v "):
            vx, vy, vz = map(float, line.split()[1:])
            line = f"v {vx * x / 2} {vy * y / 2} {vz * z / 2}"
        lines.append(line)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _seconds(kind: str, root: Path, inputs=(), output="out.ktx2", **options) -> float:
    return job_seconds(kind, list(inputs), output, STAGES[kind].options(**options), root)


# ---------------------------------------------------------------------------------------------
# The estimates: what they count


@pytest.mark.parametrize("name", ["spot.obj"])
def test_an_obj_scan_predicts_the_grid_the_sdf_bakes_on(tmp_path, name):
    """mesh_scan reads an OBJ's vertex lines only; the grid it predicts is the one sdf.grid_for makes
    from the mesh as envbake.mesh loads it (welded, degenerate faces dropped)."""
    from envbake import sdf
    from envbake.mesh import load_mesh

    box = _stretched(tmp_path / "box.obj", 3.0, 1.0, 0.5)
    for path in (MESHES / name, box):
        scan = cost.mesh_scan(path)
        mesh = load_mesh(path)
        assert scan.triangles == memory.mesh_triangles(path)
        for options in (sdf.SdfOptions(resolution=64), sdf.SdfOptions(resolution=37, padding=3),
                        sdf.SdfOptions(voxel_size=0.05)):
            assert scan.dims(options) == sdf.grid_for(mesh, options).dims, (path.name, options)
    # a 3 x 1 x 0.5 box at 64 along x: voxels of 3 / (64 - 2 x 2) = 0.05, so 60 x 20 x 10 and the
    # padding, a twelfth of the 64³ the memory model assumes
    assert cost.mesh_scan(box).dims(sdf.SdfOptions(resolution=64)) == (64, 24, 14)


def test_a_mesh_whose_bounds_are_not_read_is_taken_as_a_cube(tmp_path):
    stl = tmp_path / "m.stl"
    stl.write_bytes(b"\0" * 84 + b"\0" * 50 * 10)  # a binary STL's header and 10 triangles
    scan = cost.mesh_scan(stl)
    assert scan.extent is None and scan.dims(STAGES["sdf"].options(resolution=40)) == (40, 40, 40)
    broken = tmp_path / "broken.obj"
    broken.write_text("v 1 2\nv nan 0 0\nf 1 2 3\n")
    assert cost.mesh_scan(broken).extent is None


def test_the_work_counted_grows_with_each_option_that_adds_work(tmp_path):
    hdri = _hdri(tmp_path / "sky.exr", 0)  # 64 x 32
    sdf_box = _stretched(tmp_path / "box.obj", 1.0, 1.0, 1.0)
    # each pair: (less work, more work) for the same kind
    pairs = [
        ("lut", {"size": 64}, {"size": 128}), ("lut", {"samples": 8}, {"samples": 16}),
        ("cubemap", {"face_size": 16}, {"face_size": 32}),
        ("cubemap", {"face_size": 32, "mips": False}, {"face_size": 32}),
        ("cubemap", {"face_size": 32}, {"face_size": 32, "format": "bc6h"}),
        ("cubemap", {"face_size": 32, "format": "bc6h", "quality": "fast"}, {"face_size": 32, "format": "bc6h"}),
        ("cubemap", {"face_size": 32, "format": "bc6h"}, {"face_size": 32, "format": "bc6h", "quality": "best"}),
        ("prefilter", {"face_size": 32}, {"face_size": 64}),
        ("prefilter", {"face_size": 64}, {"face_size": 64, "skybox": True}),
        ("sdf", {"resolution": 32}, {"resolution": 48}),
    ]
    for kind, less, more in pairs:
        inputs = {"lut": [], "cubemap": [hdri], "prefilter": [hdri], "sdf": [sdf_box]}[kind]
        low = _seconds(kind, tmp_path, inputs, "out" if kind == "prefilter" else "out.ktx2", **less)
        high = _seconds(kind, tmp_path, inputs, "out" if kind == "prefilter" else "out.ktx2", **more)
        assert 0 < low < high, (kind, less, more, low, high)


def test_the_prefilter_counts_its_planners_lobe_terms(tmp_path):
    """The lobe terms are the planner's own per-level costs: FIS at a few samples per texel costs
    fewer terms than the exact and cascade sums of method auto, and each level's cost is the plan
    prefilter bakes it with (recomputed here from prefilter._plan_level, the stage's name for it)."""
    from envbake import prefilter as pf

    options = STAGES["prefilter"].options(face_size=64)
    levels = options.levels or 6
    want = sum(6 * (64 >> k) ** 2 * (pf._plan_level(k, 64 >> k, pf.roughness_of(k, levels) ** 2, 64, 64).cost
                                     + cost.SUN_TEXELS) for k in range(1, levels))
    header = memory.ImageHeader(128, 64, "float", False, 0)
    terms = cost.prefilter_terms(header, options, "ktx2")
    assert terms["lobe terms"] == pytest.approx(want, rel=1e-12) and terms["fis terms"] == terms["window terms"] == 0
    fis = cost.prefilter_terms(header, STAGES["prefilter"].options(face_size=64, method="fis", samples=8), "ktx2")
    assert fis["fis terms"] > 0 and fis["lobe terms"] < want


# ---------------------------------------------------------------------------------------------
# The order


def _manifest(root: Path) -> Path:
    """Bakes whose work differs by far more than any estimate's error, listed shortest first, and
    two identical LUTs (a tie) and an unreadable HDRI."""
    _hdri(root / "hdri" / "a.exr", 0)
    (root / "hdri" / "broken.exr").write_bytes(b"not an image")
    _stretched(root / "meshes" / "box.obj", 1.0, 1.0, 1.0)
    text = ('[[bake]]\nkind = "lut"\noutput = "out/lut1.ktx2"\nsize = 16\n\n'
            '[[bake]]\nkind = "lut"\noutput = "out/lut2.ktx2"\nsize = 16\n\n'
            '[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\noutput = "out/a_cube.ktx2"\nface_size = 256\n\n'
            '[[bake]]\nkind = "sdf"\ninputs = "meshes/box.obj"\noutput = "out/box_sdf.ktx2"\nresolution = 64\n\n'
            '[[bake]]\nkind = "prefilter"\ninputs = "hdri/broken.exr"\noutput = "out/broken_ibl"\nface_size = 8\n\n'
            '[[bake]]\nkind = "lut"\noutput = "out/lut_big.ktx2"\nsize = 256\nsamples = 64\n')
    (root / "envbake.toml").write_text(text)
    return root / "envbake.toml"


PLANNED = ["out/broken_ibl", "out/lut_big.ktx2", "out/box_sdf.ktx2", "out/a_cube.ktx2", "out/lut1.ktx2",
           "out/lut2.ktx2"]


def test_the_planned_order_is_the_longest_estimate_first(tmp_path):
    manifest = _manifest(tmp_path)
    jobs = eb.plan(manifest)
    ordered = start_order(tmp_path, jobs)
    assert [j.output for j in ordered] == PLANNED  # the unreadable input first; the tied LUTs as listed
    assert [j.order for j in ordered] == list(range(1, len(jobs) + 1))
    assert ordered[0].estimated_s is None and all(j.estimated_s > 0 for j in ordered[1:])
    estimates = [j.estimated_s for j in ordered[1:]]
    assert estimates == sorted(estimates, reverse=True) and ordered[-1].estimated_s == ordered[-2].estimated_s
    assert priorities(ordered) == [6, 5, 4, 3, 2, 1]


def test_dry_run_prints_the_planned_order_and_json_the_estimates(tmp_path):
    manifest = _manifest(tmp_path)
    line_of = {j.output: j.line for j in eb.plan(manifest)}
    doc = json.loads(run_cli("build", "--dry-run", "--json", cwd=tmp_path, check=0).stdout)
    planned = sorted(doc["jobs"], key=lambda j: j["order"])
    assert [j["order"] for j in planned] == list(range(1, len(PLANNED) + 1))
    assert [j["line"] for j in planned] == [line_of[o] for o in PLANNED]
    text = [line for line in run_cli("build", "--dry-run", cwd=tmp_path, check=0).stdout.splitlines()
            if line.startswith("would-bake")]
    assert [line.split(" -> ")[1].split(" (")[0] for line in text] == PLANNED  # printed in start order
    for rank, (line, job) in enumerate(zip(text, planned), 1):
        assert line.split()[1] == f"{rank}." and line.endswith(" s)"), line
        printed = line.rsplit("(estimated ", 1)[1].removesuffix(" s)")
        if job["estimated_s"] is None:
            assert printed == "?"
        else:  # two decimals printed, three in the JSON
            assert abs(float(printed) - job["estimated_s"]) <= 0.0051, line


def test_the_pool_starts_bakes_in_the_planned_order_and_reports_estimates(tmp_path, monkeypatch):
    """One worker, so the order they start in is the order they run in; the unreadable input fails
    first and --keep-going bakes the rest. A second run skips everything and estimates nothing."""
    manifest = _manifest(tmp_path)
    started = []
    start_job = eb.workers._Worker.start_job

    def record(self, root, job):
        started.append(job.output)
        return start_job(self, root, job)

    monkeypatch.setattr(eb.workers._Worker, "start_job", record)
    result = envbake.build(manifest, BuildOptions(jobs=1, keep_going=True))
    assert started == PLANNED
    records = {j.output: j.record() for j in result.jobs}
    assert records["out/broken_ibl"]["status"] == "failed"
    for output in PLANNED[1:]:
        assert records[output]["status"] == "baked" and records[output]["estimated_s"] > 0
        assert records[output]["order"] == PLANNED.index(output) + 1
    again = envbake.build(manifest, BuildOptions(jobs=1, keep_going=True))
    assert {j.output: (j.status, j.estimated_s) for j in again.jobs if j.status == "skipped"} == {
        o: ("skipped", None) for o in PLANNED[1:]}
