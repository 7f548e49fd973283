"""Notebook discovery and the parameters each notebook declares (its ``parameters`` cell).

The parameters cell holds annotated literal assignments, one per line, each with a help comment that
may end in a **declared range or choice** in square brackets::

    seed: int = 0  # seed of the choice of images [>= 0]
    fraction: float = 0.5  # share of the images kept [0, 1]
    n_epochs: int = 4  # epochs per fold [>= 1]
    rendered_dataset: str = "default"  # size of the rendered dataset [one of: smoke, default, paper]
    counts: list = [10, 20]  # sample counts [each >= 1]

Declaration syntax (inside the final ``[...]`` of the comment):

* ``LO, HI``: a closed interval (``LO <= value <= HI``);
* comparisons joined by commas: ``>= 1``, ``> 0``, ``<= 100``, ``< 1`` (all must hold);
* ``one of: a, b, c``: the value (as text) must be one of the listed words;
* ``each ...``: any of the above, applied to every element of a ``list`` parameter.

Every ``float`` (also inside lists) must be finite, declared or not. The cell is read from the
``.ipynb`` JSON (or a jupytext ``.py`` source) with :mod:`ast`, without papermill or nbformat, so
``graspsr list`` and the validation start fast.
"""
from __future__ import annotations

import ast
import io
import json
import math
import re
import tokenize
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from graspsr_lib import paths

#: Parameters the runner sets in every notebook; profiles and ``-p`` may not set them.
RUNNER_PARAMETERS: tuple[str, ...] = ("profile", "output_dir", "data_dir", "reference_dir", "dry_run")
#: Annotation names accepted in a parameters cell, and the Python types they stand for.
PARAMETER_TYPES: dict[str, type] = {"int": int, "float": float, "str": str, "bool": bool,
                                    "list": list, "dict": dict}
NOTEBOOK_PATTERN = re.compile(r"^(\d\d)_[a-z0-9_]+$")
PARAMETERS_TAG = "parameters"
#: The jupytext (percent or light format) line that opens the parameters cell of a ``.py`` source.
_PY_PARAMETERS_MARKER = re.compile(r"^# (%%|\+) .*tags=\[[^\]]*[\"']parameters[\"']")
_PY_CELL_MARKER = re.compile(r"^# (%%|\+|-)(\s|$)")
_DECLARATION = re.compile(r"\[([^\[\]]*)\]\s*$")
_COMPARISON = re.compile(r"^(>=|<=|>|<)\s*(\S+)$")
_OPERATORS = {">=": float.__ge__, "<=": float.__le__, ">": float.__gt__, "<": float.__lt__}


class NotebookError(ValueError):
    """A notebook, profile or parameter problem found before any kernel starts."""


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise NotebookError(f"{where}: {text!r} in a range declaration is not a number") from None
    if not math.isfinite(value):
        raise NotebookError(f"{where}: range bound {text!r} must be finite")
    return value


@dataclass(frozen=True)
class Constraint:
    """A declared range (comparisons on a number) or choice (allowed words) of one parameter.

    ``bounds`` are ``(operator, bound)`` pairs, all of which must hold; ``choices`` are the allowed
    values as text; ``each`` applies the check to every element of a list.
    """

    text: str
    bounds: tuple[tuple[str, float], ...] = ()
    choices: tuple[str, ...] = ()
    each: bool = False

    @classmethod
    def parse(cls, text: str, where: str) -> "Constraint":
        """Read a declaration (the text inside ``[...]``, see the module docstring)."""
        body = text.strip()
        each = body.startswith("each ")
        if each:
            body = body[len("each "):].strip()
        if body.startswith("one of:"):
            choices = tuple(c.strip() for c in body[len("one of:"):].split(",") if c.strip())
            if not choices:
                raise NotebookError(f"{where}: [{text}] lists no choices")
            return cls(text.strip(), choices=choices, each=each)
        parts = [p.strip() for p in body.split(",")]
        if len(parts) == 2 and not any(_COMPARISON.match(p) for p in parts):
            low, high = (_number(p, where) for p in parts)
            if low > high:
                raise NotebookError(f"{where}: empty interval [{text}]")
            return cls(text.strip(), bounds=((">=", low), ("<=", high)), each=each)
        bounds = []
        for part in parts:
            match = _COMPARISON.match(part)
            if not match:
                raise NotebookError(f"{where}: cannot read the declaration [{text}]: expected 'LO, HI', "
                                    "comparisons like '>= 1' or 'one of: a, b'")
            bounds.append((match.group(1), _number(match.group(2), where)))
        return cls(text.strip(), bounds=tuple(bounds), each=each)

    def violation(self, value: Any) -> str | None:
        """Why ``value`` breaks this declaration (``None`` when it holds)."""
        if self.each:
            if not isinstance(value, list):
                return f"expected a list whose elements are {self.text[len('each '):]}"
            for index, item in enumerate(value):
                reason = Constraint(self.text, self.bounds, self.choices, each=False).violation(item)
                if reason is not None:
                    return f"element {index} ({item!r}): {reason}"
            return None
        if self.choices:
            return None if str(value) in self.choices and not isinstance(value, bool) \
                else f"expected one of {list(self.choices)}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number in [{self.text}]"
        for operator, bound in self.bounds:
            if not _OPERATORS[operator](float(value), bound):
                return f"expected a value in [{self.text}]"
        return None


@dataclass(frozen=True)
class Parameter:
    """One notebook parameter: ``name: type = default  # help [declaration]`` in the parameters cell."""

    name: str
    type_name: str
    default: Any
    help: str
    constraint: Constraint | None = field(default=None)

    @property
    def range_text(self) -> str:
        """The declaration as written (``">= 1"``), or empty."""
        return self.constraint.text if self.constraint else ""


@dataclass(frozen=True)
class NotebookSpec:
    """A notebook of the companion, in run order."""

    name: str
    path: Path
    parameters: dict[str, Parameter]

    @property
    def user_parameters(self) -> dict[str, Parameter]:
        """Parameters a profile or ``-p`` may set (all but :data:`RUNNER_PARAMETERS`)."""
        return {k: p for k, p in self.parameters.items() if k not in RUNNER_PARAMETERS}


def _comments(source: str) -> dict[int, str]:
    """``{line number (1-based): comment text without '#'}`` of ``source``."""
    found: dict[int, str] = {}
    try:
        for token in tokenize.generate_tokens(io.StringIO(source).readline):
            if token.type == tokenize.COMMENT:
                found[token.start[0]] = token.string[1:].strip()
    except (tokenize.TokenError, IndentationError):
        pass
    return found


def parse_parameters_source(source: str, where: str) -> dict[str, Parameter]:
    """The parameters declared by the text of a parameters cell (``where`` names it in errors)."""
    try:
        tree = ast.parse(source, filename=where)
    except SyntaxError as exc:
        raise NotebookError(f"{where}: the parameters cell is not valid Python ({exc.msg}, line {exc.lineno})") \
            from None
    comments = _comments(source)
    parameters: dict[str, Parameter] = {}
    for node in tree.body:
        if not isinstance(node, ast.AnnAssign):
            continue
        if not isinstance(node.target, ast.Name) or node.value is None:
            raise NotebookError(f"{where}: line {node.lineno}: expected 'name: type = literal'")
        name = node.target.id
        type_name = node.annotation.id if isinstance(node.annotation, ast.Name) else ast.unparse(node.annotation)
        if type_name not in PARAMETER_TYPES:
            raise NotebookError(f"{where}: parameter {name!r} has type {type_name!r}; "
                                f"annotate it with one of {sorted(PARAMETER_TYPES)}")
        try:
            default = ast.literal_eval(node.value)
        except (ValueError, SyntaxError):
            raise NotebookError(f"{where}: parameter {name!r} default {ast.unparse(node.value)!r} is not a "
                                "literal (the parameters cell must hold literals only)") from None
        help_text = comments.get(node.end_lineno or node.lineno, "")
        constraint = None
        declared = _DECLARATION.search(help_text)
        if declared:
            constraint = Constraint.parse(declared.group(1), f"{where}: parameter {name!r}")
            help_text = help_text[: declared.start()].rstrip()
        parameter = Parameter(name, type_name, None, help_text, constraint)
        parameters[name] = Parameter(name, type_name, check_value(parameter, default, where=where), help_text,
                                     constraint)
    if not parameters:
        raise NotebookError(f"{where}: no cell tagged '{PARAMETERS_TAG}' with annotated assignments")
    missing = [p for p in RUNNER_PARAMETERS if p not in parameters]
    if missing:
        raise NotebookError(f"{where}: the parameters cell must declare {missing} (set by the runner)")
    return parameters


def ipynb_parameters_source(path: Path) -> str:
    """The source of the cell tagged ``parameters`` of the ``.ipynb`` at ``path`` (read as JSON)."""
    try:
        notebook = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise NotebookError(f"{path}: not a readable notebook ({exc})") from None
    for cell in notebook.get("cells", []):
        if PARAMETERS_TAG in cell.get("metadata", {}).get("tags", []):
            source = cell.get("source", "")
            return "".join(source) if isinstance(source, list) else str(source)
    raise NotebookError(f"{path}: no cell tagged '{PARAMETERS_TAG}' with annotated assignments")


def py_parameters_source(path: Path) -> str:
    """The source of the parameters cell of a jupytext ``.py`` notebook (``# %% tags=["parameters"]``)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines(keepends=True)
    for start, line in enumerate(lines):
        if _PY_PARAMETERS_MARKER.match(line):
            body = []
            for following in lines[start + 1:]:
                if _PY_CELL_MARKER.match(following):
                    break
                body.append(following)
            return "".join(body)
    raise NotebookError(f"{path}: no cell tagged '{PARAMETERS_TAG}' (a '# %% tags=[\"parameters\"]' line)")


def _parse_parameters(path: Path) -> dict[str, Parameter]:
    source = py_parameters_source(path) if path.suffix == ".py" else ipynb_parameters_source(path)
    return parse_parameters_source(source, str(path))


@lru_cache(maxsize=None)
def _spec(path: Path, mtime_ns: int) -> NotebookSpec:
    return NotebookSpec(path.stem, path, _parse_parameters(path))


def discover(notebooks_dir: Path = paths.NOTEBOOKS_DIR) -> list[NotebookSpec]:
    """The companion's notebooks ``NN_name.ipynb`` in run order, with their parameters."""
    notebooks_dir = Path(notebooks_dir)
    if not notebooks_dir.is_dir():
        raise NotebookError(f"notebooks folder {notebooks_dir} does not exist")
    found = sorted(p for p in notebooks_dir.glob("*.ipynb") if NOTEBOOK_PATTERN.match(p.stem))
    if not found:
        raise NotebookError(f"no notebooks NN_name.ipynb in {notebooks_dir}")
    return [_spec(p, p.stat().st_mtime_ns) for p in found]


def find(name: str, notebooks_dir: Path = paths.NOTEBOOKS_DIR) -> NotebookSpec:
    """The notebook called ``name`` (``01_datasets``, ``01_datasets.ipynb`` or its number ``01``)."""
    stem = Path(name).stem
    specs = discover(notebooks_dir)
    for spec in specs:
        if spec.name == stem or spec.name.split("_", 1)[0] == stem:
            return spec
    raise NotebookError(f"unknown notebook {name!r}: expected one of {[s.name for s in specs]}")


def _non_finite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, list):
        return any(_non_finite(v) for v in value)
    if isinstance(value, dict):
        return any(_non_finite(v) for v in value.values())
    return False


def coerce(name: str, type_name: str, value: Any, *, where: str) -> Any:
    """``value`` checked against ``type_name`` (ints are accepted for floats); else :class:`NotebookError`."""
    expected = PARAMETER_TYPES[type_name]
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, bool) and expected is not bool:
        ok = False
    else:
        ok = isinstance(value, expected)
    if not ok:
        raise NotebookError(f"{where}: parameter {name!r} expects {type_name}, got {value!r} "
                            f"({type(value).__name__})")
    return value


def check_value(parameter: Parameter, value: Any, *, where: str) -> Any:
    """``value`` coerced to the parameter's type, finite, and inside its declared range or choices.

    Raises :class:`NotebookError` naming ``where`` (the notebook and origin), the parameter, the value and
    the declared range. A YAML bool (``true``/``false``) given to a ``str`` parameter whose choices list
    ``true`` and ``false`` (a tri-state such as ``bf16: auto``) is read as that word.
    """
    if isinstance(value, bool) and parameter.type_name == "str" and parameter.constraint is not None \
            and {"true", "false"} <= set(parameter.constraint.choices):
        value = "true" if value else "false"
    value = coerce(parameter.name, parameter.type_name, value, where=where)
    if _non_finite(value):
        raise NotebookError(f"{where}: parameter {parameter.name!r} = {value!r}: expected a finite number "
                            "(nan and inf are refused)")
    if parameter.constraint is not None:
        reason = parameter.constraint.violation(value)
        if reason is not None:
            raise NotebookError(f"{where}: parameter {parameter.name!r} = {value!r}: {reason}")
    return value
