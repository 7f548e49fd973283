"""Which Cornell-format data a Chapter II notebook reads: real Cornell when present, else embedded.

The embedded default is the Cornell-format dataset rendered by the project's PyBullet scene; it reaches
this package only as files in the Cornell layout, read by the same loader as the real data.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from graspsr_lib.grasp.cornell import (CORNELL_LAYOUT, OBJECT_MAP_NAME, CornellDataset, cornell_statistics,
                                       find_cornell_root, sample_files)
from graspsr_lib.paths import display_path

SourceKind = Literal["real", "embedded", "absent"]


@dataclass(frozen=True)
class CornellSource:
    """A Cornell-format source: its kind, root folder (``None`` when absent) and a description."""

    kind: SourceKind
    root: Path | None
    name: str
    description: str


def cornell_source(data_dir: Path | None, embedded_root: Path | None = None) -> CornellSource:
    """The real Cornell dataset under ``data_dir`` when present, else ``embedded_root`` when given.

    ``embedded_root`` is a rendered Cornell-layout folder; with neither, the source is ``absent`` and the
    description says so (notebooks print it and record it).
    """
    real = find_cornell_root(data_dir) if data_dir is not None and data_dir.is_dir() else None
    if real is None and data_dir is not None and (data_dir / "cornell").is_dir():
        raise FileNotFoundError(f"{data_dir / 'cornell'} exists but holds no numbered folder "
                                f"01..10: {CORNELL_LAYOUT}")
    if real is not None:
        return CornellSource("real", real, "Cornell grasp dataset", f"real Cornell dataset at {display_path(real)}")
    if embedded_root is not None:
        return CornellSource("embedded", embedded_root, "rendered Cornell-format dataset",
                             f"embedded rendered dataset at {display_path(embedded_root)}")
    where = f"under {display_path(data_dir)}" if data_dir is not None else "(no data-dir given)"
    return CornellSource("absent", None, "none",
                         f"no Cornell-format source configured: no Cornell layout {where} "
                         "(see data/README.md) and no rendered embedded dataset")


def dataset_files(dataset: CornellDataset) -> list[Path]:
    """Every file the dataset reads (images, depth or point clouds, rectangle files, object map)."""
    files: set[Path] = set()
    for sample in dataset:
        files.update(sample_files(sample))
    object_map = dataset.root / OBJECT_MAP_NAME
    if object_map.is_file():
        files.add(object_map)
    return sorted(files)


def statistics_row(dataset: CornellDataset, label: str, role: str, kind: SourceKind) -> dict[str, Any]:
    """One row of the dataset-statistics table: label, role, kind and :func:`cornell_statistics`."""
    return {"dataset": label, "role": role, "kind": kind, **cornell_statistics(dataset)}
