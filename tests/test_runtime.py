"""The OpenCL runtime: device choice, kernels by name, the on-disk program cache, packaging of kernels/."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from envbake import runtime
from envbake.errors import EnvbakeError

from .conftest import ROOT


def test_device_specs_resolve():
    devices = runtime.list_devices()
    assert devices, "the PoCL wheel should always provide a CPU device"
    first = devices[0][0]
    assert runtime.choose_device(f"{first.platform_index}:{first.device_index}")[0] == first
    assert runtime.choose_device(first.name[:6].lower())[0].name == first.name
    assert runtime.choose_device("cpu")[0].type == "cpu"
    default = runtime.choose_device(None)[0]
    gpus = [i for i, _ in devices if i.type == "gpu"]
    cpus = [i for i, _ in devices if i.type == "cpu"]
    assert default == (gpus[0] if gpus else min(cpus, key=runtime._cpu_unknown_to_compiler))
    with pytest.raises(EnvbakeError, match="no OpenCL device matches '9:9'"):
        runtime.choose_device("9:9")


def test_env_variable_chooses_device(monkeypatch):
    first = runtime.list_devices()[0][0]
    monkeypatch.setenv("ENVBAKE_DEVICE", f"{first.platform_index}:{first.device_index}")
    assert runtime.choose_device(None)[0] == first


def test_default_skips_a_pocl_whose_llvm_does_not_know_the_cpu(monkeypatch):
    # PoCL 3.0 (the pip wheel, LLVM 14) on an AMD Zen 5 names the CPU 'generic' and builds nothing;
    # a system PoCL beside it knows the CPU and must be the default, whatever the platform order.
    def cpu(platform_index, hstr):
        return runtime.DeviceInfo(platform_index, 0, "Portable Computing Language", "pthread-AMD EPYC", "cpu",
                                  2, 1 << 30, f"OpenCL 3.0 PoCL HSTR: pthread-x86_64-{hstr}"), None

    broken, working = cpu(0, "unknown-linux-gnu-generic"), cpu(1, "pc-linux-gnu-skylake-avx512")
    for order in ([broken, working], [working, broken]):
        monkeypatch.setattr(runtime, "list_devices", lambda order=order: order)
        assert runtime.choose_device(None) == working
    monkeypatch.setattr(runtime, "list_devices", lambda: [broken])
    assert runtime.choose_device(None) == broken  # the only one: its build error then says what to install


def test_no_platform_says_how_to_get_one(monkeypatch):
    monkeypatch.setattr(runtime, "list_devices", lambda: [])
    with pytest.raises(EnvbakeError, match="pocl-binary-distribution"):
        runtime.choose_device(None)


def test_kernels_by_name_and_unknown_name():
    rt = runtime.get()
    assert rt.kernel("cube_downsample") is rt.kernel("cube_downsample")
    with pytest.raises(EnvbakeError, match="no OpenCL kernel named no_such_kernel"):
        rt.kernel("no_such_kernel")


def test_program_cache_is_written_and_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("ENVBAKE_CACHE_DIR", str(tmp_path))
    first = runtime.Runtime()
    first.kernel("cube_downsample")
    cached = list((tmp_path / "programs").glob("*.bin"))
    assert len(cached) == 1 and cached[0].stat().st_size > 0
    stamp = cached[0].stat().st_mtime_ns
    second = runtime.Runtime()
    second.kernel("cube_downsample")  # loads the binary: no new file, same file untouched
    assert list((tmp_path / "programs").glob("*.bin")) == cached and cached[0].stat().st_mtime_ns == stamp
    # the cached program computes the same thing as a fresh build
    n = 4
    src = np.random.default_rng(0).random((6, n, n, 4), dtype=np.float32)
    outs = []
    for rt in (first, second):
        buf = rt.empty(6 * 2 * 2 * 16)
        rt.run("cube_downsample", (2, 2, 1), rt.to_device(src), np.int32(n), buf)
        outs.append(rt.to_host(buf, (6, 2, 2, 4)))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_device_identity_is_remembered_under_a_fingerprint(tmp_path, monkeypatch):
    """Cache keys name the device; a no-op build reads it from a memo instead of loading pyopencl.
    The memo is keyed by what decides the choice: a changed OpenCL environment asks the driver again."""
    if runtime._device_fingerprint(None) is None:
        pytest.skip("no boot id here: the identity is asked of the driver every time")
    monkeypatch.setenv("ENVBAKE_CACHE_DIR", str(tmp_path))
    memo = tmp_path / "devices.json"
    info, device = runtime.choose_device(None)
    truth = {"platform": info.platform, "name": info.name, "type": info.type, "version": info.version,
             "driver": device.driver_version.strip()}
    assert runtime.device_identity(None) == truth
    (fingerprint, kept), = json.loads(memo.read_text()).items()
    assert kept == truth
    memo.write_text(json.dumps({fingerprint: dict(truth, name="remembered")}))
    assert runtime.device_identity(None)["name"] == "remembered"   # read back, not asked again
    monkeypatch.setenv("POCL_DEVICES", "cpu")                          # what OpenCL offers may change
    assert runtime._device_fingerprint(None) != fingerprint
    assert runtime.device_identity(None) == truth and len(json.loads(memo.read_text())) == 2
    monkeypatch.delenv("POCL_DEVICES")
    assert runtime._device_fingerprint("gpu") != fingerprint           # another spec, another entry
    memo.write_text("{not json")
    assert runtime.device_identity(None) == truth and fingerprint in json.loads(memo.read_text())


def test_open_early_hands_its_runtime_to_get_and_its_errors_too(monkeypatch):
    """open_early opens the device on a thread while the input is read; get() waits for it. A spec
    that matches nothing fails in get() with the usual message, not on the thread."""
    monkeypatch.setattr(runtime, "_current", {})
    runtime.open_early("cpu", ("cubemap.cl",))
    rt = runtime.get("cpu")
    assert rt.info.type == "cpu" and "cubemap.cl" in rt._programs and runtime.get("cpu") is rt
    runtime.open_early("no such device anywhere")
    with pytest.raises(EnvbakeError, match="no OpenCL device matches 'no such device anywhere'"):
        runtime.get("no such device anywhere")
    assert runtime._opening == {}


def test_includes_are_expanded():
    text = runtime.load_source("cubemap.cl")
    assert '#include "common.h"' not in text and "inline int dir_to_face" in text


@pytest.mark.slow
def test_wheel_ships_the_kernels(tmp_path):
    """An installed envbake (not only the checkout) finds kernels/: they are inside the wheel."""
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    if proc.returncode != 0 and "No module named" in proc.stderr:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    wheel = next(tmp_path.glob("envbake-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for kernel in sorted(p.name for p in (ROOT / "kernels").iterdir() if p.suffix in (".cl", ".h")):
        assert f"envbake/kernels/{kernel}" in names
    # the `envbake` command is the entry that starts an input's decode before loading the CLI
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "envbake = envbake.__main__:run" in zipfile.ZipFile(wheel).read(entry_points).decode()
