"""Outputs: never over an input (symlinks and hard links followed), bytes that match the extension,
and messages that say only what happened."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from envbake.build import ManifestError, plan

from .conftest import ROOT, run_cli
from .test_cubemap import direction_coded, write_image

TORUS = ROOT / "sample_meshes" / "torus.obj"
MAGIC = {".ktx2": b"\xabKTX 20\xbb\r\n\x1a\n", ".dds": b"DDS ", ".exr": b"\x76\x2f\x31\x01",
         ".png": b"\x89PNG\r\n\x1a\n", ".html": b"<!doctype html>"}


def _one_error_line(proc, *names):
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("envbake: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


@pytest.fixture
def sky(tmp_path):
    return write_image(tmp_path / "sky.exr", direction_coded(32) + 0.5)


# -- an output never destroys an input --------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("how", ["same", "symlink", "hardlink", "symlinked-folder", "dotted"])
def test_cubemap_refuses_to_write_over_its_input(tmp_path, sky, how):
    before = sky.read_bytes()
    target = {"same": sky, "dotted": tmp_path / "." / "sub" / ".." / "sky.exr"}.get(how, tmp_path / "alias.exr")
    if how == "symlink":
        target.symlink_to(sky)
    elif how == "hardlink":
        os.link(sky, target)
    elif how == "symlinked-folder":
        (tmp_path / "view").symlink_to(tmp_path)
        target = tmp_path / "view" / "sky.exr"
    (tmp_path / "sub").mkdir()
    proc = run_cli("cubemap", sky, "-o", target, "--size", "8", check=2)
    assert "refusing to write over it" in _one_error_line(proc, target, sky)
    assert sky.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if ".tmp" in p.name] == []


@pytest.mark.slow
def test_sidecar_and_folder_outputs_are_checked_too(tmp_path, sky):
    # sdf: the sidecar (OUT.json) is an output; here it is a symlink to the mesh
    mesh = tmp_path / "torus.obj"
    mesh.write_bytes(TORUS.read_bytes())
    (tmp_path / "v.ktx2.json").symlink_to(mesh)
    _one_error_line(run_cli("sdf", mesh, "-o", tmp_path / "v.ktx2", check=2), mesh)
    assert mesh.read_bytes() == TORUS.read_bytes()
    # prefilter: a file inside the output folder is the source
    folder = tmp_path / "ibl"
    folder.mkdir()
    source = folder / "skybox.exr"
    source.write_bytes(sky.read_bytes())
    proc = run_cli("prefilter", source, "-o", folder, "--container", "exr", "--skybox", "--size", "8", check=2)
    _one_error_line(proc, source)
    assert source.read_bytes() == sky.read_bytes() and sorted(p.name for p in folder.iterdir()) == ["skybox.exr"]
    # the folder itself is the source
    _one_error_line(run_cli("prefilter", sky, "-o", sky, "--size", "8", check=2), sky)
    # preview: X.ktx2.png keeps its numbers in X.ktx2.json, the input's own sidecar
    run_cli("lut", "-o", tmp_path / "lut.ktx2", "--size", "16", "-q", check=0)
    sidecar = (tmp_path / "lut.ktx2.json").read_bytes()
    proc = run_cli("preview", tmp_path / "lut.ktx2", "-o", tmp_path / "lut.ktx2.png", check=2)
    _one_error_line(proc, "lut.ktx2.json")
    assert (tmp_path / "lut.ktx2.json").read_bytes() == sidecar and not (tmp_path / "lut.ktx2.png").exists()


def test_the_library_refuses_too(tmp_path, sky):
    import envbake
    from envbake.errors import OptionError

    with pytest.raises(OptionError, match="is the input"):
        envbake.cubemap(sky, sky, envbake.CubemapOptions(face_size=8))


def _manifest(tmp_path, text):
    (tmp_path / "hdri").mkdir(exist_ok=True)
    write_image(tmp_path / "hdri" / "a.exr", direction_coded(32) + 0.5)
    (tmp_path / "envbake.toml").write_text(text)
    return tmp_path / "envbake.toml"


def test_build_output_that_is_another_bakes_input_names_both_lines(tmp_path):
    m = _manifest(tmp_path, '[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\noutput = "mid/a.exr"\n\n'
                            '[[bake]]\nkind = "prefilter"\ninputs = "mid/*.exr"\noutput = "ibl/{stem}"\n')
    (tmp_path / "mid").mkdir()
    (tmp_path / "mid" / "a.exr").write_bytes((tmp_path / "hdri" / "a.exr").read_bytes())
    with pytest.raises(ManifestError, match=r"envbake.toml:1: output 'mid/a.exr' would write over 'mid/a.exr', "
                                            r"the input of the bake at line 6"):
        plan(m)
    proc = run_cli("build", cwd=tmp_path, check=2)
    _one_error_line(proc, "envbake.toml:1", "line 6")


def test_build_output_over_its_own_input_through_a_hard_link(tmp_path):
    m = _manifest(tmp_path, '[[bake]]\nkind = "cubemap"\ninputs = "hdri/a.exr"\noutput = "out/{stem}.exr"\n')
    (tmp_path / "out").mkdir()
    os.link(tmp_path / "hdri" / "a.exr", tmp_path / "out" / "a.exr")
    with pytest.raises(ManifestError, match=r"envbake.toml:1: .* its own input"):
        plan(m)
    # a prefilter folder holding its own source
    m.write_text('[[bake]]\nkind = "prefilter"\ninputs = "hdri/a.exr"\noutput = "hdri"\ncontainer = "exr"\n'
                 'skybox = true\n')
    (tmp_path / "hdri" / "a.exr").rename(tmp_path / "hdri" / "skybox.exr")
    m.write_text(m.read_text().replace("hdri/a.exr", "hdri/skybox.exr"))
    with pytest.raises(ManifestError, match="its own input"):
        plan(m)


# -- the extension decides the container ------------------------------------------------------------

WRITES = {"cubemap": {".ktx2", ".dds", ".exr"}, "lut": {".ktx2", ".dds", ".exr"},
          "sdf": {".ktx2", ".dds", ".raw", ".bin"}, "preview": {".png", ".html"}}
EXTENSIONS = [".ktx2", ".dds", ".exr", ".raw", ".png", ".html", ".hdr", ".ktx", ".KTX2", ""]


def _command(kind, tmp_path, out, sky):
    if kind == "cubemap":
        return ["cubemap", sky, "-o", out, "--size", "8"]
    if kind == "lut":
        return ["lut", "-o", out, "--size", "16"]
    if kind == "sdf":
        return ["sdf", TORUS, "-o", out, "--resolution", "8"]
    lut = tmp_path / "for_preview.ktx2"
    if not lut.exists():
        run_cli("lut", "-o", lut, "--size", "16", "-q", check=0)
    return ["preview", lut, "-o", out, "--size", "160x80"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(WRITES))
def test_every_command_and_extension(tmp_path, sky, kind):
    for ext in EXTENSIONS:
        out = tmp_path / f"out_{kind}{ext}"
        proc = run_cli(*_command(kind, tmp_path, out, sky), "-q")
        if ext.lower() in WRITES[kind]:
            assert proc.returncode == 0, (ext, proc.stderr)
            data = out.read_bytes()
            if ext.lower() in MAGIC:
                assert data.startswith(MAGIC[ext.lower()]), (kind, ext, data[:16])
            else:  # raw: a headerless volume of the size the sidecar gives
                side = json.loads(out.with_name(out.name + ".json").read_text())
                assert len(data) == 2 * np.prod(side["dims"]) and side["container"] == "raw"
        else:
            assert proc.returncode == 2, (kind, ext, proc.stderr)
            line = _one_error_line(proc, out)
            assert all(e in line for e in WRITES[kind]), line
            assert not out.exists()


@pytest.mark.parametrize("kind, ext, container", [("cubemap", ".dds", "ktx2"), ("lut", ".ktx2", "exr"),
                                                  ("sdf", ".ktx2", "raw")])
def test_a_container_that_disagrees_with_the_extension_is_refused(tmp_path, sky, kind, ext, container):
    out = tmp_path / f"x{ext}"
    flag = ["--container", container]
    proc = run_cli(*_command(kind, tmp_path, out, sky), *flag, check=2)
    assert "disagrees with the extension" in _one_error_line(proc, out)
    assert not out.exists()


# -- messages ---------------------------------------------------------------------------------------

@pytest.mark.slow
def test_cleaning_warning_names_only_what_happened(tmp_path):
    img = direction_coded(32)
    img[0, :5, 0] = -1.0
    src = write_image(tmp_path / "neg.exr", img)
    proc = run_cli("cubemap", src, "-o", tmp_path / "c.ktx2", "--size", "8", check=0)
    assert f"envbake: warning: {src}: replaced 5 negative values with 0\n" in proc.stderr, proc.stderr
    img[1, 0, 1] = np.inf
    src = write_image(tmp_path / "inf.exr", np.maximum(img, 0))
    proc = run_cli("cubemap", src, "-o", tmp_path / "d.ktx2", "--size", "8", check=0)
    assert f"{src}: replaced 1 +Inf with 65504\n" in proc.stderr, proc.stderr


def test_two_channel_image_is_not_called_single_channel(tmp_path):
    src = write_image(tmp_path / "two.exr", np.ones((32, 64, 2), np.float32))
    line = _one_error_line(run_cli("cubemap", src, "-o", tmp_path / "c.ktx2", check=1), src)
    assert "has 2 channels" in line and "two-channel" in line and "single" not in line


@pytest.mark.slow
def test_preview_does_not_repeat_the_sources_cleaning_warning(tmp_path):
    img = direction_coded(64) + 0.5
    img[3, 3, 2] = -2.0
    src = write_image(tmp_path / "neg.exr", img)
    proc = run_cli("prefilter", src, "-o", tmp_path / "ibl", "--size", "8", check=0)
    assert "replaced 1 negative value with 0" in proc.stderr
    proc = run_cli("preview", tmp_path / "ibl", "-o", tmp_path / "p.png", "--size", "64x32", "--samples", "4",
                   "--columns", "6", check=0)
    assert "replaced" not in proc.stderr, proc.stderr


@pytest.mark.slow
def test_build_prints_a_failed_bakes_error_on_stderr(tmp_path):
    (tmp_path / "hdri").mkdir()
    (tmp_path / "hdri" / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + bytes(300))
    (tmp_path / "envbake.toml").write_text('[[bake]]\nkind = "cubemap"\ninputs = "hdri/bad.exr"\n'
                                           'output = "out/{stem}.ktx2"\nface_size = 8\n')
    for args in ([], ["--json"], ["--quiet"]):
        proc = run_cli("build", *args, cwd=tmp_path, check=1)
        assert "envbake: error: hdri/bad.exr: not a readable image" in proc.stderr, (args, proc.stderr)


@pytest.mark.slow
@pytest.mark.parametrize("resolution", ["100000", "10000000"])
def test_sdf_refuses_a_grid_too_large_before_reporting_the_mesh(tmp_path, resolution):
    out = tmp_path / "s.ktx2"
    proc = run_cli("sdf", TORUS, "-o", out, "--resolution", resolution, check=2)
    assert "--max-voxels" in _one_error_line(proc) and "triangles" not in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("kind, preset, output, face", [("cubemap", "three", "sky3", "px.hdr"),
                                                      ("prefilter", "filament", "fil", "a_skybox.ktx")])
def test_build_checks_the_files_a_preset_writes(tmp_path, kind, preset, output, face):
    m = _manifest(tmp_path, f'[[bake]]\nkind = "{kind}"\ninputs = "hdri/a.exr"\noutput = "{output}"\n'
                            f'preset = "{preset}"\n\n[[bake]]\nkind = "cubemap"\ninputs = "{output}/{face}"\n'
                            'output = "o/{stem}.ktx2"\n')
    (tmp_path / output).mkdir()
    (tmp_path / output / face).write_bytes(b"an earlier bake's face, now another bake's input")
    with pytest.raises(ManifestError, match=rf"envbake.toml:1: output '{output}' would write over "
                                            rf"'{output}/{face}', the input of the bake at line 7"):
        plan(m)
