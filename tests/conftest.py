"""Shared fixtures: paths to ../shared (tests that need it skip cleanly without it), a runner for the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
HDRI_DIR = SHARED / "hdri"
MESH_DIR = SHARED / "meshes"
SAMPLE_HDRI = ROOT / "sample_hdris" / "sunset.exr"


def shared_hdris() -> list[Path]:
    return sorted(HDRI_DIR.glob("*.exr")) if HDRI_DIR.is_dir() else []


@pytest.fixture
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is not present")
    return SHARED


def run_cli(*args, cwd=None, env=None, check=None):
    """Run `python -m envbake ARGS` (what the `envbake` command runs) in a subprocess; returns
    CompletedProcess (text)."""
    full_env = dict(os.environ, **(env or {}))
    proc = subprocess.run([sys.executable, "-m", "envbake", *map(str, args)], cwd=cwd, env=full_env,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if check is not None and proc.returncode != check:
        raise AssertionError(f"exit {proc.returncode} != {check}\nstdout: {proc.stdout}\nstderr: {proc.stderr}")
    return proc
