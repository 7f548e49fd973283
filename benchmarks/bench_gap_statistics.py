"""The gap between real and rendered Cornell-format data, statistic by statistic (issue 12, item 5).

Computes :func:`graspsr_lib.grasp.gap_statistics.dataset_statistics` for the real subset
(``../shared/data/cornell``), for today's rendered data (the ``pool`` generator: ``--today-root`` a built
root, else the ``pool`` dataset of ``--size`` built or found in the cache), optionally for the families
generator at an earlier commit (``--before-root``) and for the new data (the ``families`` generator:
``--new-root``, else the ``families`` dataset of ``--size``), then :func:`gap_statistics.gap_table` against
each half of the real objects (:mod:`graspsr_lib.grasp.real_halves`: the *tuning* half, on which renderer
choices are made, the *report* half, and all 49 images): per statistic and source the median, the 10th and
90th percentiles and the gap (Wasserstein-1 distance to the real values over their standard deviation), and
whether each families source is closer than today's. ``--max-images`` draws that many images of each
rendered root (seed 0) to keep the run short. With ``--sizes`` it also prints the real subset's object sizes
(:func:`gap_statistics.object_sizes_m`, the source of :mod:`graspsr_lib.robot.cornell_sizes`).

Writes ``results/benchmarks/gap_statistics.json`` and the figure ``results/benchmarks/gap_statistics.png``
(distributions against the tuning half). Run: ``.venv/bin/python benchmarks/bench_gap_statistics.py
[--size default] [--today-root R] [--before-root R] [--new-root R] [--max-images 150] [--sizes]``.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_bytes
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.figures import render_figure
from graspsr_lib.grasp import gap_statistics, real_halves
from graspsr_lib.grasp.cornell import load_cornell, opening_widths_px
from graspsr_lib.robot import rendered_dataset

NEW = "rendered new (families)"
BEFORE = "rendered before (families, --before-root)"


def _root(given: str | None, size: str, generator: str) -> Path:
    if given:
        return Path(given)
    params = replace(rendered_dataset.RenderedDatasetParams.named(size), generator=generator)
    return rendered_dataset.build_rendered_dataset(params)


def _sample_ids(root: Path, limit: int) -> list[int] | None:
    ids = load_cornell(root).image_ids
    if limit <= 0 or len(ids) <= limit:
        return None
    return sorted(int(i) for i in np.random.default_rng(0).choice(ids, size=limit, replace=False))


def _real_half(frame: pd.DataFrame, real: Path, half: str) -> tuple[pd.DataFrame, np.ndarray]:
    """The rows of ``frame`` (the real subset's per-image statistics) in ``half`` and their positives'
    opening widths (:mod:`graspsr_lib.grasp.real_halves`)."""
    dataset = load_cornell(real)
    ids = set(real_halves.half_image_ids(dataset, half))
    widths = [opening_widths_px(s.positives) for s in dataset if s.image_id in ids and len(s.positives)]
    return frame[frame["image_id"].isin(ids)].reset_index(drop=True), np.concatenate(widths)


def _against(statistics: dict, reference: str, rendered: list[str], today: str) -> dict:
    """Gaps of every rendered source against ``reference``, and per rendered source other than ``today``
    which statistics it is closer on than ``today``."""
    chosen = {reference: statistics[reference], **{k: statistics[k] for k in rendered}}
    table = gap_statistics.gap_table(chosen, reference=reference)
    gaps = table.pivot(index="statistic", columns="source", values="gap")
    closer = {source: {name: bool(gaps.loc[name, source] < gaps.loc[name, today]) for name in gaps.index}
              for source in rendered if source != today}
    return {"table": table.to_dict(orient="records"), "gaps": gaps.to_dict(orient="index"), "closer_than_today": closer,
            "closer_count": {source: f"{sum(c.values())} of {len(c)}" for source, c in closer.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("smoke", "default", "paper"), default="default")
    parser.add_argument("--today-root", help="a built root of today's (pool) generator")
    parser.add_argument("--new-root", help="a built root of the families generator")
    parser.add_argument("--before-root", help="a root of the families generator at an earlier commit (a third column)")
    parser.add_argument("--max-images", type=int, default=150, help="images drawn per rendered root (0 = all)")
    parser.add_argument("--sizes", action="store_true", help="also print the real subset's object sizes")
    args = parser.parse_args()

    reference = paths.reference_dir()
    real = reference / "cornell" if reference is not None else None
    if real is None or not real.is_dir():
        raise SystemExit("bench_gap_statistics: the real Cornell subset (../shared/data/cornell) is absent")
    roots = {"rendered today (pool)": _root(args.today_root, args.size, "pool")}
    if args.before_root:
        roots[BEFORE] = Path(args.before_root)
    roots[NEW] = _root(args.new_root, args.size, "families")
    statistics, described = {}, {}
    frame, _ = gap_statistics.dataset_statistics(real)
    for half in ("tuning", "report", "all"):
        statistics[f"cornell {half} half" if half != "all" else "cornell (all 49)"] = _real_half(frame, real, half)
    for source, root in roots.items():
        statistics[source] = gap_statistics.dataset_statistics(root, image_ids=_sample_ids(root, args.max_images))
        manifest = root / rendered_dataset.MANIFEST_FILE
        described[source] = {"images": int(len(statistics[source][0])),
                             "cache_key": json.loads(manifest.read_text())["cache_key"] if manifest.is_file() else None,
                             "root": paths.display_path(root)}
    rendered = list(roots)
    today = "rendered today (pool)"
    record = {
        "sources": described,
        "real_halves": real_halves.object_halves(load_cornell(real).object_ids.tolist()),
        "protocol": "gap = Wasserstein-1 distance to the real images' per-image values / their standard deviation; "
                    "object mask from colour and depth (gap_statistics.object_mask); rendered roots sampled to "
                    f"{args.max_images} images (seed 0) when larger; choices are made on the tuning half "
                    "(grasp.real_halves), the report half and all 49 are reported",
        "against": {reference: _against(statistics, reference, rendered, today)
                    for reference in ("cornell tuning half", "cornell report half", "cornell (all 49)")},
    }
    if args.sizes:
        record["real_object_sizes_m"] = gap_statistics.object_sizes_m(real)
        print(json.dumps(record["real_object_sizes_m"], indent=1))
    out = write_benchmark("gap_statistics", record)
    shown = {k: v for k, v in statistics.items() if k == "cornell tuning half" or k in roots}
    atomic_write_bytes(out.with_suffix(".png"), render_figure(gap_statistics.gap_figure(shown), "png"))
    print(out)
    for reference, result in record["against"].items():
        print(reference, result["closer_count"])
    print(pd.DataFrame(record["against"]["cornell tuning half"]["gaps"]).T.round(2).to_string())


if __name__ == "__main__":
    main()
