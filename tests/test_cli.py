"""The command line: exit codes, one-line errors that name the file, nothing written on failure."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from .conftest import SAMPLE_HDRI, no_constant, run_cli
from .test_cubemap import direction_coded, write_image


def _only_error_line(proc, path):
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert str(path) in lines[0] and lines[0].startswith("envbake: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("case", ["missing", "empty", "garbage", "truncated", "aspect", "single_channel"])
def test_bad_input_exits_1_with_one_line(tmp_path, case):
    src = tmp_path / f"{case}.exr"
    if case == "empty":
        src.write_bytes(b"")
    elif case == "garbage":
        src.write_bytes(b"\x76\x2f\x31\x01" + bytes(range(256)) * 4)
    elif case == "truncated":
        src.write_bytes(SAMPLE_HDRI.read_bytes()[:20000])
    elif case == "aspect":
        write_image(src, np.ones((100, 300, 3), np.float32))
    elif case == "single_channel":
        write_image(src, np.ones((64, 128, 1), np.float32))
    out = tmp_path / "out.ktx2"
    proc = run_cli("cubemap", src, "-o", out, check=1)
    line = _only_error_line(proc, src)
    expected = {"missing": "no such file", "empty": "empty", "garbage": "not a readable image",
                "truncated": "corrupt", "aspect": "aspect ratio", "single_channel": "single-channel"}[case]
    assert expected in line
    assert proc.stdout == ""  # nothing from OpenImageIO either (an unread error is printed there at exit)
    assert not out.exists() and list(tmp_path.glob("*.tmp*")) == []


def test_non_finite_and_negative_texels_are_replaced_with_a_count(tmp_path):
    img = direction_coded(64)
    img[0, 0, 0] = np.nan
    img[1, 1, 1] = -3.0
    img[2, 2, 2] = np.inf
    src = write_image(tmp_path / "bad.exr", img)
    out = tmp_path / "c.ktx2"
    proc = run_cli("cubemap", src, "-o", out, "--size", "8", check=0)
    assert "replaced 1 NaN and 1 negative value with 0 and 1 +Inf with 65504" in proc.stderr
    info = json.loads(run_cli("info", out, "--json", check=0).stdout)
    assert all(np.isfinite(v) for s in info["level_stats"] for v in s["max"])


def test_eight_bit_input_warns_and_decodes_srgb(tmp_path):
    img = np.full((32, 64, 3), 128, np.uint8)
    src = write_image(tmp_path / "ldr.png", img, "uint8")
    out = tmp_path / "c.ktx2"
    proc = run_cli("cubemap", src, "-o", out, "--size", "4", "--no-mips", "--format", "rgba32f", check=0)
    assert "not HDR" in proc.stderr
    mean = json.loads(run_cli("info", out, "--json", check=0).stdout)["level_stats"][0]["mean"]
    assert mean[0] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-4)  # sRGB 128 → 0.2158 linear


@pytest.mark.parametrize("spelling", ["./sky.exr", "sky.exr"])
def test_the_command_bakes_what_the_library_bakes(tmp_path, spelling):
    """The `envbake` command starts decoding its input before it loads the CLI (envbake.__main__);
    what it writes is what envbake.cubemap() writes, however the path is spelt."""
    import envbake

    src = write_image(tmp_path / "sky.exr", direction_coded(64) * 3, "half")
    run_cli("cubemap", spelling, "-o", "cli.ktx2", "--size", "16", "--quiet", cwd=tmp_path, check=0)
    envbake.cubemap(src, tmp_path / "lib.ktx2", envbake.CubemapOptions(face_size=16))
    assert (tmp_path / "cli.ktx2").read_bytes() == (tmp_path / "lib.ktx2").read_bytes()


@pytest.mark.parametrize("args", [["--size", "100"], ["--format", "rgb8"], ["--container", "png"], ["--bogus"]])
def test_usage_errors_exit_2(tmp_path, args):
    proc = run_cli("cubemap", SAMPLE_HDRI, "-o", tmp_path / "c.ktx2", *args)
    assert proc.returncode == 2, proc.stderr
    assert not (tmp_path / "c.ktx2").exists()


def test_quiet_pipeline_use_prints_nothing(tmp_path):
    src = write_image(tmp_path / "d.exr", direction_coded(64))
    proc = run_cli("cubemap", src, "-o", tmp_path / "c.ktx2", "--size", "8", "--quiet", check=0)
    assert proc.stdout == "" and proc.stderr == ""


@pytest.mark.slow
def test_info_text_and_json(tmp_path):
    src = write_image(tmp_path / "d.exr", direction_coded(64))
    for ext in (".ktx2", ".dds", ".exr"):
        out = tmp_path / f"c{ext}"
        run_cli("cubemap", src, "-o", out, "--size", "8", "--format", "rgba32f", check=0)
        report = json.loads(run_cli("info", out, "--json", check=0).stdout)
        assert report["type"] == "cube" and report["faces"] == 6, report
        stats0 = report["level_stats"][0]
        assert 0.0 <= stats0["min"][0] <= stats0["mean"][0] <= stats0["max"][0] <= 2.0
        text = run_cli("info", out, check=0).stdout
        assert "cube" in text and "level 0" in text


def test_info_rejects_invalid_files(tmp_path):
    bad = tmp_path / "bad.ktx2"
    bad.write_bytes(b"\xabKTX 20\xbb\r\n\x1a\n" + b"\0" * 20)
    _only_error_line(run_cli("info", bad, check=1), bad)
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    _only_error_line(run_cli("info", other, check=1), other)


def test_devices_lists_and_marks_default():
    proc = run_cli("devices", check=0)
    lines = proc.stdout.strip().splitlines()
    assert lines and sum(line.startswith("*") for line in lines) == 1
    assert "compute units" in lines[0] and "OpenCL" in lines[0]


def test_bad_device_is_a_clear_error(tmp_path):
    proc = run_cli("cubemap", SAMPLE_HDRI, "-o", tmp_path / "c.ktx2", "--device", "no-such-device", check=1)
    assert "no OpenCL device matches 'no-such-device'" in proc.stderr


# -- defects the fuzzers (test_fuzz.py) found, each on a file made by hand, failing before its fix ----

def test_info_reports_non_finite_texels_in_strict_json(tmp_path):
    """A KTX2 level with NaN and infinities: `info --json` is strict JSON, with min/max/mean of the
    finite texels and the count of the others (json.dumps wrote NaN before)."""
    from envbake import ktx2
    from envbake.texture import Texture

    level = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    data = bytearray(ktx2.encode(Texture("2d", [level], "rgba32f")))
    level[0, 0, 0], level[1, 2, 0], level[0, 1, 1] = np.nan, np.inf, -np.inf
    level[..., 3] = np.nan      # a channel with no finite texel
    (offset,) = struct.unpack_from("<Q", data, 80)
    data[offset:offset + level.nbytes] = level.astype("<f4").tobytes()  # the writer itself stores none of them
    path = tmp_path / "nan.ktx2"
    path.write_bytes(bytes(data))
    proc = run_cli("info", path, "--json", check=0)
    stats = json.loads(proc.stdout, parse_constant=no_constant)["level_stats"][0]
    flat = level.reshape(-1, 4).astype(np.float64)
    for c in range(3):
        good = flat[np.isfinite(flat[:, c]), c]
        assert (stats["min"][c], stats["max"][c]) == (good.min(), good.max())
        assert stats["mean"][c] == pytest.approx(good.mean(), rel=1e-12)
    assert stats["non_finite"] == [2, 1, 0, 6] and stats["min"][3] is None
    assert "non-finite [2, 1, 0, 6]" in run_cli("info", path, check=0).stdout


def test_containers_read_refuses_a_folder(tmp_path):
    from envbake import containers
    from envbake.errors import InputError

    with pytest.raises(InputError, match="is not a regular file"):
        containers.read(tmp_path)
