"""Code fingerprints: docstrings and comments never count, code always does, imports are followed."""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from graspsr_lib.common import fingerprint
from graspsr_lib.common.fingerprint import code_fingerprint, import_closure

REPO_LIB = Path(fingerprint.__file__).resolve().parent.parent


def test_closure_follows_imports_and_parents():
    closure = import_closure(["graspsr_lib.grasp.training"])
    for module in ("graspsr_lib", "graspsr_lib.grasp", "graspsr_lib.grasp.loss", "graspsr_lib.grasp.encoding",
                   "graspsr_lib.grasp.augment", "graspsr_lib.grasp.detector"):
        assert module in closure
    assert not any(m.startswith("graspsr_lib.sr") for m in closure)


def test_closure_keeps_chapters_apart():
    assert "graspsr_lib.grasp.loss" not in import_closure(["graspsr_lib.sr.training"])
    assert "graspsr_lib.grasp.loss" not in import_closure(["graspsr_lib.robot.rendered_dataset"])
    assert "graspsr_lib.grasp.loss" in import_closure(["graspsr_lib.grasp.multigrasp"])


def test_unknown_module_is_refused():
    with pytest.raises(ModuleNotFoundError, match="not a module of graspsr_lib"):
        code_fingerprint(["graspsr_lib.no_such_module"])


def _fingerprint_in_copy(lib: Path, entry: str) -> dict[str, str]:
    code = ("import json, sys; from graspsr_lib.common.fingerprint import code_fingerprint; "
            f"print(json.dumps(code_fingerprint([{entry!r}])))")
    done = subprocess.run([sys.executable, "-c", code], cwd=lib.parent, capture_output=True, text=True,
                          env={"PYTHONPATH": str(lib.parent), "PATH": "/usr/bin:/bin"}, check=True)
    import json

    return json.loads(done.stdout)


def test_docstrings_and_comments_do_not_count_but_code_does(tmp_path):
    lib = tmp_path / "graspsr_lib"
    shutil.copytree(REPO_LIB, lib, ignore=shutil.ignore_patterns("__pycache__", "assets", "thesis"))
    target = lib / "grasp" / "rectangles.py"
    entry = "graspsr_lib.grasp.rectangles"
    before = _fingerprint_in_copy(lib, entry)
    source = target.read_text()
    # A docstring edit, a new comment and blank lines: no change.
    edited = source.replace('"""', '"""Edited docstring. ', 1) + "\n\n# a trailing comment\n"
    target.write_text(edited)
    assert _fingerprint_in_copy(lib, entry) == before
    # One changed expression: the module's hash changes, the others do not.
    target.write_text(edited + textwrap.dedent("""
        _FINGERPRINT_PROBE = 1 + 1
    """))
    after = _fingerprint_in_copy(lib, entry)
    assert after[entry] != before[entry]
    assert {k: v for k, v in after.items() if k != entry} == {k: v for k, v in before.items() if k != entry}


def test_function_local_imports_count(tmp_path):
    lib = tmp_path / "graspsr_lib"
    (lib / "sub").mkdir(parents=True)
    (lib / "__init__.py").write_text("")
    (lib / "sub" / "__init__.py").write_text("")
    (lib / "sub" / "a.py").write_text("def f():\n    from graspsr_lib.sub import b\n    return b.g()\n")
    (lib / "sub" / "b.py").write_text("def g():\n    return 1\n")
    (lib / "common").mkdir()
    shutil.copy(REPO_LIB / "common" / "fingerprint.py", lib / "common" / "fingerprint.py")
    (lib / "common" / "__init__.py").write_text("")
    closure = _fingerprint_in_copy(lib, "graspsr_lib.sub.a")
    assert set(closure) == {"graspsr_lib", "graspsr_lib.sub", "graspsr_lib.sub.a", "graspsr_lib.sub.b"}
