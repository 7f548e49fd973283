"""The CLI starts fast (no heavy imports), its messages are one clear line, and the moved parsers still work."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graspsr_lib import paths
from graspsr_lib.runner import cli, commands
from tests.runner.toys import toy_notebooks, toy_profile

HEAVY = ("torch", "torchvision", "papermill", "scipy", "jupyter_client", "nbformat", "matplotlib", "pandas",
         "cv2", "mistune", "nbclient")


def _imported_by(code: str) -> set[str]:
    probe = f"import sys, json\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", probe], cwd=paths.REPO_ROOT, capture_output=True, text=True,
                          check=True)
    return set(json.loads(done.stdout.splitlines()[-1]))


def test_importing_the_cli_imports_no_heavy_module() -> None:
    loaded = _imported_by("import graspsr_lib.runner.cli")
    assert not {m for m in loaded if m.split(".")[0] in HEAVY}


def test_help_and_list_import_no_heavy_module() -> None:
    code = ("from graspsr_lib.runner import cli\nimport contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    cli.main(['list'])\n"
            "    try:\n        cli.main(['--help'])\n    except SystemExit:\n        pass\n")
    loaded = _imported_by(code)
    assert not {m for m in loaded if m.split(".")[0] in HEAVY}


def _help(*args: str) -> str:
    done = subprocess.run([sys.executable, "-m", "graspsr_lib", *args, "--help"], cwd=paths.REPO_ROOT,
                          capture_output=True, text=True, check=True)
    return " ".join(done.stdout.split())


def test_detect_help_says_it_searches_the_centred_window() -> None:
    assert "only the centred 360x360 window of a larger image is searched" in _help("detect")
    assert "cache" in _help() and "ls" in _help("cache")


@pytest.mark.parametrize("argv", [["upscale", "x.png", "--scale", "2", "--tile", "0"],
                                  ["upscale", "x.png", "--scale", "2", "--overlap", "-1"],
                                  ["upscale", "x.png", "--scale", "3"],
                                  ["detect", "x.png", "--top-k", "0"]])
def test_moved_parsers_refuse_bad_values(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as info:
        cli.build_parser().parse_args(argv)
    assert info.value.code == 2 and "graspsr" in capsys.readouterr().err


def test_moved_parsers_keep_the_arguments_run_functions_read() -> None:
    up = cli.build_parser().parse_args(["upscale", "x.png", "--scale", "4", "--tile", "64", "--no-self-ensemble"])
    assert (up.image, up.scale, up.tile, up.overlap, up.no_self_ensemble, up.profile, up.out) == \
        (Path("x.png"), 4, 64, None, True, "default", None)
    det = cli.build_parser().parse_args(["detect", "a.png", "d.tiff", "--top-k", "3"])
    assert (det.rgb, det.depth, det.top_k, det.checkpoint, det.out_dir) == (Path("a.png"), Path("d.tiff"), 3, None, None)
    cal = cli.build_parser().parse_args(["calibrate", "s.csv", "--table-z", "-139"])
    assert (cal.samples, cal.method, cal.table_z, cal.folds, cal.out) == (Path("s.csv"), "lasso_affine", -139.0, 5, None)


def test_the_parsers_constants_equal_the_librarys() -> None:
    from graspsr_lib.grasp import crop, detect
    from graspsr_lib.sr import upscale

    assert commands.CHAIN_SCALES == upscale.CHAIN_SCALES
    assert commands.DEFAULT_CHECKPOINT_NAME == detect.DEFAULT_CHECKPOINT_NAME
    assert commands.DETECT_TRAINING_NOTEBOOK == detect.TRAINING_NOTEBOOK
    assert commands.DETECT_WINDOW_PX == crop.CROP_SIZE_PX
    from graspsr_lib.robot import calibration_map, detector_view

    assert commands.CALIBRATION_METHODS == calibration_map.SERIALISABLE
    assert commands.DETECT_MARGIN_MM == detector_view.DEFAULT_MARGIN_MM
    assert not hasattr(detect, "add_detect_command") and not hasattr(upscale, "add_upscale_command")


def test_user_errors_end_without_a_traceback(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    toy = ["--notebooks-dir", str(toy_notebooks(tmp_path / "notebooks")), "--no-reference",
           "--profile-file", str(toy_profile(tmp_path / "toyp.yaml"))]
    results = ["--results-dir", str(tmp_path / "results")]
    cases = [(["run", "01", "--profile", "/abs/x", *results], "--profile-file"),
             (["run", "01", *toy, *results, "-p", "seed", "-1"], "parameter 'seed' = -1"),
             (["run", "01", *toy, *results, "-p", "scale", "nan"], "parameter 'scale' = nan"),
             (["report", "--profile", "nosuch", *results], "no results folder"),
             (["run", "01", *toy, "--results-dir", str(blocker)], "is a file"),
             (["cache", "ls"], "is a file, not a folder")]
    for argv, expected in cases:
        env = {**__import__("os").environ, paths.CACHE_DIR_ENV: str(blocker)}
        done = subprocess.run([sys.executable, "-m", "graspsr_lib", *argv], cwd=paths.REPO_ROOT,
                              capture_output=True, text=True, env=env)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stderr.startswith("graspsr: error: ") and expected in done.stderr, (argv, done.stderr)
        assert "Traceback" not in done.stderr and "[Errno" not in done.stderr, (argv, done.stderr)
    assert not (tmp_path / "results").exists(), "a refused command created a results folder"
