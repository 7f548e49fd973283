"""Provenance: what produced an output (code commit, parameters, seeds, environment, input data)."""
from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.cpu import cpu_capabilities

#: Distributions whose versions are recorded with every result (the direct dependencies).
RECORDED_PACKAGES: tuple[str, ...] = (
    "torch", "torchvision", "numpy", "scipy", "pandas", "matplotlib", "opencv-python-headless",
    "scikit-learn", "scikit-image", "pybullet", "shapely", "pillow", "tifffile", "papermill",
)


def git_state(repo: Path = paths.REPO_ROOT) -> dict[str, Any]:
    """Commit hash and dirty flag of ``repo``; changes under ``results/`` do not count as dirty.

    Returns ``{"commit": str | None, "dirty": bool | None}`` (``None`` outside a git checkout).
    """
    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = git("status", "--porcelain", "--untracked-files=normal", "--", ".", ":(exclude)results")
    return {"commit": commit.strip(), "dirty": bool(status and status.strip())}


def package_versions(names: tuple[str, ...] = RECORDED_PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution in ``names`` (``None`` when not installed)."""
    versions: dict[str, str | None] = {}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def machine() -> dict[str, Any]:
    """CPU, GPU and torch thread facts of this machine.

    ``cpu_capabilities`` is :meth:`graspsr_lib.common.cpu.CpuCapabilities.as_record`: the AVX2, AVX-512,
    VNNI, native-bf16 and AMX flags, torch's CPU capability and the default precision they imply.
    """
    caps = cpu_capabilities()
    cpu_model = caps.model_name or platform.processor() or None
    facts: dict[str, Any] = {
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "cpu_model": cpu_model,
        "cpu_count": os.cpu_count(),
        "torch_threads": None,
        "cuda_available": None,
        "gpu": None,
        "cpu_capabilities": caps.as_record(),
    }
    import torch

    facts["torch_threads"] = torch.get_num_threads()
    facts["cuda_available"] = bool(torch.cuda.is_available())
    if facts["cuda_available"]:
        facts["gpu"] = torch.cuda.get_device_name(0)
    return facts


@lru_cache(maxsize=None)
def _sha256_cached(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file (cached per path, size and modification time within a process)."""
    stat = path.stat()
    return _sha256_cached(str(path.resolve()), stat.st_size, stat.st_mtime_ns)
