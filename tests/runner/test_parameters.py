"""Parameters are validated before any kernel starts: types, finiteness and the declared ranges and choices."""
from __future__ import annotations

import re
from pathlib import Path

import papermill
import pytest

from graspsr_lib import paths
from graspsr_lib.runner import cli
from graspsr_lib.runner import notebooks as nbs
from graspsr_lib.runner.profiles import Profile, load_profile, load_profile_file, parse_cli_value, resolve_parameters
from tests.runner.toys import toy_notebooks, toy_profile


@pytest.fixture()
def toy(tmp_path: Path) -> nbs.NotebookSpec:
    [spec] = nbs.discover(toy_notebooks(tmp_path / "notebooks"))
    return spec


@pytest.fixture()
def no_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("a kernel was started")

    monkeypatch.setattr(papermill, "execute_notebook", refuse)


def test_declarations_are_read_from_the_help_comment(toy: nbs.NotebookSpec) -> None:
    params = toy.parameters
    assert params["seed"].help == "seed of the toy" and params["seed"].range_text == ">= 0"
    assert params["fraction"].constraint.bounds == ((">=", 0.0), ("<=", 1.0))
    assert params["mode"].constraint.choices == ("fast", "slow")
    assert params["counts"].constraint.each and params["counts"].constraint.bounds == ((">=", 1.0),)
    assert params["scale"].constraint is None and params["scale"].help == "any finite float"


@pytest.mark.parametrize(("text", "inside", "outside"), [
    ("0, 1", [0, 0.5, 1], [-0.01, 1.01]),
    (">= 1", [1, 10**9], [0, -1]),
    ("> 0, < 1", [0.001, 0.999], [0, 1]),
    ("<= 5", [5, -3], [5.5]),
    ("one of: a, b", ["a", "b"], ["c", "A", ""]),
    ("each >= 1", [[1, 2], []], [[1, 0], 3]),
])
def test_constraint_semantics(text: str, inside: list, outside: list) -> None:
    constraint = nbs.Constraint.parse(text, "test")
    assert all(constraint.violation(v) is None for v in inside), [constraint.violation(v) for v in inside]
    assert all(constraint.violation(v) is not None for v in outside)


@pytest.mark.parametrize("text", ["between 1 and 2", ">= x", "2, 1", "one of:", ">= inf"])
def test_unreadable_declarations_are_refused(text: str) -> None:
    with pytest.raises(nbs.NotebookError, match="test"):
        nbs.Constraint.parse(text, "test")


def test_a_default_outside_its_own_range_is_refused(tmp_path: Path) -> None:
    from tests.runner.toys import write_notebook

    write_notebook(tmp_path / "01_bad.ipynb", "n_rows: int = 0  # rows [>= 1]\n", "pass\n")
    with pytest.raises(nbs.NotebookError, match=r"01_bad.ipynb: parameter 'n_rows' = 0: expected a value in \[>= 1\]"):
        nbs.discover(tmp_path)


@pytest.mark.parametrize(("name", "text", "message"), [
    ("scale", "nan", r"parameter 'scale' = nan: expected a finite number"),
    ("scale", "inf", r"parameter 'scale' = inf: expected a finite number"),
    ("scale", "-inf", r"parameter 'scale' = -inf: expected a finite number"),
    ("fraction", ".nan", r"parameter 'fraction' = nan"),
    ("n_rows", "0", r"parameter 'n_rows' = 0: expected a value in \[>= 1\]"),
    ("seed", "-1", r"parameter 'seed' = -1: expected a value in \[>= 0\]"),
    ("fraction", "1.5", r"parameter 'fraction' = 1.5: expected a value in \[0, 1\]"),
    ("mode", "medium", r"parameter 'mode' = 'medium': expected one of \['fast', 'slow'\]"),
    ("counts", "[3, 0]", r"parameter 'counts' = \[3, 0\]: element 1 \(0\)"),
    ("counts", "[1, .inf]", r"parameter 'counts' = \[1, inf\]: expected a finite number"),
])
def test_cli_values_outside_the_declaration_are_refused(toy: nbs.NotebookSpec, name: str, text: str,
                                                        message: str) -> None:
    value = parse_cli_value(text, toy.parameters[name].type_name)
    with pytest.raises(nbs.NotebookError, match=message) as info:
        resolve_parameters(toy, Profile("p", ""), {name: value})
    assert "notebook 01_toy (-p)" in str(info.value)


def test_profile_yaml_nan_and_inf_are_refused(toy: nbs.NotebookSpec, tmp_path: Path) -> None:
    for text in (".nan", ".inf", "-.inf"):
        profile = load_profile_file(toy_profile(tmp_path / "p.yaml", f"    scale: {text}\n"))
        with pytest.raises(nbs.NotebookError, match=r"notebook 01_toy \(profile 'p'\): parameter 'scale' = "
                                                    r"-?(nan|inf): expected a finite number"):
            resolve_parameters(toy, profile, {})


def test_refusal_comes_from_the_cli_before_any_kernel(toy: nbs.NotebookSpec, tmp_path: Path, no_kernel,
                                                      capsys) -> None:
    profile = toy_profile(tmp_path / "toyp.yaml")
    common = ["--notebooks-dir", str(toy.path.parent), "--profile-file", str(profile), "--no-reference",
              "--results-dir", str(tmp_path / "results")]
    for name, text, expected in (("scale", "nan", "expected a finite number"),
                                 ("n_rows", "0", "expected a value in [>= 1]"),
                                 ("seed", "-1", "expected a value in [>= 0]"),
                                 ("mode", "turbo", "expected one of ['fast', 'slow']")):
        assert cli.main(["run", "01_toy", *common, "-p", name, text]) == 2
        err = capsys.readouterr().err
        assert err.startswith("graspsr: error: notebook 01_toy (-p): ") and f"parameter '{name}'" in err
        assert expected in err and "Traceback" not in err
    assert not (tmp_path / "results").exists(), "a refused run created its results folder"


def test_list_shows_declared_ranges(toy: nbs.NotebookSpec, capsys) -> None:
    assert cli.main(["list", "--notebooks-dir", str(toy.path.parent)]) == 0
    out = capsys.readouterr().out
    assert "  n_rows: int = 3  rows of the toy table  [>= 1]" in out
    assert "  mode: str = 'fast'  how to run  [one of: fast, slow]" in out
    assert "  scale: float = 1.5  any finite float\n" in out


# --- the repository's notebooks (read from their jupytext sources, the files the lead edits) ---

SOURCES = sorted(paths.NOTEBOOKS_DIR.glob("[0-9][0-9]_*.py"))
#: Parameter names that must declare a range or choice, whatever their type.
MUST_DECLARE = re.compile(r"(seed|size|epochs|^n_|folds|iterations|repetitions|_px$|width|depth|blocks|batch"
                          r"|patch|tile|overlap|threads|placements|repeats|orderings|heaps|objects|fraction|lr"
                          r"|learning_rate|rendered_dataset|variant|budget)")


def _source_spec(path: Path) -> nbs.NotebookSpec:
    return nbs.NotebookSpec(path.stem, path, nbs.parse_parameters_source(nbs.py_parameters_source(path), str(path)))


@pytest.mark.parametrize("source", SOURCES, ids=[p.stem for p in SOURCES])
def test_every_numeric_and_sized_parameter_declares_a_range(source: Path) -> None:
    spec = _source_spec(source)
    undeclared = [p.name for p in spec.user_parameters.values() if p.constraint is None and (
        p.type_name in ("int", "float") or MUST_DECLARE.search(p.name)
        or (p.type_name == "list" and all(isinstance(v, (int, float)) for v in p.default)))]
    assert not undeclared, f"{source.name}: declare a range or choice ('# help [>= 1]') for {undeclared}"


def test_the_notebooks_have_declarations_for_the_known_pitfalls() -> None:
    specs = {p.stem: _source_spec(p) for p in SOURCES}
    assert len(specs) == 7  # 01-06 and 07_sr_for_grasping
    for spec in specs.values():
        assert spec.parameters["seed"].constraint.violation(-1) is not None
        if "rendered_dataset" in spec.parameters:
            assert spec.parameters["rendered_dataset"].constraint.choices == ("smoke", "default", "paper")
    detection = specs["03_cornell_grasp_detection"].parameters
    assert detection["epochs"].constraint.violation(0) is not None
    assert detection["val_fraction"].constraint.violation(1.0) is not None
    assert specs["04_div2k_sr"].parameters["patch"].constraint.violation(0) is not None


@pytest.mark.parametrize("name", ["smoke", "default", "paper"])
def test_repository_profiles_satisfy_the_declarations(name: str) -> None:
    profile = load_profile(name)
    for source in SOURCES:
        resolve_parameters(_source_spec(source), profile, {})


def test_a_tri_state_bf16_parameter_takes_yaml_bools_as_words(tmp_path: Path) -> None:
    from tests.runner.toys import write_notebook

    write_notebook(tmp_path / "01_tri.ipynb", 'bf16: str = "auto"  # precision [one of: auto, true, false]\n'
                   'mode: str = "fast"  # how [one of: fast, slow]\n', "pass\n")
    [spec] = nbs.discover(tmp_path)
    for given, expected in ((True, "true"), (False, "false"), ("auto", "auto"),
                            (parse_cli_value("true", "str"), "true")):
        assert resolve_parameters(spec, Profile("p", "", {"01_tri": {"bf16": given}}), {})["bf16"] == expected
    with pytest.raises(nbs.NotebookError, match=r"parameter 'bf16' = 'yes': expected one of \['auto', 'true', 'false'\]"):
        resolve_parameters(spec, Profile("p", ""), {"bf16": "yes"})
    # a choice parameter without the words true/false still refuses a bool
    with pytest.raises(nbs.NotebookError, match=r"parameter 'mode' expects str, got True"):
        resolve_parameters(spec, Profile("p", ""), {"mode": True})


@pytest.mark.parametrize("name", ["smoke", "default", "paper"])
def test_repository_profiles_leave_the_grasp_precision_to_the_cpu_or_fix_it(name: str) -> None:
    from graspsr_lib.grasp.detector_setup import SETUP_PARAMETERS

    specs = {p.stem: _source_spec(p) for p in SOURCES}
    detection = specs["03_cornell_grasp_detection"]
    assert detection.parameters["bf16"].constraint.choices == ("auto", "true", "false")
    assert resolve_parameters(detection, load_profile(name), {})["bf16"] in ("auto", "true", "false")
    assert set(SETUP_PARAMETERS) <= set(detection.user_parameters)
    # 06 takes 03's detectors by cache key: it declares no copy of 03's training parameters
    copies = set(SETUP_PARAMETERS) & set(specs["06_robot_trials"].user_parameters) - {"seed"}
    assert not copies, f"06_robot_trials declares copies of 03's training parameters: {sorted(copies)}"


def test_papermill_false_alarms_are_dropped_inside_the_runner_only(caplog: pytest.LogCaptureFixture) -> None:
    """papermill skips parameter lines with two ``=`` (our ``[>= 0]`` notes) and then warns that the
    parameters it injects are unknown; the runner drops those warnings and nothing else."""
    import logging

    import nbformat
    import papermill.inspection

    from graspsr_lib.runner.execute import quiet_papermill_inference

    cell = nbformat.v4.new_code_cell('seed: int = 0  # seed [>= 0]\nname: str = "a"  # a name',
                                     metadata={"tags": ["parameters"]})
    nb = nbformat.v4.new_notebook(cells=[cell], metadata={"kernelspec": {"name": "python3", "language": "python",
                                                                   "display_name": "Python 3"}})
    logger = logging.getLogger("papermill")
    with caplog.at_level(logging.WARNING):
        found = {p.name for p in papermill.inspection._infer_parameters(nb)}
        logger.warning("Passed unknown parameter: seed")
    assert found == {"name"}  # papermill itself cannot read the annotated line
    assert "Unable to parse line 1" in caplog.text and "Passed unknown parameter: seed" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING), quiet_papermill_inference():
        papermill.inspection._infer_parameters(nb)
        logger.warning("Passed unknown parameter: seed")
        logger.warning("Kernel died")
    assert caplog.text.count("WARNING") == 1 and "Kernel died" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        logger.warning("Passed unknown parameter: x")
    assert "Passed unknown parameter: x" in caplog.text  # the filter is gone after the block
