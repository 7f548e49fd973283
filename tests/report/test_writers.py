"""Table and figure writers, provenance, atomic replacement and the report's thesis order."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.common import provenance
from graspsr_lib.common.atomic import recover_folder, replace_folder
from graspsr_lib.report.build import collect_outputs, write_report
from graspsr_lib.common.figures import new_figure, render_figure
from graspsr_lib.report.run import Run
from graspsr_lib.report.tables import to_csv_text, to_latex_text, to_markdown_text


def _table() -> pd.DataFrame:
    return pd.DataFrame({"method": ["a|b", "c_d"], "acc": [96.6, np.nan], "n": [3, 4]})


def test_markdown_and_latex_text() -> None:
    md = to_markdown_text(_table(), float_digits=1)
    assert md.splitlines() == ["| method | acc | n |", "| :--- | ---: | ---: |",
                               "| a\\|b | 96.6 | 3 |", "| c_d | - | 4 |"]
    tex = to_latex_text(_table(), caption="50% of x", label="tab:t", float_digits=1)
    assert r"\caption{50\% of x}" in tex and r"c\_d & - & 4 \\" in tex and r"\begin{tabular}{lrr}" in tex


def test_csv_keeps_full_precision() -> None:
    frame = pd.DataFrame({"x": [1 / 3]})
    assert float(to_csv_text(frame).splitlines()[1]) == 1 / 3


def _figure():
    fig, ax = new_figure(3.0, 2.0)
    ax.plot([0, 1, 2], [1, 0, 1])
    ax.set_title("t")
    return fig


@pytest.mark.parametrize("fmt", ["png", "pdf"])
def test_figures_are_deterministic(fmt: str) -> None:
    first, second = render_figure(_figure(), fmt), render_figure(_figure(), fmt)
    assert first == second
    if fmt == "pdf":
        assert b"CreationDate" not in first
    else:
        assert b"Software" not in first and b"matplotlib" not in first


def test_figure_size_is_fixed() -> None:
    from PIL import Image
    import io

    image = Image.open(io.BytesIO(render_figure(_figure(), "png")))
    assert image.size == (450, 300)  # 3 x 2 inches at 150 dpi


def test_replace_folder_swaps_whole_folder(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    staged = tmp_path / "staged"
    staged.mkdir()
    (staged / "new.txt").write_text("new")
    replace_folder(staged, target)
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert not staged.exists() and not (tmp_path / ".out.old").exists()


def test_replace_folder_recovers_from_a_kill_between_renames(tmp_path: Path) -> None:
    target, old = tmp_path / "out", tmp_path / ".out.old"
    old.mkdir()
    (old / "complete.txt").write_text("old results")
    recover_folder(target)
    assert (target / "complete.txt").read_text() == "old results" and not old.exists()
    with pytest.raises(FileNotFoundError, match="staged folder"):
        replace_folder(tmp_path / "missing", target)
    assert (target / "complete.txt").is_file()


def test_figures_never_show_reference_subsets(tmp_path: Path) -> None:
    run = Run("01_x", "p", tmp_path, {}, {})
    run.record_source("ref", role="reference", kind="real", root=None)
    run.record_source("src", role="source", kind="embedded", root=None)
    with pytest.raises(ValueError, match="would show reference subsets"):
        run.write_figure(_figure(), "f", caption="c")
    run.write_figure(_figure(), "g", caption="c", sources=["src"])
    assert (tmp_path / "g.png").is_file()


def test_git_dirty_flag_ignores_results(tmp_path: Path) -> None:
    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@t")
    git("config", "user.name", "t")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("commit", "-qm", "c")
    assert provenance.git_state(tmp_path)["dirty"] is False
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "t.csv").write_text("a\n")
    assert provenance.git_state(tmp_path)["dirty"] is False
    (tmp_path / "code.py").write_text("x = 2\n")
    state = provenance.git_state(tmp_path)
    assert state["dirty"] is True and len(state["commit"]) == 40


def test_run_records_sources_and_refuses_duplicates(tmp_path: Path) -> None:
    data = tmp_path / "d.txt"
    data.write_text("hello")
    run = Run("01_x", "p", tmp_path / "out", {"a": 1}, {"data_dir": "x"})
    run.output_dir.mkdir()
    run.record_source("toy", role="source", kind="real", root=tmp_path, files=[data])
    run.write_table(_table(), "t1", caption="c", thesis_ref="Table 2.2")
    prov = json.loads((run.output_dir / "t1.provenance.json").read_text())
    [source] = prov["data_sources"]
    assert source["n_files"] == 1 and source["kind"] == "real"
    assert (run.output_dir / "t1.csv").is_file() and (run.output_dir / "t1.tex").is_file()
    with pytest.raises(ValueError, match="written twice"):
        run.write_table(_table(), "t1", caption="c")
    with pytest.raises(KeyError, match="unrecorded data sources"):
        run.write_table(_table(), "t2", caption="c", sources=["nope"])
    with pytest.raises(ValueError, match="data role"):
        run.record_source("bad", role="training", kind="real", root=None)
    run.finish()
    hashes = (run.output_dir / "inputs.sha256").read_text().split()
    assert hashes[0] == provenance.sha256_file(data)


def test_report_lists_outputs_in_thesis_order(tmp_path: Path) -> None:
    for notebook, refs in (("01_a", ["Table 3.1", None]), ("02_b", ["Table 2.1", "Fig 2.5"])):
        run = Run(notebook, "p", tmp_path / notebook, {}, {})
        run.output_dir.mkdir()
        for i, ref in enumerate(refs):
            run.write_table(_table(), f"{notebook}_t{i}", caption=f"caption {i}", thesis_ref=ref,
                            verdicts={"claim": "reproduced"})
        if notebook == "02_b":
            run.record_not_run("fig_missing", kind="figure", caption="a figure", reason="no data here",
                               thesis_ref="Fig 2.6")
        run.finish()
    entries = collect_outputs(tmp_path, ["01_a", "02_b"])
    assert [e.get("thesis_ref") for e in entries] == ["Fig 2.5", "Fig 2.6", "Table 2.1", "Table 3.1", None]
    md = write_report("p", tmp_path, ["01_a", "02_b", "03_c"]).read_text()
    assert "Not run (or failed) for this profile: 03_c" in md
    assert md.index("## Fig 2.5") < md.index("## Table 2.1") < md.index("## Table 3.1")
    assert "**claim**: reproduced" in md and "**Not run**: no data here" in md
    assert "<table>" in (tmp_path / "REPORT.html").read_text()
