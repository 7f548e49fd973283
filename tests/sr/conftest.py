"""Fixtures shared by the SR tests: cache and results folders under tmp."""
from __future__ import annotations

from pathlib import Path

import pytest

from graspsr_lib import paths


@pytest.fixture()
def isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Cache and results folders under ``tmp_path``."""
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(paths, "RESULTS_DIR", tmp_path / "results")
    return tmp_path
