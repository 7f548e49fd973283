"""The report's first page is computed from the result files: editing a result CSV flips a verdict; the
budget table and its code warnings come from run.json / manifest.json; REPORT.md stays small and states
each protocol once; Table 2.1 reads like the thesis's; raw logs are linked."""
from __future__ import annotations

import json
import re
from collections import Counter
import shutil
from pathlib import Path

import pandas as pd
import pytest

from graspsr_lib import paths
from graspsr_lib.report.budget import code_state, comparability, compare_budget, load_budgets
from graspsr_lib.report.build import report_markdown
from graspsr_lib.report.claims import claims_frame, split_verdict
from graspsr_lib.report.protocols import common_protocol, protocol_lines
from graspsr_lib.report.rules import is_rule_key
from graspsr_lib.report.results import load_notebook, load_profile
from graspsr_lib.report.run import Run
from graspsr_lib.runner.notebooks import discover

DEFAULT = paths.RESULTS_DIR / "default"
ORDER = [spec.name for spec in discover()]


def _copy_results(target: Path) -> Path:
    """The published default results without the heavy files (weights, PDFs, images)."""
    if not (DEFAULT / "03_cornell_grasp_detection" / "manifest.json").is_file():
        pytest.skip("results/default has no published results")
    shutil.copytree(DEFAULT, target, ignore=shutil.ignore_patterns("*.pt", "*.pdf", "*.png", "*.ipynb", "*.html",
                                                                   "embsr_weights", "figures"))
    return target


@pytest.fixture(scope="module")
def default_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _copy_results(tmp_path_factory.mktemp("results") / "default")


def _row(folder: Path, claim_start: str) -> pd.Series:
    frame = claims_frame(load_profile(folder, ORDER))
    rows = frame[frame.claim.str.startswith(claim_start)]
    assert len(rows) == 1, (claim_start, frame.claim.tolist())
    return rows.iloc[0]


def test_split_verdict_reads_the_word_first_and_the_rule_after() -> None:
    assert split_verdict("holds: EMBSR 29.657 > EDSR 29.649 (+0.008)") == ("holds", "EMBSR 29.657 > EDSR 29.649 (+0.008)")
    assert split_verdict("does not hold: EDSR-PP 29.632 <= EDSR 29.649") == ("does not hold", "EDSR-PP 29.632 <= EDSR 29.649")
    assert split_verdict("not testable at this budget: noise 0.2 dB > effect") == \
        ("not testable at this budget", "noise 0.2 dB > effect")
    assert split_verdict("Contradicted; effect -0.3 dB beyond the noise") == ("contradicted", "effect -0.3 dB beyond the noise")
    assert split_verdict("holds for all 14 (method, scale) cells") == ("holds", "for all 14 (method, scale) cells")


def test_editing_a_result_csv_flips_the_verdicts(tmp_path: Path) -> None:
    folder = _copy_results(tmp_path / "default")
    before_ordering = _row(folder, "Ours(360) grasps more often")
    before_level = _row(folder, "Ours(360) succeeds in 90%")
    before_calibration = _row(folder, "calibration error below")
    before_offset = _row(folder, "offset beats no offset")

    trials = folder / "06_robot_trials" / "table_2_2.csv"
    table = pd.read_csv(trials)
    average = (table.object == "average") & (table.method == "Ours(360)")
    table.loc[average, ["success_pct", "ci_low_pct", "ci_high_pct"]] = [90.0, 74.4, 96.5]
    table.to_csv(trials, index=False)
    calibration = folder / "02_calibration" / "calibration_claim.csv"
    table = pd.read_csv(calibration)
    table.loc[table.quantity == "min_samples", "value_ours"] = 70.0
    table.to_csv(calibration, index=False)
    claims = folder / "03_cornell_grasp_detection" / "claims_table_2_1.csv"
    table = pd.read_csv(claims)
    flipped = {"contradicted": "supported", "supported": "contradicted", "not resolved": "supported"}
    table.loc[table.claim == "offset beats no offset", "claim_verdict"] = flipped[before_offset.verdict]
    table.to_csv(claims, index=False)

    after_ordering = _row(folder, "Ours(360) grasps more often")
    after_level = _row(folder, "Ours(360) succeeds in 90%")
    assert (before_level.verdict, after_level.verdict) == ("contradicted", "holds") or \
        before_level.verdict != after_level.verdict
    assert after_level.ours.startswith("90.0% [74.4, 96.5]")
    assert after_ordering.verdict == "holds" != before_ordering.verdict or before_ordering.verdict == "holds"
    assert _row(folder, "calibration error below").verdict == "contradicted" != before_calibration.verdict
    assert _row(folder, "offset beats no offset").verdict == flipped[before_offset.verdict]
    md = report_markdown("default", folder, ORDER)
    assert "| 90.0% [74.4, 96.5] |" in md


def test_the_report_starts_with_the_claims_and_budget_tables(default_copy: Path) -> None:
    md = report_markdown("default", default_copy, ORDER)
    claims, budgets = md.index("## Claims of the thesis"), md.index("## What we ran against what the thesis ran")
    first_output = md.index("## Outputs in thesis order")
    assert claims < budgets < first_output
    assert "| thesis ref | claim | thesis | ours | comparable? | verdict | rule |" in md[claims:budgets]
    assert "| notebook | data | ours / thesis | wall time | device | commit | code |" in md[budgets:first_output]
    # the budget numbers are the run's: epochs and folds of 03's run.json beside the thesis's 500 and 5
    run = json.loads((default_copy / "03_cornell_grasp_detection" / "run.json").read_text())
    assert f"training epochs {run['parameters']['epochs']} epochs / 500 epochs" in md
    assert f"cross-validation folds {run['parameters']['k_folds']} / 5" in md


def test_the_default_report_is_small_and_states_each_protocol_once(default_copy: Path) -> None:
    md = report_markdown("default", default_copy, ORDER)
    assert len(md.encode()) < 60_000
    stated: Counter[str] = Counter()  # a line once per notebook whose common protocol holds it
    for notebook in load_profile(default_copy, ORDER).values():
        protocols = [o.get("protocol") or {} for o in notebook.manifest["outputs"]]
        stated.update(line for line in protocol_lines(common_protocol(protocols))
                      if len(line) > 30 and not is_rule_key(line.split("`")[1] if line.startswith("- `") else ""))
        # (a rule's text is stated once, under ## Rules, and linked from its protocol line)
    assert stated
    lines = Counter(md.splitlines())  # whole lines: one notebook's line may begin another's (03's and 07's metric)
    for line, times in stated.items():
        assert lines[line] == times, line
    assert not re.search(r"\{\"[a-z_]+\": \{", md), "a nested protocol dictionary is printed"


def test_table_2_1_is_in_the_thesis_shape_without_diffs(default_copy: Path) -> None:
    md = report_markdown("default", default_copy, ORDER)
    section = md[md.index("### Table 2.1: [table_2_1]"):md.index("### Table 2.1: [table_2_1_literature]")]
    assert "object_25 (ours / thesis)" in section and "_diff" not in section
    header = next(line for line in section.splitlines() if line.startswith("| method"))
    assert header.count("(ours / thesis)") == 8
    assert "mb_thesis" in section and "48.50" in section  # the thesis's Darknet-19 MB beside ours


def test_raw_logs_are_linked_with_their_caption(default_copy: Path) -> None:
    md = report_markdown("default", default_copy, ORDER)
    for notebook, name in (("06_robot_trials", "trials"), ("02_calibration", "calibration_curve"),
                           ("03_cornell_grasp_detection", "table_2_1_folds")):
        start = md.index(f"[{name}]({notebook}/{name}.csv)")
        line_start = md.rfind("\n", 0, start) + 1
        if md.startswith("| ", line_start):  # a row of the beyond-the-thesis table: the link and its caption
            row = md[line_start:md.index("\n", start)]
            caption = load_notebook(default_copy, notebook).output(name)["caption"]
            assert caption[:60] in row and row.count(" | ") <= 3, name
            continue
        section = md[start:]
        section = section[:section.index("\n### ")]
        assert "columns: the CSV its heading links." in section and section.count("\n|") == 0, name


def test_comparability_names_what_differs(default_copy: Path) -> None:
    notebook = load_notebook(default_copy, "03_cornell_grasp_detection")
    comparisons = compare_budget(notebook, load_budgets()["03_cornell_grasp_detection"])
    entry = notebook.output("table_2_1")
    assert comparability(entry, comparisons) == "no: data, budget, protocol"
    real = {**entry, "data_sources": [{**s, "kind": "real"} for s in entry["data_sources"]]}
    same = [type(c)(c.item, c.item.thesis, True) for c in comparisons]
    assert comparability(real, same) == "same data, protocol and budget"


def test_budget_quotes_are_the_thesis_s_words(thesis_path: Path) -> None:
    text = " ".join(thesis_path.read_text(encoding="utf-8").split())
    words = {5: "five"}
    for notebook, items in load_budgets().items():
        for item in items:
            quote = " ".join(item.quote.split())
            assert quote in text, (notebook, item.quantity)
            if isinstance(item.thesis, (int, float)) and item.thesis not in (1, 1.0):
                assert (f"{item.thesis:g}" in quote or words.get(int(item.thesis), "@") in quote.lower()), \
                    (notebook, item.quantity)


def test_code_state_by_the_recorded_fingerprint(tmp_path: Path) -> None:
    run = Run("01_toy", "toyp", tmp_path / "01_toy", {}, {})
    run.output_dir.mkdir(parents=True)
    run.write_table(pd.DataFrame({"a": [1]}), "toy", caption="toy")
    run.finish()
    notebook = load_notebook(tmp_path, "01_toy")
    recorded = notebook.manifest["code"]
    assert "graspsr_lib.report.run" in recorded["fingerprint"]
    assert code_state(notebook).current is True
    manifest_path = tmp_path / "01_toy" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["code"]["fingerprint"]["graspsr_lib.report.run"] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    state = code_state(load_notebook(tmp_path, "01_toy"))
    assert state.current is False and state.basis == "fingerprint"
    assert state.reasons == ("code of graspsr_lib.report.run changed",)
    md = report_markdown("toyp", tmp_path, ["01_toy"])
    assert "**Warning**: `01_toy` produced by code other than today's" in md


def test_runs_without_a_fingerprint_fall_back_to_their_commit(default_copy: Path) -> None:
    notebook = load_notebook(default_copy, "01_datasets")
    if "code" in notebook.manifest:
        pytest.skip("these results record a code fingerprint")
    state = code_state(notebook)
    assert state.basis == "commit"
    md = report_markdown("default", default_copy, ORDER)
    if state.current is False:
        assert "`01_datasets` recorded no code fingerprint" in md


def test_table_2_1_claim_cells_read_paired_outcomes_and_older_fold_differences() -> None:
    from types import SimpleNamespace

    from graspsr_lib.report.claims import _ours_pair

    paired = SimpleNamespace(effect_points=12.5, paired_images=80, shared_folds=3, p_value=0.0123)
    assert _ours_pair(paired) == "+12.5 points on 80 paired images over 3 folds (McNemar p = 0.0123)"
    older = SimpleNamespace(mean_difference=-17.02, spread_of_difference=11.5, shared_folds=3)
    assert _ours_pair(older).startswith("-17.0 ± 11.5 points over 3 folds")


def test_table_2_2_variants_are_shown_in_the_thesis_shape(default_copy: Path) -> None:
    """A declared variant of Table 2.2 (e.g. ``table_2_2_matched_scale``) is printed as the thesis's grid
    (objects x methods, ours / thesis), like the primary table, never as its long per-method listing."""
    variants = sorted(p.stem for p in (default_copy / "06_robot_trials").glob("table_2_2_*.csv"))
    if not variants:
        pytest.skip("the published 06 results declare no Table 2.2 variant")
    md = report_markdown("default", default_copy, ORDER)
    for name in variants:
        start = md.index(f"### Table 2.2: [{name}]")
        section = md[start: md.index("\n### ", start + 1)]
        assert "| object | Lenz* (ours / thesis) |" in section, section[:400]
        assert "| Lenz (ours) | toothbrush |" not in section
