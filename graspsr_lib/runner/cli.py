"""The ``graspsr`` command: list, run and reproduce the notebooks; rebuild a profile's report; use the
trained models on your own images; inspect and prune the model cache.

This module imports only the standard library, PyYAML and the light runner modules: papermill, torch and
the rest are imported inside the subcommand that needs them, so ``graspsr --help`` starts fast
(``benchmarks/bench_cli_startup.py`` measures it). User mistakes (bad profile, parameter, folder, a
notebook already running) end as ``graspsr: error: ...`` with exit status 2, never in a traceback;
``GRASPSR_DEBUG=1`` shows the traceback instead.
"""
from __future__ import annotations

import argparse
import fnmatch
import os
import sys
import time
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.locks import LockHeld
from graspsr_lib.runner import notebooks as nbs
from graspsr_lib.runner.commands import (add_calibrate_command, add_detect_command, add_export_command,
                                         add_train_command, add_upscale_command)
from graspsr_lib.runner.profiles import (Profile, available_profiles, check_profile, check_profile_name,
                                         load_profile, load_profile_file, parse_cli_value)

#: Exit status of a user error (as argparse uses for bad arguments).
USER_ERROR_STATUS = 2
DEBUG_ENV = "GRASPSR_DEBUG"
#: What counts as a user error: printed as one line, no traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (nbs.NotebookError, LockHeld, OSError, ValueError)


def _add_notebooks_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--notebooks-dir", type=Path, default=paths.NOTEBOOKS_DIR,
                        help="folder of the NN_name.ipynb notebooks (default notebooks/)")


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    chosen = parser.add_mutually_exclusive_group()
    chosen.add_argument("--profile", default=None,
                        help="profile name, a file of notebooks/profiles/ (default: default)")
    chosen.add_argument("--profile-file", type=Path, default=None,
                        help="an explicit profile YAML file; its name is the file stem")
    parser.add_argument("--data-dir", default=None,
                        help=f"folder of complete real datasets (default ${paths.DATA_DIR_ENV} or data/)")
    parser.add_argument("--reference-dir", default=None,
                        help=f"folder of real reference subsets (default ${paths.REFERENCE_DIR_ENV} or ../shared/data)")
    parser.add_argument("--no-reference", action="store_true", help="run as if no reference subsets existed")
    parser.add_argument("--results-dir", type=Path, default=paths.RESULTS_DIR,
                        help="results go to RESULTS_DIR/<profile name>/, always (default results/)")
    parser.add_argument("--dry-run", action="store_true",
                        help="one batch or one image per notebook at the profile's model sizes; "
                             "results go to RESULTS_DIR/<profile>-dry/")
    _add_notebooks_dir(parser)


def build_parser() -> argparse.ArgumentParser:
    """The ``graspsr`` argument parser (no heavy imports)."""
    parser = argparse.ArgumentParser(prog="graspsr", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    listing = sub.add_parser("list", help="the notebooks in order with their parameters and declared ranges")
    _add_notebooks_dir(listing)
    run = sub.add_parser("run", help="run one notebook")
    run.add_argument("notebook", help="notebook name or number, e.g. 01_datasets or 01")
    run.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                     help="override one parameter (value read as YAML; checked against the declared range)")
    _add_run_options(run)
    reproduce = sub.add_parser("reproduce", help="run every notebook in order")
    reproduce.add_argument("--only", default=None, help="glob pattern on notebook names, e.g. '0[12]_*'")
    _add_run_options(reproduce)
    add_upscale_command(sub)
    add_detect_command(sub)
    add_calibrate_command(sub)
    add_export_command(sub)
    add_train_command(sub)
    data = sub.add_parser("data", help="build the embedded datasets explicitly")
    data.add_argument("action", choices=["build"], help="build (or find in the cache) the rendered dataset")
    data.add_argument("--size", choices=["smoke", "default", "paper"], default="default",
                      help="rendered Cornell-format dataset size (the profiles' rendered_dataset)")
    data.add_argument("--workers", type=int, default=2, help="rendering processes")
    report = sub.add_parser("report", help="rebuild RESULTS_DIR/<profile>/REPORT.md and .html")
    report.add_argument("--profile", default="default",
                        help="name of the results folder (a profile name, or <profile>-dry)")
    report.add_argument("--results-dir", type=Path, default=paths.RESULTS_DIR)
    _add_notebooks_dir(report)
    cache = sub.add_parser("cache", help=f"the model cache (${paths.CACHE_DIR_ENV} or data/cache)")
    cache_sub = cache.add_subparsers(dest="cache_command", required=True)
    listing = cache_sub.add_parser("ls", help="entries with kind, digest, size, age and whether the code "
                                              "can still produce them")
    listing.add_argument("--diff", nargs=2, metavar=("A", "B"), default=None,
                         help="where the keys of two entries (digest prefixes) differ")
    prune = cache_sub.add_parser("prune", help="remove the entries the current code cannot produce")
    prune.add_argument("--dry-run", action="store_true", help="list what would be removed, remove nothing")
    return parser


def cmd_list(notebooks_dir: Path = paths.NOTEBOOKS_DIR) -> int:
    """Print the profiles, then every notebook with its parameters (type, default, help, declared range)."""
    print(f"profiles: {', '.join(available_profiles())}")
    for spec in nbs.discover(notebooks_dir):
        print(f"\n{spec.name}  ({paths.display_path(spec.path)})")
        for param in spec.user_parameters.values():
            declared = f"  [{param.range_text}]" if param.range_text else ""
            print(f"  {param.name}: {param.type_name} = {param.default!r}  {param.help}{declared}")
        print(f"  (set by the runner: {', '.join(nbs.RUNNER_PARAMETERS)})")
    return 0


def _results_root(path: Path) -> Path:
    """``--results-dir`` as a folder (created when absent); a file there is a user error."""
    if path.exists() and not path.is_dir():
        raise nbs.NotebookError(f"--results-dir {path} is a file; expected a folder (or a path to create one)")
    return path


def _chosen_profile(args: argparse.Namespace) -> Profile:
    if args.profile_file is not None:
        return load_profile_file(args.profile_file)
    return load_profile(args.profile or "default")


def _summary(results: list[Any]) -> str:
    lines = [f"{'notebook':<32} {'status':<7} {'wall s':>8}  outputs"]
    for r in results:
        written = f"{len(r.outputs)} files in {r.output_dir}" if r.status == "ok" else r.error
        lines.append(f"{r.notebook:<32} {r.status:<7} {r.wall_s:>8.1f}  {written}")
        if r.status != "ok":
            kept = r.failed_copy or "no executed copy (failed before the first cell)"
            lines.append(f"{'':<32} executed copy kept at {kept}")
    return "\n".join(lines)


def cmd_execute(args: argparse.Namespace, specs: list[nbs.NotebookSpec], overrides: list[tuple[str, str]],
                all_specs: list[nbs.NotebookSpec]) -> int:
    """Validate everything (profile, parameters, folders), take the notebooks' locks (refused at once when
    another run holds one), then run ``specs`` in order and rebuild the report."""
    from graspsr_lib.runner.execute import DataRoles, notebook_locks, prepare, results_folder

    results_root = _results_root(args.results_dir)
    profile = _chosen_profile(args)
    check_profile(profile, all_specs)
    roles = DataRoles.resolve(args.data_dir, args.reference_dir, args.no_reference)
    planned = []
    for spec in specs:
        raw = {name: parse_cli_value(value, spec.parameters[name].type_name if name in spec.parameters else None)
               for name, value in overrides}
        planned.append((spec, prepare(spec, profile, raw)))
    results_name = f"{profile.name}-dry" if args.dry_run else profile.name
    profile_dir = results_folder(results_root, results_name)
    with notebook_locks(profile_dir, [spec.name for spec, _ in planned]):
        return _execute_planned(args, profile, roles, planned, results_root, results_name, all_specs)


def _execute_planned(args: argparse.Namespace, profile: Profile, roles: Any, planned: list, results_root: Path,
                     results_name: str, all_specs: list[nbs.NotebookSpec]) -> int:
    from tqdm import tqdm

    from graspsr_lib.report.build import write_report
    from graspsr_lib.runner.execute import run_notebook

    print(f"profile {profile.name}: {profile.description}", flush=True)
    print(f"sources: {roles.data_dir} ({roles.data_dir_origin}); "
          f"reference subsets: {roles.reference_dir or 'absent'} ({roles.reference_dir_origin})", flush=True)
    results = []
    bar = tqdm(planned, desc="notebooks", unit="nb", file=sys.stderr, mininterval=5)
    try:
        for spec, parameters in bar:
            bar.set_postfix_str(spec.name)
            result = run_notebook(spec, profile, parameters, roles, results_root=results_root,
                                  dry_run=args.dry_run, results_name=results_name, lock=False)
            results.append(result)
            tqdm.write(f"{spec.name}: {result.status} in {result.wall_s:.1f} s", file=sys.stderr)
    finally:
        bar.close()
    report = write_report(results_name, results_root / results_name, [s.name for s in all_specs])
    print(_summary(results))
    print(f"report: {report}")
    print(f"report: {report.with_suffix('.html')}")
    return 0 if all(r.status == "ok" for r in results) else 1


def cmd_report(profile: str, results_dir: Path, notebooks_dir: Path) -> int:
    """Rebuild the report of an existing results folder (recovering interrupted folder swaps first)."""
    from graspsr_lib.report.build import write_report

    check_profile_name(profile)
    profile_dir = _results_root(results_dir) / profile
    if not profile_dir.is_dir():
        known = profile.removesuffix("-dry") in available_profiles()
        hint = (f"run `graspsr reproduce --profile {profile.removesuffix('-dry')}` first" if known
                else f"no profile of that name either (profiles: {', '.join(available_profiles())})")
        raise nbs.NotebookError(f"no results folder {profile_dir} for profile {profile!r}: {hint}")
    specs = nbs.discover(notebooks_dir)
    report = write_report(profile, profile_dir, [s.name for s in specs])
    print(report)
    print(report.with_suffix(".html"))
    return 0


def cmd_data_build(size: str, workers: int) -> int:
    """Build the rendered Cornell-format dataset of ``size`` and print its root."""
    from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset

    print(build_rendered_dataset(RenderedDatasetParams.named(size), workers=workers))
    return 0


def _size_text(size_bytes: int) -> str:
    size = float(size_bytes)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    raise AssertionError("unreachable")


def _age_text(seconds: float) -> str:
    for unit, length in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= length:
            return f"{seconds / length:.0f} {unit}"
    return f"{max(seconds, 0):.0f} s"


def _entry_by_prefix(entries: list[Any], prefix: str) -> Any:
    matches = [e for e in entries if e.digest.startswith(prefix.lower()) or e.folder.name.startswith(prefix.lower())]
    if not prefix or not matches:
        raise nbs.NotebookError(f"cache: no entry whose digest starts with {prefix!r} "
                                f"(see `graspsr cache ls`)")
    if len({e.folder for e in matches}) > 1:
        raise nbs.NotebookError(f"cache: digest prefix {prefix!r} matches {len(matches)} entries "
                                f"({', '.join(f'{e.kind}/{e.folder.name}' for e in matches)}); give more digits")
    return matches[0]


def cmd_cache_ls(diff: list[str] | None) -> int:
    """Print the cache's entries, or (``diff``) where the key inputs of two entries differ."""
    from graspsr_lib.common.cache import key_differences, list_entries

    entries = list_entries()
    if diff is not None:
        first, second = (_entry_by_prefix(entries, prefix) for prefix in diff)
        differences = key_differences(first.record.get("inputs", {}), second.record.get("inputs", {}))
        print(f"A: {first.kind}/{first.folder.name}\nB: {second.kind}/{second.folder.name}")
        if not differences:
            print("the key inputs are identical")
        for where in differences:
            print(f"  differs: {where}")
        return 0
    if not entries:
        print(f"the cache {paths.cache_dir()} holds no entries")
        return 0
    now = time.time()
    print(f"cache {paths.cache_dir()}")
    print(f"{'kind':<28} {'digest':<16} {'size':>9} {'age':>7}  status")
    for entry in entries:
        status = "current" if not entry.stale else "stale: " + "; ".join(entry.stale)
        age = now - (entry.folder / "key.json").stat().st_mtime
        print(f"{entry.kind:<28} {entry.digest[:16]:<16} {_size_text(entry.size_bytes):>9} "
              f"{_age_text(age):>7}  {status}")
    return 0


def cmd_cache_prune(dry_run: bool) -> int:
    """Remove (or with ``dry_run`` list) the entries the current code cannot produce."""
    from graspsr_lib.common.cache import prune

    removed = prune(dry_run=dry_run)
    verb = "would remove" if dry_run else "removed"
    for entry in removed:
        print(f"{verb} {entry.kind}/{entry.folder.name} ({_size_text(entry.size_bytes)}): {'; '.join(entry.stale)}")
    total = sum(e.size_bytes for e in removed)
    print(f"{verb} {len(removed)} stale entries, {_size_text(total)}")
    return 0


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "list":
        return cmd_list(args.notebooks_dir)
    if args.command == "run":
        all_specs = nbs.discover(args.notebooks_dir)
        return cmd_execute(args, [nbs.find(args.notebook, args.notebooks_dir)], args.parameter, all_specs)
    if args.command == "reproduce":
        all_specs = nbs.discover(args.notebooks_dir)
        specs = [s for s in all_specs if args.only is None or fnmatch.fnmatch(s.name, args.only)]
        if not specs:
            raise nbs.NotebookError(f"--only {args.only!r} matches no notebook")
        return cmd_execute(args, specs, [], all_specs)
    if args.command == "data":
        return cmd_data_build(args.size, args.workers)
    if args.command == "upscale":
        from graspsr_lib.sr.upscale import run_upscale

        return run_upscale(args)
    if args.command == "detect":
        from graspsr_lib.grasp.detect import run_detect

        return run_detect(args)
    if args.command == "calibrate":
        from graspsr_lib.robot.calibrated_detect import run_calibrate

        return run_calibrate(args)
    if args.command == "export":
        if args.what == "detector":
            from graspsr_lib.grasp.export import run_export_detector

            return run_export_detector(args)
        from graspsr_lib.sr.export import run_export_sr

        return run_export_sr(args)
    if args.command == "train":
        if args.target == "detector":
            from graspsr_lib.grasp.train_command import run_train_detector

            return run_train_detector(args)
        from graspsr_lib.sr.train_command import run_train_sr

        return run_train_sr(args)
    if args.command == "cache":
        if args.cache_command == "ls":
            return cmd_cache_ls(args.diff)
        return cmd_cache_prune(args.dry_run)
    return cmd_report(args.profile, args.results_dir, args.notebooks_dir)


def _error_text(error: BaseException) -> str:
    """One line for a user error; an ``OSError`` without its raw errno prefix."""
    if isinstance(error, OSError) and error.strerror and not isinstance(error, LockHeld):
        where = f"{error.filename}: " if error.filename else ""
        return f"{where}{error.strerror[0].lower()}{error.strerror[1:]}"
    return str(error)


def main(argv: list[str] | None = None) -> int:
    """Run the ``graspsr`` command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return _dispatch(args)
    except USER_ERRORS as error:
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"graspsr: error: {_error_text(error)}", file=sys.stderr)
        return USER_ERROR_STATUS
    except KeyboardInterrupt:
        print("graspsr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
