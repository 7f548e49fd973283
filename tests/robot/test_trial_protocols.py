"""The declared protocols and the tables comparing them: the ordering and the floor verdict are computed."""
from __future__ import annotations

import pandas as pd
import pytest

from graspsr_lib.robot import trial_protocols as tp
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.detector_view import TRAINING_MM_PER_PX

THESIS_22 = pd.DataFrame({"object": ["candy", "Average"], "method": ["Ours(360)", "Ours(360)"],
                          "success_pct": [100.0, 90.0]})


def _trials(rates: dict[str, int], n: int = 10) -> pd.DataFrame:
    rows = [{"method": m, "object": "candy", "success": i < k, "failure": "" if i < k else "missed",
             "input_arm_px": 0, "grasp_on_arm": False, "seconds": 1.0} for m, k in rates.items() for i in range(n)]
    return pd.DataFrame(rows)


def test_primary_protocol_first_and_at_most_one_variant():
    protocols = tp.declared_protocols("matched_scale")
    assert [p.name for p in protocols] == ["primary", "matched_scale"] and protocols[0].primary
    assert protocols[0].view.mm_per_px is None and protocols[1].view.mm_per_px == pytest.approx(TRAINING_MM_PER_PX)
    assert [p.name for p in tp.declared_protocols("none")] == ["primary"]
    with pytest.raises(ValueError, match="variant"):
        tp.declared_protocols("top_reachable")
    assert list(tp.protocol_table(protocols)["protocol"]) == ["primary", "matched_scale"]


def test_ordering_is_computed_from_the_rates_and_intervals():
    holds = {"Lenz (ours)": 1, "MultiGrasp (ours)": 2, "Ours(224)": 6, "Ours(360)": 9}
    fails = {"Lenz (ours)": 5, "MultiGrasp (ours)": 2, "Ours(224)": 4, "Ours(360)": 9}
    tables = {name: tp.table_with_thesis(tr.success_table(_trials(rates)), THESIS_22, {"Ours(360)": "Ours(360)"})
              for name, rates in (("a", holds), ("b", fails))}
    summary = tp.protocol_summary(tables)
    first = summary[summary["protocol"] == "a"]
    assert first["ordering_holds"].all() and not first["ordering_beyond_intervals"].any()
    assert not summary[summary["protocol"] == "b"]["ordering_holds"].any()
    sentence = tp.ordering_sentence(summary)
    assert "a: the thesis's ordering" in sentence and "b: the thesis's ordering" in sentence and "does not hold" in sentence
    assert first.set_index("method").loc["Ours(360)", "thesis_success_pct"] == 90.0


@pytest.mark.parametrize("floor_successes, forgiving", [(2, False), (3, True)])
def test_floor_verdict_uses_the_limit(floor_successes, forgiving):
    table = tr.success_table(_trials({"random on mask": floor_successes, "oracle": 10}))
    frame = tp.physics_frame(table, "random on mask", "oracle", THESIS_22, limit_pct=20.0)
    assert bool(frame["too_forgiving"].iloc[0]) is forgiving
    assert frame["verdict"].iloc[0].startswith("too forgiving" if forgiving else "not too forgiving")


def test_an_arm_pixel_in_an_input_stops_the_run():
    trials = tp.label_trials({"primary": _trials({"m": 1})})
    tp.check_no_arm_in_inputs(trials)
    trials.loc[0, "input_arm_px"] = 3
    with pytest.raises(RuntimeError, match="showed the arm"):
        tp.check_no_arm_in_inputs(trials)
    assert tp.arm_audit(trials)["input_arm_px"].iloc[0] == 3
