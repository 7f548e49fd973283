"""The gap between real and rendered Cornell-format data, statistic by statistic (issue 12, item 5).

Computes :func:`graspsr_lib.grasp.gap_statistics.dataset_statistics` for the real subset
(``../shared/data/cornell``), for today's rendered data (the ``pool`` generator: ``--today-root`` a built
root, else the ``pool`` dataset of ``--size`` built or found in the cache) and for the new data (the
``families`` generator: ``--new-root``, else the ``families`` dataset of ``--size``), then
:func:`gap_statistics.gap_table` against the real subset: per statistic and source the median, the 10th and
90th percentiles and the gap (Wasserstein-1 distance to the real values over their standard deviation), and
whether the new data is closer than today's. ``--max-images`` draws that many images of each rendered root
(seed 0) to keep the run short. With ``--sizes`` it also prints the real subset's object sizes
(:func:`gap_statistics.object_sizes_m`, the source of :mod:`graspsr_lib.robot.cornell_sizes`).

Writes ``results/benchmarks/gap_statistics.json`` and the figure ``results/benchmarks/gap_statistics.png``.
Run: ``.venv/bin/python benchmarks/bench_gap_statistics.py [--size default] [--today-root R] [--new-root R]
[--max-images 150] [--sizes]``.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_bytes
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.figures import render_figure
from graspsr_lib.grasp import gap_statistics
from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.robot import rendered_dataset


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


def _halves(real: Path, statistics: dict) -> dict:
    """The gaps against each half of the real objects (sorted ids; even positions: the half renderer choices
    were meant to be made on, odd: the half to report on), and which statistics the new data is closer on."""
    dataset = load_cornell(real)
    objects = sorted(set(dataset.object_ids.tolist()))
    out = {}
    for name, chosen in (("choice", objects[0::2]), ("report", objects[1::2])):
        ids = [int(s.image_id) for s in dataset if s.object_id in chosen]
        half = {f"cornell {name} half": gap_statistics.dataset_statistics(real, image_ids=ids),
                **{k: v for k, v in statistics.items() if not k.startswith("cornell")}}
        table = gap_statistics.gap_table(half, reference=f"cornell {name} half")
        gaps = table.pivot(index="statistic", columns="source", values="gap")
        closer = {s: bool(gaps.loc[s, "rendered new (families)"] < gaps.loc[s, "rendered today (pool)"]) for s in gaps.index}
        out[name] = {"objects": chosen, "images": len(ids), "gaps": gaps.to_dict(orient="index"),
                     "new_closer_than_today": closer, "closer_count": f"{sum(closer.values())} of {len(closer)}"}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("smoke", "default", "paper"), default="default")
    parser.add_argument("--today-root", help="a built root of today's (pool) generator")
    parser.add_argument("--new-root", help="a built root of the families generator")
    parser.add_argument("--max-images", type=int, default=150, help="images drawn per rendered root (0 = all)")
    parser.add_argument("--sizes", action="store_true", help="also print the real subset's object sizes")
    args = parser.parse_args()

    reference = paths.reference_dir()
    real = reference / "cornell" if reference is not None else None
    if real is None or not real.is_dir():
        raise SystemExit("bench_gap_statistics: the real Cornell subset (../shared/data/cornell) is absent")
    roots = {"cornell (shared subset)": real, "rendered today (pool)": _root(args.today_root, args.size, "pool"),
             "rendered new (families)": _root(args.new_root, args.size, "families")}
    statistics, described = {}, {}
    for source, root in roots.items():
        ids = None if source.startswith("cornell") else _sample_ids(root, args.max_images)
        statistics[source] = gap_statistics.dataset_statistics(root, image_ids=ids)
        manifest = root / rendered_dataset.MANIFEST_FILE
        described[source] = {"images": int(len(statistics[source][0])),
                             "cache_key": json.loads(manifest.read_text())["cache_key"] if manifest.is_file() else None,
                             "root": paths.display_path(root)}
    table = gap_statistics.gap_table(statistics, reference="cornell (shared subset)")
    gaps = table.pivot(index="statistic", columns="source", values="gap")
    closer = {name: bool(gaps.loc[name, "rendered new (families)"] < gaps.loc[name, "rendered today (pool)"])
              for name in gaps.index}
    record = {
        "sources": described,
        "table": table.to_dict(orient="records"),
        "new_closer_than_today": closer,
        "closer_count": f"{sum(closer.values())} of {len(closer)}",
        "protocol": "gap = Wasserstein-1 distance to the real subset's per-image values / their standard deviation; "
                    f"object mask from colour and depth (gap_statistics.object_mask); rendered roots sampled to "
                    f"{args.max_images} images (seed 0) when larger",
    }
    record["real_halves"] = _halves(real, statistics)
    if args.sizes:
        record["real_object_sizes_m"] = gap_statistics.object_sizes_m(real)
        print(json.dumps(record["real_object_sizes_m"], indent=1))
    out = write_benchmark("gap_statistics", record)
    figure = gap_statistics.gap_figure(statistics)
    atomic_write_bytes(out.with_suffix(".png"), render_figure(figure, "png"))
    print(out)
    print(gaps.round(2).to_string())
    print(record["closer_count"], "statistics closer to the real subset with the new data;",
          {k: v["closer_count"] for k, v in record["real_halves"].items()}, "on the two halves of the real objects")


if __name__ == "__main__":
    main()
