"""Tables a reader can read: thesis-shaped "ours / thesis" cells, extras apart, raw logs linked.

Pure functions from a result CSV (as a frame) to Markdown text. A table written by
:func:`graspsr_lib.report.compare.beside_thesis` has ``<v>_ours``, ``<v>_thesis`` and ``<v>_diff``
columns; here each pair becomes one ``"ours / thesis"`` column named ``v`` and the ``_diff`` column is
kept only when the numbers are comparable. Wide tables put their other columns (spreads, times, sizes)
in a second table keyed like the first.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping

import pandas as pd

from graspsr_lib.report.tables import format_cell, to_markdown_text

OURS, THESIS, DIFF = "_ours", "_thesis", "_diff"
#: A table with more data rows than this is a raw log: linked as CSV with its caption, not inlined.
MAX_INLINE_ROWS = 30
#: A beside-thesis table with more columns than this puts the non-paired columns in a second table.
MAX_MAIN_COLUMNS = 12


def paired_values(table: pd.DataFrame) -> list[str]:
    """The ``v`` of every ``v_ours`` column that has a ``v_thesis`` partner, in column order."""
    return [c[: -len(OURS)] for c in table.columns
            if c.endswith(OURS) and f"{c[: -len(OURS)]}{THESIS}" in table.columns]


def _decimals(values: pd.Series) -> int:
    """Decimals the thesis printed in ``values`` (at least 1, at most 3)."""
    found = [len(f"{v:g}".partition(".")[2]) for v in values.dropna() if isinstance(v, (int, float))]
    return min(max(found + [1]), 3)


def _pair_cell(ours: object, thesis: object, digits: int, diff: object | None) -> str:
    text = f"{format_cell(ours, digits)} / {format_cell(thesis, digits)}"
    if diff is not None and not (isinstance(diff, float) and math.isnan(diff)):
        text += f" ({float(diff):+.{digits}f})"
    return text


def beside_tables(table: pd.DataFrame, *, comparable: bool,
                  extra_columns: Mapping[str, pd.Series] | None = None) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """(main, extras) of a beside-thesis table: keys + one ``"ours / thesis"`` column per paired value,
    and (when the table is wide) the keys + every other column, or ``None``.

    Key columns are those before the first ``_ours`` column. ``_diff`` values are appended in brackets
    only when ``comparable``. ``extra_columns`` are added to the extras (e.g. the thesis's MB).
    """
    values = paired_values(table)
    if not values:
        raise ValueError(f"table has no <v>_ours/<v>_thesis column pairs; columns: {list(table.columns)}")
    first = list(table.columns).index(f"{values[0]}{OURS}")
    keys = list(table.columns[:first])
    paired = {f"{v}{suffix}" for v in values for suffix in (OURS, THESIS, DIFF)}
    others = [c for c in table.columns if c not in paired and c not in keys]
    main = table[keys].copy()
    for v in values:
        digits = _decimals(table[f"{v}{THESIS}"])
        diffs = table[f"{v}{DIFF}"] if comparable and f"{v}{DIFF}" in table else [None] * len(table)
        main[f"{v} (ours / thesis)"] = [_pair_cell(o, t, digits, d)
                                        for o, t, d in zip(table[f"{v}{OURS}"], table[f"{v}{THESIS}"], diffs)]
    split = len(main.columns) + len(others) > MAX_MAIN_COLUMNS or extra_columns
    if not split:
        for c in others:
            main[c] = table[c]
        return main, None
    extras = table[keys + others].copy()
    for name, column in (extra_columns or {}).items():
        extras[name] = list(column)
    return main, extras


def memory_of_thesis(backbones: pd.Series, facts: Mapping[str, object]) -> pd.Series:
    """The thesis's stated MB per row's ``backbone`` (fact ``memory_mb_<backbone without '-'>``), else NaN."""
    def lookup(backbone: object) -> float:
        if not isinstance(backbone, str):
            return math.nan
        fact = facts.get("memory_mb_" + re.sub(r"[^a-z0-9]", "", backbone.lower()))
        return float(getattr(fact, "value", math.nan)) if fact is not None else math.nan
    return backbones.map(lookup).astype("float64")


#: Columns of a Table 2.2 success table (``table_2_2*.csv``) that :func:`success_grid` reads.
SUCCESS_GRID_COLUMNS = frozenset({"method", "object", "success_pct", "thesis_method", "thesis_success_pct"})


def is_success_table(name: str, table: pd.DataFrame) -> bool:
    """Whether ``table`` (file stem ``name``) is a Table 2.2 success table that :func:`success_grid` can print:
    a ``table_2_2*`` name with every column of :data:`SUCCESS_GRID_COLUMNS`."""
    return name.startswith("table_2_2") and SUCCESS_GRID_COLUMNS <= set(table.columns)


def success_grid(table: pd.DataFrame) -> pd.DataFrame:
    """Table 2.2 in the thesis's shape: one row per object (Average last), one ``"ours / thesis"`` column
    per method that the thesis has, then our extra methods (ours only), from ``table_2_2.csv``."""
    if not SUCCESS_GRID_COLUMNS <= set(table.columns):
        raise ValueError(f"table_2_2 lacks columns {sorted(SUCCESS_GRID_COLUMNS - set(table.columns))}")
    objects = list(dict.fromkeys(table.object))
    grid = pd.DataFrame({"object": objects})
    for method, rows in table.groupby("method", sort=False):
        by_object = rows.set_index("object")
        thesis_name = rows.thesis_method.dropna()
        if len(thesis_name):
            name = f"{thesis_name.iloc[0]} (ours / thesis)"
            cells = [_pair_cell(by_object.success_pct.get(o), by_object.thesis_success_pct.get(o), 0, None)
                     for o in objects]
        else:
            name = f"{method} (ours only)"
            cells = [format_cell(by_object.success_pct.get(o), 0) for o in objects]
        grid[name] = cells
    return grid


#: Name endings of breakdowns and logs (per fold, per image, curves, trial logs): linked, never inlined.
LOG_SUFFIXES: tuple[str, ...] = ("_folds", "_per_image", "_curve")
#: Names of trial logs (one row per trial): linked, never inlined.
LOG_NAMES: tuple[str, ...] = ("trials",)
#: A table beyond the thesis is inlined only up to this many rows and columns (else linked).
MAX_EXTRA_ROWS, MAX_EXTRA_COLUMNS = 6, 6


def raw_log(table: pd.DataFrame, name: str = "") -> bool:
    """True for a raw log: more than :data:`MAX_INLINE_ROWS` rows, or a breakdown or log by its name
    (:data:`LOG_SUFFIXES`, :data:`LOG_NAMES`). Raw logs are linked as CSV with their caption, not inlined."""
    return len(table) > MAX_INLINE_ROWS or name.endswith(LOG_SUFFIXES) or name in LOG_NAMES


def linked(table: pd.DataFrame, name: str, thesis_ref: str | None) -> bool:
    """True for a table the report links instead of inlining: a raw log (:func:`raw_log`), or a table that
    is not one of the thesis's own (no ``thesis_ref``, or a supporting table whose name does not start with
    ``table_``, e.g. a failure breakdown or a per-protocol summary beside Table 2.2) larger than
    :data:`MAX_EXTRA_ROWS` x :data:`MAX_EXTRA_COLUMNS`."""
    if raw_log(table, name):
        return True
    supporting = not thesis_ref or not name.startswith("table_")
    return supporting and (len(table) > MAX_EXTRA_ROWS or len(table.columns) > MAX_EXTRA_COLUMNS)


#: Text cells longer than this, in a column with at most :data:`MAX_NOTED_VALUES` distinct values, are
#: printed once below the table as numbered notes.
LONG_TEXT, MAX_NOTED_VALUES = 30, 4


def _integral_floats(table: pd.DataFrame) -> pd.DataFrame:
    """Float columns whose values are all whole numbers (NaN aside) as nullable integers (rank 1, not 1.000)."""
    out = table.copy()
    for column in out.columns:
        values = out[column]
        if pd.api.types.is_float_dtype(values) and values.notna().any() \
                and (values.dropna() % 1 == 0).all() and (values.dropna().abs() < 2**53).all():
            out[column] = values.astype("Int64")
    return out


def _noted_columns(table: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    out, notes = table.copy(), []
    for column in out.columns:
        values = out[column]
        if not (pd.api.types.is_object_dtype(values) or pd.api.types.is_string_dtype(values)):
            continue
        texts = [v for v in dict.fromkeys(values.dropna()) if isinstance(v, str)]
        if texts and len(texts) <= MAX_NOTED_VALUES and max(len(t) for t in texts) > LONG_TEXT:
            numbers = {}
            for text in texts:
                notes.append(f"[{len(notes) + 1}] `{column}`: {text}")
                numbers[text] = f"[{len(notes)}]"
            out[column] = values.map(lambda v: numbers.get(v, v))
    return out, notes


def markdown(table: pd.DataFrame, float_digits: int = 3, *, notes: bool = True) -> str:
    """The Markdown text of ``table`` (:func:`graspsr_lib.report.tables.to_markdown_text`): whole-number
    float columns as integers, and (with ``notes``) long repeated texts as numbered notes below the table."""
    shown, found = _noted_columns(_integral_floats(table)) if notes else (_integral_floats(table), [])
    text = to_markdown_text(shown, float_digits=float_digits).rstrip()
    return text + ("\n\n" + "\n".join(f"{n}  " for n in found).rstrip() if found else "")
