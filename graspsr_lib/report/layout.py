"""Names of the folders inside ``results/<profile>/`` that the runner and the report both rely on.

Standard library only, so the runner can import it before any heavy module.
"""
from __future__ import annotations

from pathlib import Path

#: ``failed/<notebook>.ipynb``: the executed copy of a failed run.
FAILED_FOLDER = "failed"
#: ``.locks/<notebook>.lock``: held by the one run of that notebook.
LOCKS_FOLDER = ".locks"


def notebook_lock_path(profile_dir: Path, notebook: str) -> Path:
    """``<profile_dir>/.locks/<notebook>.lock``: the lock one run of ``notebook`` holds."""
    return Path(profile_dir) / LOCKS_FOLDER / f"{notebook}.lock"
