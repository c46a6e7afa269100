"""The stage table (envbake.stages) is the one list every entry point reads: the API, the CLI, build's
manifest and the memory model agree with it, and its preamble refuses the same things for every stage."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

import envbake
from envbake import memory, stages
from envbake.build import manifest
from envbake.cli import main as cli_main
from envbake.errors import OptionError

from .conftest import SAMPLE_HDRI, run_cli

KERNELS = Path(__file__).resolve().parents[1] / "kernels"
TORUS = Path(__file__).resolve().parents[1] / "sample_meshes" / "torus.obj"


def test_every_stage_names_files_that_exist_and_functions_that_take_its_options():
    import inspect

    for name, stage in stages.STAGES.items():
        for filename in stage.kernels:
            assert (KERNELS / filename).is_file(), (name, filename)
        function = stage.function()
        assert function is getattr(__import__(f"envbake.{name}", fromlist=[name]), name)
        assert inspect.signature(function).parameters["options"].default == stage.options(), name
        stage.check(stage.options())  # the defaults are valid
        assert set(stage.preset_decides) <= {f.name for f in dataclasses.fields(stage.options)}, name


def test_the_api_the_manifest_and_the_cli_list_the_table():
    for name, stage in stages.STAGES.items():
        assert getattr(envbake, stage.options.__name__) is stage.options
        assert callable(getattr(envbake, name)) and name in envbake.__all__
    assert manifest.KINDS == {n: s for n, s in stages.STAGES.items() if s.buildable}
    commands = {"cubemap": "cubemap", "prefilter": "prefilter", "lut": "lut", "sdf": "sdf"}
    for kind, command in commands.items():
        preset = next((p for p in cli_main.commands[command].params if p.name == "preset"), None)
        choices = set(preset.type.choices) if preset else set()
        assert choices == set(stages.STAGES[kind].presets), kind


def test_a_flag_the_preset_decides_is_refused_for_each_one(tmp_path):
    flags = {"format": ["--format", "rgba32f"], "mips": ["--no-mips"], "container": ["--container", "dds"],
             "zstd": ["--zstd", "3"], "levels": ["--levels", "3"], "irradiance": ["--no-irradiance"],
             "skybox": ["--skybox"]}
    for kind, preset in (("cubemap", "three"), ("prefilter", "filament")):
        for field in stages.STAGES[kind].preset_decides:
            done = run_cli(kind, SAMPLE_HDRI, "--preset", preset, *flags[field], "-o", tmp_path / "x", check=2)
            assert f"{flags[field][0]} is decided by --preset {preset}" in done.stderr, (kind, field)


@pytest.mark.parametrize("kind, output", [("cubemap", "sky.ktx2"), ("prefilter", "sky_ibl"), ("sdf", "t.ktx2")])
def test_the_preamble_refuses_an_output_that_is_the_input(tmp_path, kind, output):
    source = tmp_path / ("torus.obj" if kind == "sdf" else "sky.exr")
    source.write_bytes((TORUS if kind == "sdf" else SAMPLE_HDRI).read_bytes())
    before = source.read_bytes()
    stage = stages.STAGES[kind]
    target = tmp_path / output  # a link to the input: the same file under another name
    target.symlink_to(source)
    with pytest.raises(OptionError, match=re.escape(f"{target}: is the input {source}")):
        stage.function()(source, target, stage.options())
    assert source.read_bytes() == before


def test_the_memory_check_names_each_stage_sizing_option_and_the_largest_value_that_fits(tmp_path):
    header = memory.read_header(SAMPLE_HDRI)
    cases = {"cubemap": (header, stages.STAGES["cubemap"].options(face_size=4096), "ktx2"),
             "prefilter": (header, stages.STAGES["prefilter"].options(face_size=2048), None),
             "lut": (None, stages.STAGES["lut"].options(size=8192), "ktx2"),
             "sdf": (memory.MeshBound(5000), stages.STAGES["sdf"].options(resolution=1024), "ktx2")}
    flags = {"face_size": "--size", "size": "--size", "resolution": "--resolution"}
    for kind, (subject, options, container) in cases.items():
        stage = stages.STAGES[kind]
        need = stage.estimate(subject, options, container).total
        limited = dataclasses.replace(options, max_memory=need // 3)
        flag = flags[stage.sizing.field]
        with pytest.raises(memory.MemoryLimitError, match=rf"{kind} at {flag} \d+ needs .*: {flag} (\d+) fits") as err:
            stages.check_memory(stage, subject, limited, container, "input")
        fit = int(re.search(rf"{flag} (\d+) fits", str(err.value)).group(1))
        assert fit < getattr(options, stage.sizing.field)
        assert stage.estimate(subject, stage.sizing.at(options, fit), container).total <= need // 3
        stages.check_memory(stage, subject, dataclasses.replace(options, max_memory=need), container, "input")


def test_a_build_job_estimate_is_the_stage_estimate(tmp_path):
    options = stages.STAGES["cubemap"].options(face_size=256)  # rgba16f: KTX2 streams, DDS does not
    root = tmp_path
    (root / "sky.exr").write_bytes(SAMPLE_HDRI.read_bytes())
    direct = memory.cubemap_estimate(memory.read_header(SAMPLE_HDRI), options, "dds").total
    assert stages.job_estimate("cubemap", ["sky.exr"], "sky.dds", options, root) == direct
    assert stages.job_estimate("cubemap", ["sky.exr"], "sky.ktx2", options, root) != direct
    lut = stages.STAGES["lut"].options(size=1024)
    assert stages.job_estimate("lut", [], "lut.ktx2", lut, root) == memory.lut_estimate(lut).total
    # a prefilter writes a folder: its container is the option's, not the output's extension
    ibl = stages.STAGES["prefilter"].options(face_size=256, container="dds")
    want = memory.prefilter_estimate(memory.read_header(SAMPLE_HDRI), ibl, "dds").total
    assert stages.job_estimate("prefilter", ["sky.exr"], "sky_ibl", ibl, root) == want > 0
