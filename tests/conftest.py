"""Shared fixtures: the real reference subsets, skipped with a reason where absent."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from graspsr_lib import paths

# The CLI's --backend default is auto (time the runtimes once, export graphs): the suite pins torch, and the
# backend tests (tests/*/test_export*.py, tests/common/test_onnx_runtime.py) ask for the others explicitly.
os.environ.setdefault("GRASPSR_BACKEND", "torch")


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """``../shared/data`` (or ``$GRASPSR_REFERENCE_DIR``); skips the test when absent."""
    ref = paths.reference_dir()
    if ref is None:
        pytest.skip("reference subsets absent: ../shared/data not found and GRASPSR_REFERENCE_DIR unset")
    return ref


@pytest.fixture(scope="session")
def cornell_reference(reference_dir: Path) -> Path:
    path = reference_dir / "cornell"
    if not path.is_dir():
        pytest.skip(f"Cornell reference subset absent at {path}")
    return path


@pytest.fixture(scope="session")
def sr_reference(reference_dir: Path) -> Path:
    path = reference_dir / "sr"
    if not path.is_dir():
        pytest.skip(f"SR reference subset absent at {path}")
    return path


@pytest.fixture(scope="session")
def thesis_path() -> Path:
    if not paths.THESIS_PATH.is_file():
        pytest.skip(f"thesis text absent at {paths.THESIS_PATH}")
    return paths.THESIS_PATH


REAL_DATA_CHECK = paths.RESULTS_DIR / "ci" / "real_data_check.md"
"""Written by the smoke-profile notebook test: the transfer and real-image cross-validation on the reference subset."""


def pytest_sessionstart(session: pytest.Session) -> None:
    REAL_DATA_CHECK.unlink(missing_ok=True)


def pytest_terminal_summary(terminalreporter) -> None:  # noqa: ANN001 (pytest's reporter type is internal)
    """Print the real-data check of this session in the test output."""
    if REAL_DATA_CHECK.is_file():
        terminalreporter.section("real-data check (reference Cornell subset, smoke scale)")
        terminalreporter.write(REAL_DATA_CHECK.read_text())
