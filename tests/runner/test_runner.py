"""The runner: discovery, parameter validation before any kernel, atomic publication, failure reports."""
from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from graspsr_lib import paths
from graspsr_lib.runner import cli, execute
from graspsr_lib.runner import notebooks as nbs
from graspsr_lib.runner.profiles import Profile, load_profile, parse_cli_value, resolve_parameters

RUNNER_CELL = '''profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder (set by the runner)
data_dir: str = ""  # real datasets (set by the runner)
reference_dir: str = ""  # reference subsets (set by the runner)
dry_run: bool = False  # dry run (set by the runner)
'''


def _write_notebook(path: Path, body: str, extra_params: str = "n_rows: int = 3  # rows of the toy table\n"
                    "scale: float = 1.5  # a float\nlabel: str = \"x\"  # a string\n") -> Path:
    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell(RUNNER_CELL + extra_params)
    params.metadata["tags"] = ["parameters"]
    nb.cells = [nbformat.v4.new_markdown_cell("# toy"), params, nbformat.v4.new_code_cell(body)]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)
    return path


TABLE_BODY = '''import pandas as pd
from graspsr_lib.report.run import open_run
run = open_run("01_toy", output_dir, profile)
run.set_seed(7)
run.record_source("toy", role="source", kind="embedded", root=None)
run.write_table(pd.DataFrame({"i": list(range(n_rows)), "v": [scale * i for i in range(n_rows)]}),
                "toy_table", caption="A toy table", thesis_ref="Table 2.1", protocol={"rule": label})
if label == "boom":
    raise RuntimeError("deliberate failure " + label)
run.finish()
'''


@pytest.fixture()
def toy_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "notebooks"
    folder.mkdir()
    _write_notebook(folder / "01_toy.ipynb", TABLE_BODY)
    return folder


def test_discover_reads_typed_parameters(toy_dir: Path) -> None:
    [spec] = nbs.discover(toy_dir)
    assert spec.name == "01_toy"
    assert set(spec.user_parameters) == {"n_rows", "scale", "label"}
    n_rows = spec.parameters["n_rows"]
    assert (n_rows.type_name, n_rows.default, n_rows.help) == ("int", 3, "rows of the toy table")


def test_notebook_without_runner_parameters_is_refused(tmp_path: Path) -> None:
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("seed: int = 0  # seed\n")
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, tmp_path / "01_bad.ipynb")
    with pytest.raises(nbs.NotebookError, match="must declare"):
        nbs.discover(tmp_path)


@pytest.mark.parametrize(("values", "message"), [
    ({"n_rwos": 2}, "unknown parameter 'n_rwos'"),
    ({"n_rows": "two"}, "parameter 'n_rows' expects int"),
    ({"n_rows": True}, "parameter 'n_rows' expects int"),
    ({"label": 3}, "parameter 'label' expects str"),
    ({"output_dir": "/tmp"}, "set by the runner"),
])
def test_bad_parameters_name_notebook_and_parameter(toy_dir: Path, values: dict, message: str) -> None:
    [spec] = nbs.discover(toy_dir)
    with pytest.raises(nbs.NotebookError, match=message) as info:
        resolve_parameters(spec, Profile("p", ""), values)
    assert "01_toy" in str(info.value)


def test_profile_values_then_overrides(toy_dir: Path) -> None:
    [spec] = nbs.discover(toy_dir)
    profile = Profile("p", "", {"01_toy": {"n_rows": 5, "scale": 2}})
    resolved = resolve_parameters(spec, profile, {"label": "y"})
    assert resolved == {"n_rows": 5, "scale": 2.0, "label": "y"}
    assert isinstance(resolved["scale"], float)


def test_cli_values_are_typed_by_declaration() -> None:
    assert parse_cli_value("3", "int") == 3
    assert parse_cli_value("0.5", "float") == 0.5
    assert parse_cli_value("1e-3", "float") == 1e-3
    assert parse_cli_value("01", "str") == "01"
    assert parse_cli_value("[1, 2]", "list") == [1, 2]
    assert parse_cli_value("true", "bool") is True


def test_misspelled_parameter_fails_before_any_kernel(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    def no_kernel(*args, **kwargs):
        raise AssertionError("a kernel was started")

    import papermill

    monkeypatch.setattr(papermill, "execute_notebook", no_kernel)
    first = nbs.discover()[0]
    code = cli.main(["run", first.name, "--profile", "smoke", "-p", "sedd", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown parameter 'sedd'" in err and first.name in err
    name = next(p for p in first.user_parameters.values() if p.type_name == "int").name
    code = cli.main(["run", first.name, "--profile", "smoke", "-p", name, "many"])
    err = capsys.readouterr().err
    assert code == 2 and f"parameter '{name}' expects int" in err


def test_malformed_profile_yaml_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "broken.yaml").write_text("notebooks: [unclosed\n")
    with pytest.raises(nbs.NotebookError, match="broken.yaml: not valid YAML"):
        load_profile("broken", tmp_path)
    (tmp_path / "typo.yaml").write_text("notebook: {}\n")
    with pytest.raises(nbs.NotebookError, match="unknown keys \\['notebook'\\]"):
        load_profile("typo", tmp_path)


def test_repository_profiles_are_valid() -> None:
    specs = nbs.discover()
    for name in ("smoke", "default", "paper"):
        profile = load_profile(name)
        for spec in specs:
            resolve_parameters(spec, profile, {})


def test_list_shows_every_parameter(capsys) -> None:
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for spec in nbs.discover():
        assert spec.name in out
        for param in spec.user_parameters.values():
            assert f"{param.name}: {param.type_name} = {param.default!r}" in out


def test_success_publishes_and_failure_keeps_previous_results(toy_dir: Path, tmp_path: Path) -> None:
    [spec] = nbs.discover(toy_dir)
    profile = Profile("toyprofile", "")
    roles = execute.DataRoles(tmp_path, "test", None, "test")
    results = tmp_path / "results"
    ok = execute.run_notebook(spec, profile, {"n_rows": 4, "scale": 1.5, "label": "x"}, roles,
                              results_root=results, progress_bar=False)
    assert ok.status == "ok", ok.error
    out = results / "toyprofile" / "01_toy"
    csv_before = (out / "toy_table.csv").read_text()
    assert csv_before.count("\n") == 5
    prov = json.loads((out / "toy_table.provenance.json").read_text())
    assert prov["parameters"]["n_rows"] == 4 and prov["seeds"] == {"seed": 7}
    assert prov["protocol"] == {"rule": "x"} and prov["git"].keys() == {"commit", "dirty"}
    assert {"torch", "numpy", "pandas"} <= set(prov["packages"])
    assert (results / "toyprofile" / "notebooks" / "01_toy.ipynb").is_file()
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "ok"
    for moment in ("start", "end"):  # what else ran beside it, for reading the wall time
        load = run["load_average"][moment]
        assert len(load) == 3 and all(isinstance(v, float) and v >= 0 for v in load), load

    again = execute.run_notebook(spec, profile, {"n_rows": 4, "scale": 1.5, "label": "x"}, roles,
                                 results_root=results, progress_bar=False)
    assert (out / "toy_table.csv").read_text() == csv_before, "rerun with same parameters changed the table"
    assert again.status == "ok"

    failed = execute.run_notebook(spec, profile, {"n_rows": 9, "scale": 1.5, "label": "boom"}, roles,
                                  results_root=results, progress_bar=False)
    assert failed.status == "failed"
    assert "RuntimeError" in failed.error and "deliberate failure boom" in failed.error
    assert failed.error.startswith("cell ")
    assert failed.failed_copy == results / "toyprofile" / "failed" / "01_toy.ipynb"
    assert failed.failed_copy.is_file()
    assert (out / "toy_table.csv").read_text() == csv_before, "a failed run replaced published results"
    assert not any((results / "toyprofile" / ".staging").iterdir())


def test_data_roles_resolution(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(paths.DATA_DIR_ENV, raising=False)
    monkeypatch.delenv(paths.REFERENCE_DIR_ENV, raising=False)
    with pytest.raises(FileNotFoundError, match="holds none of the expected dataset folders"):
        execute.DataRoles.resolve(str(tmp_path), None, no_reference=True)
    (tmp_path / "DIV2K").mkdir()
    roles = execute.DataRoles.resolve(str(tmp_path), None, no_reference=True)
    assert roles.data_dir == tmp_path.resolve() and roles.reference_dir is None
    with pytest.raises(FileNotFoundError, match="data-dir .* does not exist"):
        execute.DataRoles.resolve(str(tmp_path / "nope"), None, no_reference=False)
    with pytest.raises(FileNotFoundError, match="reference-dir .* does not exist"):
        execute.DataRoles.resolve(None, str(tmp_path / "nope"), no_reference=False)
    monkeypatch.setenv(paths.REFERENCE_DIR_ENV, str(tmp_path))
    assert execute.DataRoles.resolve(None, None, False).reference_dir_origin == f"${paths.REFERENCE_DIR_ENV}"


def test_kernel_environment_names_the_run_folders_and_is_restored(tmp_path, monkeypatch):
    from graspsr_lib import paths
    from graspsr_lib.runner.execute import DataRoles, _kernel_environment

    monkeypatch.setenv(paths.REFERENCE_DIR_ENV, "/somewhere/else")
    monkeypatch.delenv(paths.DATA_DIR_ENV, raising=False)
    roles = DataRoles(tmp_path / "data", "--data-dir", None, "--no-reference")
    with _kernel_environment(roles):
        import os

        assert os.environ[paths.DATA_DIR_ENV] == str(tmp_path / "data")
        assert paths.REFERENCE_DIR_ENV not in os.environ
        assert paths.display_path(tmp_path / "data" / "cornell" / "a.png") == "data-dir:cornell/a.png"
    import os

    assert paths.DATA_DIR_ENV not in os.environ
    assert os.environ[paths.REFERENCE_DIR_ENV] == "/somewhere/else"
