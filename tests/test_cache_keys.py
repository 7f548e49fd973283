"""Cache keys follow the code: on a temporary copy of ``graspsr_lib``, editing a docstring of
``grasp/loss.py`` changes no key; changing one expression in it changes every detector and MultiGrasp key
and no SR-module or rendered-dataset key.

Each key is computed in a fresh subprocess that imports the copy (``PYTHONPATH`` = the copy), through the
same functions the caches call: ``grasp.training.run_key``, ``grasp.multigrasp.multigrasp_key``,
``sr.training.module_key`` and ``robot.rendered_dataset.dataset_key``.
"""
from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import graspsr_lib
from tests.grasp.test_training import write_tiny_cornell

LIBRARY = Path(graspsr_lib.__file__).resolve().parent

KEYS_SCRIPT = r'''
import json, sys
from pathlib import Path

import graspsr_lib
copy = Path(sys.argv[2]).resolve()
assert Path(graspsr_lib.__file__).resolve().parent == copy, (graspsr_lib.__file__, copy)

from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.multigrasp import MultiGraspConfig, multigrasp_key
from graspsr_lib.grasp.training import DetectorSpec, TrainConfig, run_key
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, dataset_key
from graspsr_lib.sr.training import TrainConfig as SRConfig
from graspsr_lib.sr.training import module_key

dataset = CornellDataset.from_root(Path(sys.argv[1]))
train, val = [0, 1, 2, 3], [4, 5]
sr = SRConfig(network="edsr_baseline", iterations=4, checkpoint_every=2, batch_size=2, patch=48)
sr_parent = module_key(sr, "pairs-sha256").digest
keys = {
    "detector/darknet19-224-rgb": run_key(DetectorSpec("darknet19", 224, width_mult=0.125), TrainConfig(epochs=1),
                                          dataset, train, val),
    "detector/alexnet-360-rgd": run_key(DetectorSpec("alexnet", 360, channels="rgd", width_mult=0.125),
                                        TrainConfig(epochs=2, seed=4), dataset, train, val),
    "multigrasp/a": multigrasp_key(dataset, train, MultiGraspConfig(epochs=1, width_mult=0.1, head_channels=8)),
    "multigrasp/b": multigrasp_key(dataset, [0, 1, 2, 3, 4, 5], MultiGraspConfig(epochs=2, seed=3)),
    "sr/module": module_key(sr, "pairs-sha256"),
    "sr/fine-tuned": module_key(sr, "other-pairs-sha256", parent=sr_parent),
    "rendered/smoke": dataset_key(RenderedDatasetParams.smoke()),
    "rendered/small": dataset_key(RenderedDatasetParams(n_objects=2, images_per_object=1.0, n_clutter_images=0)),
}
print(json.dumps({name: key.digest for name, key in keys.items()}))
'''


def _keys(copy: Path, cornell: Path, scratch: Path) -> dict[str, str]:
    """The digests computed by the library at ``copy`` in a fresh interpreter."""
    script = scratch / "keys.py"
    script.write_text(KEYS_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(copy.parent), "GRASPSR_CACHE_DIR": str(scratch / "cache"),
           "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run([sys.executable, str(script), str(cornell), str(copy)], cwd=scratch, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _edit_docstrings(source: str) -> str:
    """``source`` with its module docstring and its first function's docstring reworded."""
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    function = next(node for node in ast.walk(tree) if isinstance(node, ast.FunctionDef) and ast.get_docstring(node))
    targets = [tree.body[0].value, function.body[0].value]
    assert ast.get_docstring(tree), "grasp/loss.py has no module docstring to edit"
    for node in sorted(targets, key=lambda n: (n.lineno, n.col_offset), reverse=True):
        line = lines[node.lineno - 1]
        quote = node.col_offset + 3  # after the opening triple quote
        lines[node.lineno - 1] = line[:quote] + "Reworded for the test. " + line[quote:]
    return "".join(lines)


def _edit_expression(source: str) -> tuple[str, str]:
    """``source`` with the first numeric constant inside a function body changed; and what was changed."""
    tree = ast.parse(source)
    for function in (n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)):
        for statement in function.body:
            for node in ast.walk(statement):
                numeric = isinstance(node, ast.Constant) and type(node.value) in (int, float)
                if numeric and node.lineno == node.end_lineno:
                    lines = source.splitlines(keepends=True)
                    line = lines[node.lineno - 1]
                    old = line[node.col_offset:node.end_col_offset]
                    lines[node.lineno - 1] = line[:node.col_offset] + f"({old} + 1)" + line[node.end_col_offset:]
                    return "".join(lines), f"{function.name}: {old} -> ({old} + 1) on line {node.lineno}"
    raise AssertionError("grasp/loss.py: no numeric constant in a function body to change")


@pytest.fixture(scope="module")
def cornell(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_cornell(tmp_path_factory.mktemp("cornell") / "cornell")


def test_keys_follow_the_code_of_grasp_loss(tmp_path: Path, cornell: Path) -> None:
    copy = tmp_path / "lib" / "graspsr_lib"
    shutil.copytree(LIBRARY, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    loss = copy / "grasp" / "loss.py"
    original = loss.read_text()
    before = _keys(copy, cornell, tmp_path)
    assert len(set(before.values())) == len(before), "distinct artefacts must have distinct keys"

    reworded = _edit_docstrings(original)
    assert reworded != original and ast.dump(ast.parse(reworded)) != ast.dump(ast.parse(original))
    loss.write_text(reworded + "\n# a comment the fingerprint ignores\n")
    assert _keys(copy, cornell, tmp_path) == before, "a docstring or comment edit changed a key"

    changed, what = _edit_expression(original)
    loss.write_text(changed)
    after = _keys(copy, cornell, tmp_path)
    grasp_keys = [name for name in before if name.startswith(("detector/", "multigrasp/"))]
    other_keys = [name for name in before if name.startswith(("sr/", "rendered/"))]
    assert len(grasp_keys) == 4 and len(other_keys) == 4
    assert [n for n in grasp_keys if after[n] == before[n]] == [], f"keys unchanged by {what}"
    assert [n for n in other_keys if after[n] != before[n]] == [], f"keys changed by {what}, which they do not use"
