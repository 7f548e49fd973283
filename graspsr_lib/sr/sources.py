"""Which photographs a Chapter III notebook reads: DIV2K when present, else the embedded photographs."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from graspsr_lib.sr.datasets import DIV2K_LAYOUT, benchmark_hr_paths, find_div2k_root, read_image
from graspsr_lib.sr.embedded import EMBEDDED_PHOTOS, embedded_names

BENCHMARK_SETS: tuple[str, ...] = ("Set5", "Set14", "B100", "Urban100")


@dataclass(frozen=True)
class PhotoSource:
    """HR photographs of one source: ``images`` maps a name to its file; ``lossless`` per name."""

    kind: Literal["real", "embedded"]
    name: str
    root: Path | None
    images: dict[str, Path]
    lossless: dict[str, bool]

    def load(self, name: str) -> np.ndarray:
        """uint8 ``(H, W, 3)`` pixels of photograph ``name``."""
        if name not in self.images:
            raise KeyError(f"photograph {name!r} not in {self.name}; expected one of {sorted(self.images)}")
        return read_image(self.images[name])

    def files(self) -> list[Path]:
        return [self.images[n] for n in sorted(self.images)]


def photo_source(data_dir: Path | None, *, split: Literal["train", "valid"] = "valid") -> PhotoSource:
    """DIV2K ``DIV2K_<split>_HR`` under ``data_dir`` when present, else the embedded colour photographs."""
    root = find_div2k_root(data_dir) if data_dir is not None and data_dir.is_dir() else None
    if root is None and data_dir is not None and any((data_dir / n).is_dir() for n in ("DIV2K", "div2k")):
        raise FileNotFoundError(f"{data_dir}/DIV2K exists but holds no DIV2K_* folder: {DIV2K_LAYOUT}")
    hr_folder = root / f"DIV2K_{split}_HR" if root is not None else None
    if hr_folder is not None and hr_folder.is_dir() and any(hr_folder.glob("*.png")):
        images = {p.stem: p for p in sorted(hr_folder.glob("*.png"))}
        return PhotoSource("real", f"DIV2K {split} HR", root, images, {n: True for n in images})
    names = embedded_names(colour_only=True)
    return PhotoSource("embedded", "the embedded photographs", None,
                       {n: EMBEDDED_PHOTOS[n].path() for n in names},
                       {n: EMBEDDED_PHOTOS[n].lossless for n in names})


def _size_range(paths: list[Path]) -> dict[str, Any]:
    shapes = [read_image(p).shape[:2] for p in paths]
    return {"images": len(paths), "min_size_px": f"{min(w for _, w in shapes)}x{min(h for h, _ in shapes)}",
            "max_size_px": f"{max(w for _, w in shapes)}x{max(h for h, _ in shapes)}"}


def photo_statistics_row(source: PhotoSource) -> dict[str, Any]:
    """Statistics-table row of a photo source (count, size range, how many are JPEG-compressed)."""
    n_jpeg = sum(not v for v in source.lossless.values())
    return {"dataset": f"SR photographs: {source.name}", "role": "source", "kind": source.kind,
            **_size_range(source.files()), "note": f"{n_jpeg} JPEG-compressed"}


def benchmark_set_root(name: str, data_dir: Path | None, reference_dir: Path | None) -> Path | None:
    """Folder of benchmark set ``name``: a real copy at ``data_dir/benchmark/<name>`` first, then the
    reference subsets' ``sr/<name>``; ``None`` when neither has an ``HR/`` folder."""
    candidates = [base / sub / name for base, sub in ((data_dir, "benchmark"), (reference_dir, "sr"))
                  if base is not None]
    return next((c for c in candidates if (c / "HR").is_dir()), None)


def reference_sr_sets(reference_dir: Path | None) -> list[tuple[str, Path, list[Path]]]:
    """``(name, root, HR files)`` of the benchmark sets and the DIV2K sample in the reference subsets."""
    if reference_dir is None:
        return []
    found = []
    for name in BENCHMARK_SETS:
        root = benchmark_set_root(name, None, reference_dir)
        if root is not None:
            found.append((name, root, benchmark_hr_paths(root)))
    div2k = reference_dir / "sr" / "DIV2K"
    if div2k.is_dir():
        found.append(("DIV2K sample (HR)", div2k, sorted(div2k.glob("DIV2K_*_HR/*.png"))))
    return found


def reference_statistics_row(name: str, files: list[Path]) -> dict[str, Any]:
    """Statistics-table row of one reference SR set."""
    return {"dataset": f"SR reference: {name}", "role": "reference", "kind": "real", **_size_range(files)}
