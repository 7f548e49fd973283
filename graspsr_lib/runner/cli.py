"""The ``graspsr`` command: list, run and reproduce the notebooks; rebuild a profile's report."""
from __future__ import annotations

import argparse
import fnmatch
import sys
from pathlib import Path

from tqdm import tqdm

from graspsr_lib import paths
from graspsr_lib.grasp.detect import add_detect_command, run_detect
from graspsr_lib.report.build import write_report
from graspsr_lib.runner import notebooks as nbs
from graspsr_lib.runner.execute import DataRoles, RunResult, prepare, run_notebook
from graspsr_lib.runner.profiles import available_profiles, check_profile, load_profile, parse_cli_value
from graspsr_lib.sr.upscale import add_upscale_command, run_upscale


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", default="default", help="profile name (notebooks/profiles/<name>.yaml)")
    parser.add_argument("--data-dir", default=None,
                        help=f"folder of complete real datasets (default ${paths.DATA_DIR_ENV} or data/)")
    parser.add_argument("--reference-dir", default=None,
                        help=f"folder of real reference subsets (default ${paths.REFERENCE_DIR_ENV} or ../shared/data)")
    parser.add_argument("--no-reference", action="store_true", help="run as if no reference subsets existed")
    parser.add_argument("--results-dir", type=Path, default=paths.RESULTS_DIR,
                        help="root of results/<profile>/ (default results/)")
    parser.add_argument("--dry-run", action="store_true",
                        help="one batch or one image per notebook at the profile's model sizes; "
                             "results go to results/<profile>-dry/")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspsr", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the notebooks in order with their parameters")
    run = sub.add_parser("run", help="run one notebook")
    run.add_argument("notebook", help="notebook name or number, e.g. 01_datasets or 01")
    run.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                     help="override one parameter (value read as YAML)")
    _add_run_options(run)
    reproduce = sub.add_parser("reproduce", help="run every notebook in order")
    reproduce.add_argument("--only", default=None, help="glob pattern on notebook names, e.g. '0[12]_*'")
    _add_run_options(reproduce)
    add_upscale_command(sub)
    add_detect_command(sub)
    data = sub.add_parser("data", help="build the embedded datasets explicitly")
    data.add_argument("action", choices=["build"], help="build (or find in the cache) the rendered dataset")
    data.add_argument("--size", choices=["smoke", "default", "paper"], default="default",
                      help="rendered Cornell-format dataset size (the profiles' rendered_dataset)")
    data.add_argument("--workers", type=int, default=2, help="rendering processes")
    report = sub.add_parser("report", help="rebuild results/<profile>/REPORT.md and .html")
    report.add_argument("--profile", default="default")
    report.add_argument("--results-dir", type=Path, default=paths.RESULTS_DIR)
    return parser


def cmd_list() -> int:
    print(f"profiles: {', '.join(available_profiles())}")
    for spec in nbs.discover():
        print(f"\n{spec.name}  ({spec.path.relative_to(paths.REPO_ROOT)})")
        for param in spec.user_parameters.values():
            print(f"  {param.name}: {param.type_name} = {param.default!r}  {param.help}")
        print(f"  (set by the runner: {', '.join(nbs.RUNNER_PARAMETERS)})")
    return 0


def _summary(results: list[RunResult]) -> str:
    lines = [f"{'notebook':<32} {'status':<7} {'wall s':>8}  outputs"]
    for r in results:
        where = paths.RESULTS_DIR if r.output_dir is None else r.output_dir
        written = f"{len(r.outputs)} files in {where}" if r.status == "ok" else r.error
        lines.append(f"{r.notebook:<32} {r.status:<7} {r.wall_s:>8.1f}  {written}")
        if r.status != "ok":
            kept = r.failed_copy or "no executed copy (failed before the first cell)"
            lines.append(f"{'':<32} executed copy kept at {kept}")
    return "\n".join(lines)


def cmd_execute(args: argparse.Namespace, specs: list[nbs.NotebookSpec], overrides: list[tuple[str, str]]) -> int:
    profile = load_profile(args.profile)
    all_specs = nbs.discover()
    check_profile(profile, all_specs)
    roles = DataRoles.resolve(args.data_dir, args.reference_dir, args.no_reference)
    planned = []
    for spec in specs:
        raw = {name: parse_cli_value(value, spec.parameters[name].type_name if name in spec.parameters else None)
               for name, value in overrides}
        planned.append((spec, prepare(spec, profile, raw)))
    print(f"profile {profile.name}: {profile.description}", flush=True)
    print(f"sources: {roles.data_dir} ({roles.data_dir_origin}); "
          f"reference subsets: {roles.reference_dir or 'absent'} ({roles.reference_dir_origin})", flush=True)
    results: list[RunResult] = []
    bar = tqdm(planned, desc="notebooks", unit="nb", file=sys.stderr, mininterval=5)
    for spec, parameters in bar:
        bar.set_postfix_str(spec.name)
        result = run_notebook(spec, profile, parameters, roles, results_root=args.results_dir,
                              dry_run=args.dry_run)
        results.append(result)
        tqdm.write(f"{spec.name}: {result.status} in {result.wall_s:.1f} s", file=sys.stderr)
    bar.close()
    results_name = f"{profile.name}-dry" if args.dry_run else profile.name
    report = write_report(results_name, args.results_dir / results_name, [s.name for s in all_specs])
    print(_summary(results))
    print(f"report: {report}")
    return 0 if all(r.status == "ok" for r in results) else 1


def cmd_data_build(size: str, workers: int) -> int:
    """Build the rendered Cornell-format dataset of ``size`` and print its root."""
    from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset

    print(build_rendered_dataset(RenderedDatasetParams.named(size), workers=workers))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            return cmd_list()
        if args.command == "run":
            return cmd_execute(args, [nbs.find(args.notebook)], args.parameter)
        if args.command == "data":
            return cmd_data_build(args.size, args.workers)
        if args.command == "upscale":
            return run_upscale(args)
        if args.command == "detect":
            return run_detect(args)
        if args.command == "reproduce":
            specs = [s for s in nbs.discover() if args.only is None or fnmatch.fnmatch(s.name, args.only)]
            if not specs:
                raise nbs.NotebookError(f"--only {args.only!r} matches no notebook")
            return cmd_execute(args, specs, [])
        specs = nbs.discover()
        print(write_report(args.profile, args.results_dir / args.profile, [s.name for s in specs]))
        return 0
    except (nbs.NotebookError, FileNotFoundError) as exc:
        print(f"graspsr: error: {exc}", file=sys.stderr)
        return 2
