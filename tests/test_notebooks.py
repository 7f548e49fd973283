"""The notebooks end to end: paired sources, the smoke profile, a paper dry run, no reference subsets."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jupytext
import nbformat
import pandas as pd
import pytest

from graspsr_lib import paths
from graspsr_lib.runner import notebooks as nbs
from tests.conftest import REAL_DATA_CHECK

NOTEBOOKS = nbs.discover()


def _cells(notebook) -> list[tuple[str, str]]:
    return [(c.cell_type, c.source.strip()) for c in notebook.cells]


@pytest.mark.parametrize("spec", NOTEBOOKS, ids=lambda s: s.name)
def test_ipynb_matches_its_py_source_and_has_no_outputs(spec: nbs.NotebookSpec) -> None:
    source = spec.path.with_suffix(".py")
    assert source.is_file(), f"{source} missing: every notebook is paired with a py:percent source"
    ipynb = nbformat.read(spec.path, as_version=4)
    assert _cells(jupytext.read(source)) == _cells(ipynb), f"{spec.path} differs from {source}: run make notebooks"
    assert all(not c.get("outputs") for c in ipynb.cells if c.cell_type == "code"), f"{spec.path} has outputs"


def _reproduce(results: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graspsr_lib", "reproduce", "--results-dir", str(results), *args],
                          cwd=paths.REPO_ROOT, capture_output=True, text=True, timeout=3600)


def _check_published(profile_dir: Path) -> None:
    for spec in NOTEBOOKS:
        folder = profile_dir / spec.name
        manifest = json.loads((folder / "manifest.json").read_text())
        assert manifest["outputs"], f"{spec.name} wrote no outputs"
        for output in manifest["outputs"]:
            if output.get("not_run"):
                assert not output["files"] and output["not_run"].strip(), f"{spec.name}: {output['name']}"
                continue
            assert (folder / f"{output['name']}.provenance.json").is_file()
            for name in output["files"]:
                assert (folder / name).stat().st_size > 0, f"{folder / name} empty"
        assert (profile_dir / "notebooks" / f"{spec.name}.ipynb").is_file()
    assert (profile_dir / "REPORT.md").is_file() and (profile_dir / "REPORT.html").is_file()


@pytest.mark.notebooks
def test_smoke_profile_runs_every_notebook(tmp_path: Path) -> None:
    done = _reproduce(tmp_path, "--profile", "smoke")
    assert done.returncode == 0, done.stdout + done.stderr
    _check_published(tmp_path / "smoke")
    _report_real_data_check(tmp_path / "smoke" / "03_cornell_grasp_detection")


def _report_real_data_check(folder: Path) -> None:
    """Copy 03's transfer table (detectors trained on the rendered set, scored on the real reference subset, and
    cross-validation inside it) to results/ci/ for the terminal summary; check its rows when the subset exists."""
    table = folder / "transfer_to_real.md"
    REAL_DATA_CHECK.parent.mkdir(parents=True, exist_ok=True)
    if paths.reference_dir() is None or not (paths.reference_dir() / "cornell").is_dir():
        REAL_DATA_CHECK.write_text("not run: no reference Cornell subset (../shared/data/cornell absent)\n")
        return
    assert table.is_file(), f"{table} missing although the reference Cornell subset is present"
    REAL_DATA_CHECK.write_text(table.read_text())
    frame = pd.read_csv(folder / "transfer_to_real.csv")
    models = set(frame["model"])
    assert {"Darknet-19 360 offset RGB trained on rendered", "Darknet-19 224 offset RGB trained on rendered",
            "trivial baseline fitted on rendered"} <= models, models
    assert frame.filter(["25", "30", "35", "40"]).apply(lambda c: c.between(0, 100)).all().all()


@pytest.mark.notebooks
def test_paper_profile_dry_run(tmp_path: Path) -> None:
    done = _reproduce(tmp_path, "--profile", "paper", "--dry-run")
    assert done.returncode == 0, done.stdout + done.stderr
    _check_published(tmp_path / "paper-dry")


@pytest.mark.notebooks
def test_datasets_notebook_without_reference_subsets(tmp_path: Path) -> None:
    done = _reproduce(tmp_path, "--profile", "smoke", "--only", "01_*", "--no-reference")
    assert done.returncode == 0, done.stdout + done.stderr
    stats = pd.read_csv(tmp_path / "smoke" / "01_datasets" / "dataset_statistics.csv")
    reference = stats[stats["role"] == "reference"]
    assert set(reference["kind"]) == {"absent"} and reference["note"].str.startswith("not run").all()


# 06 no longer copies 03's training parameters: it builds 03's detector setup from 03's parameters in the
# profile (graspsr_lib.grasp.detector_setup), checked in tests/grasp/test_detector_setup.py.
