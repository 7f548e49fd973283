"""``--backend`` of detect and upscale and the ``export`` subcommand: parsed without heavy imports, the
choices equal to the library's, the default from ``$GRASPSR_BACKEND``, a bad value refused."""
from __future__ import annotations

import subprocess
import sys

import pytest

from graspsr_lib.runner import cli, commands


def test_backend_choices_equal_the_library_s() -> None:
    from graspsr_lib.common.onnx_runtime import BACKEND_CHOICES

    assert commands.BACKEND_CHOICES == BACKEND_CHOICES


def test_backend_default_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(commands.BACKEND_ENV, raising=False)
    assert cli.build_parser().parse_args(["detect", "a.png"]).backend == "auto"
    monkeypatch.setenv(commands.BACKEND_ENV, "openvino")
    assert cli.build_parser().parse_args(["upscale", "a.png", "--scale", "2"]).backend == "openvino"
    assert cli.build_parser().parse_args(["detect", "a.png", "--backend", "torch"]).backend == "torch"
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["detect", "a.png", "--backend", "tensorrt"])


def test_export_parses_and_the_cli_still_starts_without_torch() -> None:
    args = cli.build_parser().parse_args(["export", "detector", "--out-dir", "x", "--int8", "--calibration-dir",
                                          "train", "--allow-slow-int8"])
    assert (args.what, args.int8, args.allow_slow_int8) == ("detector", True, True)
    assert cli.build_parser().parse_args(["export", "sr", "--out-dir", "x", "--scale", "8"]).scale == 8
    code = ("import sys; from graspsr_lib.runner import cli; cli.build_parser().parse_args(['export', 'sr', "
            "'--out-dir', 'x']); print(sorted(m for m in ('torch', 'onnxruntime', 'openvino', 'onnx') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
