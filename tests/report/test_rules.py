"""Rules stated once and linked, the paired evidence shortened, claims of several scales on one row, and
the outputs beyond the thesis in one table."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from graspsr_lib.report.claims import compact_evidence, paired_evidence
from graspsr_lib.report.first_page import collapse_scales
from graspsr_lib.report.results import NotebookResults
from graspsr_lib.report.rules import collect_rules, refer, rules_section
from graspsr_lib.report.sections import beyond_section, output_section, protocol_section, verdict_bullets

NOISE = "'A beats B' is judged on the per-image paired differences d_i over the same images: holds when ..." * 2
CONVERGENCE = "converged = validation PSNR gains less than 0.05 dB over the last quarter of the iterations, " * 2


def notebook(name: str, outputs: list[dict]) -> NotebookResults:
    return NotebookResults(name, Path(name), {"outputs": outputs}, {})


def test_rules_are_collected_once_named_by_their_key_and_linked() -> None:
    results = {"04": notebook("04", [
        {"name": "t31", "protocol": {"noise rule": NOISE, "channel": "rgb"}},
        {"name": "t32", "protocol": {"noise rule": NOISE, "modules": {"convergence_rule": CONVERGENCE}}},
        {"name": "claims", "protocol": {"rule": "short rule"}},  # too short to name: stays in place
        {"name": "other", "protocol": {"noise rule": NOISE.upper()}},  # another text under the same name
    ])}
    rules = collect_rules(results)
    assert [(r.name, r.text) for r in rules] == [("noise rule", NOISE.strip()), ("convergence rule", CONVERGENCE.strip()),
                                                ("noise rule (2)", NOISE.upper().strip())]
    text = refer(f"holds: {NOISE.strip()}; EDSR had not converged ({CONVERGENCE.strip()}); short rule", rules)
    assert text == "holds: [noise rule](#rules); EDSR had not converged ([convergence rule](#rules)); short rule"
    section = "\n".join(rules_section(rules))
    assert section.count(NOISE.strip()) == 1 and '<a id="rules"></a>' in section


def test_a_long_data_description_is_stated_in_its_protocol_section_and_linked_from_its_outputs() -> None:
    data = "embedded photographs split by scene group (seed 0): train [...] evaluation [...] " * 3
    entries = [{"name": "t", "kind": "figure", "files": ["t.png"], "caption": f"Mean PSNR on 5 images ({data})",
                "protocol": {"data": data, "channel": "rgb"}},
               {"name": "u", "kind": "figure", "files": ["u.png"], "caption": "Crops.", "protocol": {"data": data}}]
    results = {name: NotebookResults(name, Path(name), {"outputs": entries}, {}) for name in ("04_div2k_sr", "05_x")}
    for name, nb in results.items():  # two notebooks with the same data: each states it in its own section
        protocol = "\n".join(protocol_section(nb))
        assert protocol.count(f"- `data`: {data}") == 1
        section = "\n".join(output_section(nb, entries[0], {"data": data}, comparable=False))
        assert data not in section and f"the data of [{name}](#protocol-{name})" in section
    beyond = "\n".join(beyond_section([(results["05_x"], entries[0])], {"05_x": {"data": data}}))
    assert data not in beyond and "Mean PSNR on 5 images (the data of [05_x](#protocol-05_x))" in beyond
    short = "\n".join(output_section(results["05_x"], {**entries[0], "caption": "x (short)"}, {"data": "short"},
                                      comparable=False))
    assert "x (short)" in short  # a short description stays in place


def test_paired_evidence_is_shortened_and_its_thresholds_dropped() -> None:
    text = ("EDSR: module ab had not converged (x); EDSR - Bicubic: mean d = +1.959 dB, SE = 0.424 dB, n = 5 "
            "(rule: > 0.05 dB and > 2 SE)")
    assert paired_evidence(text) == ("+1.959 dB (SE 0.424, n = 5)", "EDSR: module ab had not converged (x)")
    assert paired_evidence("no evidence here") == ("", "no evidence here")
    assert compact_evidence("holds: A - B: mean d = -0.100 dB, SE = 0.020 dB, n = 3 (rule: > 0.05 dB)") == (
        "holds: A - B: d = -0.100 dB (SE 0.020, n = 3)")


def test_claims_that_differ_only_in_scale_share_a_row() -> None:
    columns = ["thesis ref", "claim", "thesis", "ours", "comparable?", "verdict", "rule"]
    frame = pd.DataFrame([
        ["Table 3.1", "EDSR > Bicubic at x2", "-", "+2.0 dB", "no: data", "not testable at this budget", "R; EDSR x2 not converged"],
        ["Table 3.1", "EDSR > Bicubic at x4", "-", "+1.0 dB", "no: data", "holds", "R"],
        ["Table 3.1", "EMBSR > EDSR at x4", "+0.1 dB", "+0.2 dB", "no: data", "holds", "R"],
        ["Table 2.2", "Ours(360) succeeds in 90% of grasps", "90%", "27%", "no: data", "contradicted", "Q"],
    ], columns=columns)
    shown = collapse_scales(frame)
    assert list(shown.claim) == ["EDSR > Bicubic at x2 / x4", "EMBSR > EDSR at x4", "Ours(360) succeeds in 90% of grasps"]
    first = shown.iloc[0]
    assert first.ours == "x2: +2.0 dB; x4: +1.0 dB" and first.thesis == "-"
    assert first.verdict == "x2: not testable at this budget; x4: holds"
    assert first.rule == "R; EDSR x2 not converged"
    # a verdict still flips its row: the joined verdict reads the per-scale values
    frame.loc[1, "verdict"] = "contradicted"
    assert collapse_scales(frame).iloc[0].verdict == "x2: not testable at this budget; x4: contradicted"


def test_outputs_beyond_the_thesis_are_one_table_with_links_and_captions() -> None:
    nb = notebook("04_div2k_sr", [])
    entries = [
        {"name": "set5_benchmark", "files": ["set5_benchmark.csv"], "caption": "Mean PSNR on Set5.",
         "verdicts": {"noise rule": NOISE, "EMBSR > Bicubic at x4 (Set5)": "holds: EMBSR - Bicubic: mean d = +2.000 dB, "
                      "SE = 0.300 dB, n = 5 (rule: > 0.05 dB and > 2 SE)"}},
        {"name": "fig_x", "files": ["fig_x.png", "fig_x.pdf"], "caption": "x" * 300},
    ]
    text = "\n".join(beyond_section([(nb, e) for e in entries]))
    assert "| [set5_benchmark](04_div2k_sr/set5_benchmark.csv) (verdicts below) | Mean PSNR on Set5. |" in text
    assert "| [fig_x](04_div2k_sr/fig_x.png) | " in text  # no verdicts: no note
    assert "[fig_x](04_div2k_sr/fig_x.png)" in text and "x" * 300 not in text  # long captions are cut
    assert "EMBSR > Bicubic at x4 (Set5): holds: EMBSR - Bicubic: d = +2.000 dB (SE 0.300, n = 5)" in text
    assert NOISE not in text  # the rule is stated in ## Rules, not with each output
    assert beyond_section([]) == []


def test_a_not_converged_reason_is_shortened_with_its_rule_kept() -> None:
    from graspsr_lib.report.claims import compact_reason

    rule = "converged = validation PSNR (RGB, held-apart images) gains less than 0.05 dB (best after 3/4)"
    text = (f"EDSR: edsr x2 module 0b7c76c4fa02 had not converged (validation PSNR 32.31 dB, +0.057 dB over the "
            f"last quarter; {rule})")
    assert compact_reason(text) == f"EDSR: edsr x2 0b7c76c4 not converged (+0.057 dB in the last quarter, {rule})"
    assert compact_reason("anything else") == "anything else"
    described: set[str] = set()
    first, again = compact_reason(text, described), compact_reason(text, described)
    assert first == compact_reason(text) and described == {"0b7c76c4fa02"}
    assert again == "EDSR: edsr x2 0b7c76c4 not converged (as above)"  # stated in full once per table
    evidence, rest = paired_evidence("DnCNN (aligned) - Registered input (no restoration): mean d = +1.724 dB, "
                                     "SE = 0.244 dB, n = 5 (rule: > 0.05 dB)")
    assert (evidence, rest) == ("+1.724 dB (SE 0.244, n = 5)", "")  # names with brackets are the pair too


def test_many_verdicts_of_one_output_are_counted_and_the_failing_ones_named() -> None:
    verdicts = {f"EMBSR > Bicubic at x{k}": f"holds: d = +{k}.000 dB" for k in (2, 3, 4, 8)}
    assert verdict_bullets(verdicts, "04_div2k_sr/set5_benchmark") == [
        f"  - EMBSR > Bicubic at x{k}: holds: d = +{k}.000 dB" for k in (2, 3, 4, 8)]  # up to 4: one bullet each
    verdicts["EDSR > Bicubic at x2"] = "not testable at this budget: EDSR x2 not converged"
    verdicts["EDSR+ > Bicubic at x2"] = "not testable at this budget: EDSR x2 not converged"
    bullets = verdict_bullets(verdicts, "04_div2k_sr/set5_benchmark")
    assert bullets == ["  - 6 verdicts, each in `04_div2k_sr/set5_benchmark.provenance.json`: holds 4; "
                       "not testable at this budget 2",
                       "  - not testable at this budget: EDSR > Bicubic at x2, EDSR+ > Bicubic at x2"]


def test_an_output_with_its_notebooks_protocol_has_no_protocol_line() -> None:
    nb = notebook("06_robot_trials", [])
    entry = {"name": "t", "kind": "figure", "files": ["t.png"], "caption": "A figure.",
             "protocol": {"trial": "top-1", "seed": 0}}
    same = "\n".join(output_section(nb, entry, {"trial": "top-1", "seed": 0}, comparable=False))
    assert "Protocol" not in same
    changed = "\n".join(output_section(nb, entry, {"trial": "top-1", "seed": 1}, comparable=False))
    assert "- Protocol: as [06_robot_trials](#protocol-06_robot_trials), with: `seed`: 0" in changed
