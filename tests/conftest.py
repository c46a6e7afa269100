"""Paths to the test data (tests/data: real HDRIs, conventions.json; meshes are in tests/meshes.py),
a runner for the CLI, and the markers' rules and --fuzz-cases option (docs/testing.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
HDRI_DIR = DATA / "hdri"
REAL_HDRIS = ("courtyard", "forest", "studio", "sunset")  # HDRI_DIR / f"{name}.exr"
SAMPLE_HDRI = ROOT / "sample_hdris" / "sunset.exr"


def no_constant(name):
    """For json.loads(parse_constant=...): NaN and Infinity are not JSON, and envbake writes neither."""
    raise AssertionError(f"{name} in a written JSON file")


def run_cli(*args, cwd=None, env=None, check=None):
    """Run `python -m envbake ARGS` (what the `envbake` command runs) in a subprocess; returns
    CompletedProcess (text)."""
    full_env = dict(os.environ, **(env or {}))
    proc = subprocess.run([sys.executable, "-m", "envbake", *map(str, args)], cwd=cwd, env=full_env,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if check is not None and proc.returncode != check:
        raise AssertionError(f"exit {proc.returncode} != {check}\nstdout: {proc.stdout}\nstderr: {proc.stderr}")
    return proc


# -- markers and options (declared in pyproject.toml; docs/testing.md) ---------------------------

# Tests that need an outside tool or run long by nature: each of these markers implies `slow`, so
# `pytest -m "not slow"` (the edit-test loop) leaves them all out.
SLOW_BY_NATURE = ("browser", "oclgrind", "cluster", "fuzz")


def pytest_addoption(parser):
    parser.addoption("--fuzz-cases", type=int, default=None, metavar="N",
                     help="cases per fuzzer in tests/test_fuzz.py, for a long fuzz run (default: each "
                          "fuzzer's own count; the environment variable ENVBAKE_FUZZ_CASES does the same)")


@pytest.hookimpl(tryfirst=True)  # before -m deselects on the markers
def pytest_collection_modifyitems(config, items):
    for item in items:
        if not item.get_closest_marker("slow") and any(item.get_closest_marker(m) for m in SLOW_BY_NATURE):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def fuzz_cases(pytestconfig) -> int | None:
    """The --fuzz-cases (or ENVBAKE_FUZZ_CASES) count, or None for each fuzzer's own."""
    value = pytestconfig.getoption("--fuzz-cases")
    if value is None and os.environ.get("ENVBAKE_FUZZ_CASES"):
        text = os.environ["ENVBAKE_FUZZ_CASES"]
        if not text.strip().isdigit():
            raise pytest.UsageError(f"ENVBAKE_FUZZ_CASES must be a number of cases, not {text!r}")
        value = int(text)
    if value is not None and value < 1:
        raise pytest.UsageError(f"--fuzz-cases must be at least 1, not {value}")
    return value
