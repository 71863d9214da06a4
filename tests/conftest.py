"""Test tiers: pure core (numpy), vision (OpenCV), Blender (bpy; marked `blender`).

Blender tests run in both bpy 5.0.1 (.venv) and bpy 4.2.23 (.venv-bpy42); see ./dev test.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"

# Isolate Blender from the user's configuration before bpy is ever imported.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="handcapture-bpy-user-"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "blender" in item.nodeid.split("::")[0].split("/")[-1] or "test_blender" in item.nodeid:
            item.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture
def cli(tmp_path):
    """Run the CLI in-process: returns (status, stdout, stderr)."""
    import contextlib
    import io

    from handcapture.cli import main

    def run(*argv: str):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main([str(a) for a in argv])
            except SystemExit as e:  # argparse
                status = e.code if isinstance(e.code, int) else 2
        return status, out.getvalue(), err.getvalue()

    return run


def _bpy_needs_hard_exit() -> bool:
    mod = sys.modules.get("bpy")
    if mod is None:
        return False
    try:
        return tuple(mod.app.version) < (5, 0, 0)
    except Exception:
        return False


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # bpy 4.2 segfaults at interpreter exit after drivers or glTF export ran (../shared/design/
    # BLENDER.md): end the process here with pytest's real status.
    if _bpy_needs_hard_exit():
        status = getattr(config, "_handcapture_status", 0)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def pytest_sessionfinish(session, exitstatus):
    session.config._handcapture_status = int(exitstatus)
