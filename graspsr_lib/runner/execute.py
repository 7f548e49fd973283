"""Execute notebooks with papermill into a staging folder; publish results only on success.

Layout under ``<results-dir>/<results name>/``:

* ``<notebook>/``: tables, figures, provenance, ``manifest.json`` (replaced as a whole on success);
* ``notebooks/<notebook>.ipynb``: the executed copy of the last successful run;
* ``failed/<notebook>.ipynb``: the executed copy of a failed run (the failure report);
* ``.staging/<notebook>.<pid>/``: work in progress of one run, never read by anything else;
* ``.locks/<notebook>.lock``: held by the one run of that notebook (a second run is refused at once,
  naming the holder's pid; the lock dies with its process, however it dies).

papermill and nbformat are imported inside the functions that run notebooks (they are slow to import).
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text, recover_folder, replace_folder
from graspsr_lib.common.locks import file_lock
from graspsr_lib.report.layout import LOCKS_FOLDER, notebook_lock_path
from graspsr_lib.paths import display_path
from graspsr_lib.runner.notebooks import NotebookError, NotebookSpec
from graspsr_lib.runner.profiles import Profile, resolve_parameters

STAGING_FOLDER = ".staging"
KERNEL_NAME = "python3"
KERNEL_START_TIMEOUT_S = 300


@dataclass(frozen=True)
class DataRoles:
    """Where the two data roles point for a run (recorded with every result)."""

    data_dir: Path
    data_dir_origin: str
    reference_dir: Path | None
    reference_dir_origin: str

    @classmethod
    def resolve(cls, data_dir: str | None, reference_dir: str | None, no_reference: bool) -> "DataRoles":
        """Resolve ``--data-dir`` / ``--reference-dir`` / ``--no-reference`` against the environment."""
        data_origin = "--data-dir" if data_dir else (f"${paths.DATA_DIR_ENV}" if os.environ.get(
            paths.DATA_DIR_ENV) else "default (data/)")
        resolved = paths.data_dir(data_dir)
        if data_origin != "default (data/)" and not paths.datasets_in(resolved):
            raise FileNotFoundError(
                f"data-dir {resolved} ({data_origin}) holds none of the expected dataset folders "
                f"{ {k: list(v) for k, v in paths.DATASET_PATTERNS.items()} } (see data/README.md)")
        if no_reference:
            return cls(resolved, data_origin, None, "--no-reference")
        ref_origin = "--reference-dir" if reference_dir else (f"${paths.REFERENCE_DIR_ENV}" if os.environ.get(
            paths.REFERENCE_DIR_ENV) else "default (../shared/data)")
        return cls(resolved, data_origin, paths.reference_dir(reference_dir), ref_origin)

    def as_record(self) -> dict[str, Any]:
        return {"data_dir": display_path(self.data_dir), "data_dir_origin": self.data_dir_origin,
                "reference_dir": display_path(self.reference_dir) if self.reference_dir else None,
                "reference_dir_origin": self.reference_dir_origin}


@dataclass
class RunResult:
    """Outcome of one notebook execution."""

    notebook: str
    status: str  # "ok" or "failed"
    wall_s: float
    outputs: list[str] = field(default_factory=list)
    output_dir: Path | None = None
    error: str | None = None
    failed_copy: Path | None = None


def prepare(spec: NotebookSpec, profile: Profile, overrides: dict[str, Any]) -> dict[str, Any]:
    """Resolved, validated user parameters (raises :class:`NotebookError` before any kernel starts)."""
    return resolve_parameters(spec, profile, overrides)


def _error_text(exc: BaseException) -> str:
    from papermill.exceptions import PapermillExecutionError

    if isinstance(exc, PapermillExecutionError):
        return f"cell {exc.cell_index} (execution count {exc.exec_count}): {exc.ename}: {exc.evalue}"
    return f"{type(exc).__name__}: {exc}"


def _publish_executed(executed: Path, destination: Path) -> None:
    """Move an executed notebook to ``destination`` with papermill's paths made repository-relative."""
    import nbformat

    notebook = nbformat.read(executed, as_version=4)
    meta = notebook.metadata.get("papermill", {})
    for key in ("input_path", "output_path"):
        if meta.get(key):
            meta[key] = display_path(meta[key])
    atomic_write_text(destination, nbformat.writes(notebook) + "\n")
    executed.unlink()


def _clear_staging(profile_dir: Path, notebook: str) -> None:
    """Remove what killed runs of ``notebook`` left in ``.staging`` (call only while holding its lock)."""
    staging_root = profile_dir / STAGING_FOLDER
    for leftover in staging_root.glob(f"{notebook}.*"):
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)


@contextmanager
def notebook_locks(profile_dir: Path, notebooks: list[str]) -> Iterator[None]:
    """Hold the locks of ``notebooks`` in ``profile_dir`` (taken in order, none waited for).

    Raises :class:`graspsr_lib.common.locks.LockHeld` naming the notebook, the results folder and the
    holder's pid when another run holds one (the locks already taken are released).
    """
    with ExitStack() as stack:
        for notebook in notebooks:
            stack.enter_context(file_lock(notebook_lock_path(profile_dir, notebook), wait=False,
                                          what=f"notebook {notebook} in results folder {profile_dir}"))
        yield


def results_folder(results_root: Path, results_name: str) -> Path:
    """``<results_root>/<results_name>``; a file in either place is a :class:`NotebookError`."""
    for folder in (Path(results_root), Path(results_root) / results_name):
        if folder.exists() and not folder.is_dir():
            raise NotebookError(f"results folder {folder} is a file, not a folder")
    return Path(results_root) / results_name


PAPERMILL_FALSE_ALARMS: tuple[str, ...] = ("Passed unknown parameter: ", "Unable to parse line ")
"""Starts of papermill warnings that :func:`quiet_papermill_inference` drops: papermill 2.7 skips every
parameter line holding more than one ``=``, and our range notes (``[>= 0]``) hold one, so it warns that
the parameters it was passed are unknown; it injects them all the same, and
:func:`graspsr_lib.runner.profiles.resolve_parameters` has already checked every name and value."""
PAPERMILL_LOGGERS: tuple[str, ...] = ("papermill", "papermill.translators")


class _DropFalseAlarms(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(PAPERMILL_FALSE_ALARMS)


@contextmanager
def quiet_papermill_inference() -> Iterator[None]:
    """Drop papermill's parameter-inference warnings (:data:`PAPERMILL_FALSE_ALARMS`) while inside."""
    drop = _DropFalseAlarms()
    loggers = [logging.getLogger(name) for name in PAPERMILL_LOGGERS]
    for logger in loggers:
        logger.addFilter(drop)
    try:
        yield
    finally:
        for logger in loggers:
            logger.removeFilter(drop)


@contextmanager
def _kernel_environment(roles: DataRoles) -> Iterator[None]:
    """``$GRASPSR_DATA_DIR`` / ``$GRASPSR_REFERENCE_DIR`` set to the run's folders while its kernel runs.

    The kernel inherits them, so :func:`paths.display_path` records files of a data or reference folder
    outside the repository as ``data-dir:<path>`` / ``reference-dir:<path>`` (distinct names), not as
    ``<outside>/<file name>``; with ``--no-reference`` the reference variable is unset. The runner's own
    environment is restored afterwards.
    """
    chosen = {paths.DATA_DIR_ENV: roles.data_dir, paths.REFERENCE_DIR_ENV: roles.reference_dir}
    saved = {name: os.environ.get(name) for name in chosen}
    try:
        for name, folder in chosen.items():
            if folder is None:  # --no-reference: the kernel must not find one through the environment
                os.environ.pop(name, None)
            else:
                os.environ[name] = str(folder)
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _profile_file_record(profile: Profile) -> dict[str, str] | None:
    """Where the profile's values came from: its file (display path) and the file's sha256."""
    from graspsr_lib.common.provenance import sha256_file

    if profile.path is None:
        return None
    return {"path": display_path(profile.path), "sha256": sha256_file(Path(profile.path))}


def load_average() -> list[float] | None:
    """The machine's 1-, 5- and 15-minute load averages (runnable processes, :func:`os.getloadavg`), rounded
    to 2 decimals, or None where the platform has none. run.json records them at the start and the end of
    a run, so that a wall time can be read against what else was running (2 cores: a load above 2 means
    the run shared them)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def run_notebook(spec: NotebookSpec, profile: Profile, user_parameters: dict[str, Any], roles: DataRoles,
                 *, results_root: Path = paths.RESULTS_DIR, dry_run: bool = False,
                 results_name: str | None = None, progress_bar: bool | None = None,
                 lock: bool = True) -> RunResult:
    """Execute ``spec`` with validated ``user_parameters``; publish to ``<results_root>/<name>/`` on success.

    ``results_name`` (default: the profile name, ``<profile>-dry`` for a dry run) names the results folder.
    The whole run holds the notebook's lock (:func:`notebook_lock_path`; ``lock=False`` when the caller
    already holds it through :func:`notebook_locks`); when another run holds it,
    :class:`graspsr_lib.common.locks.LockHeld` is raised before anything is touched.
    """
    name = results_name or (f"{profile.name}-dry" if dry_run else profile.name)
    profile_dir = results_folder(results_root, name)
    if not lock:
        return _run_locked(spec, profile, user_parameters, roles, profile_dir, dry_run, progress_bar)
    with notebook_locks(profile_dir, [spec.name]):
        return _run_locked(spec, profile, user_parameters, roles, profile_dir, dry_run, progress_bar)


def _run_locked(spec: NotebookSpec, profile: Profile, user_parameters: dict[str, Any], roles: DataRoles,
                profile_dir: Path, dry_run: bool, progress_bar: bool | None) -> RunResult:
    import papermill

    from graspsr_lib.common.provenance import git_state, machine, package_versions
    from graspsr_lib.report.layout import FAILED_FOLDER
    from graspsr_lib.report.run import MANIFEST_FILE, RUN_FILE

    recover_folder(profile_dir / spec.name)
    _clear_staging(profile_dir, spec.name)
    staging = profile_dir / STAGING_FOLDER / f"{spec.name}.{os.getpid()}"
    staging.mkdir(parents=True)
    failed_copy = profile_dir / FAILED_FOLDER / f"{spec.name}.ipynb"
    failed_copy.unlink(missing_ok=True)
    # Paths go to the kernel relative to the repository root (its working directory) where they can be,
    # so that executed notebooks of the default folders hold no machine-specific paths; run.json holds
    # only display paths (repository-relative, ``cache:...`` or ``<outside>/<name>``).
    parameters = {**user_parameters, "profile": profile.name, "output_dir": paths.kernel_path(staging),
                  "data_dir": paths.kernel_path(roles.data_dir),
                  "reference_dir": paths.kernel_path(roles.reference_dir) if roles.reference_dir else "",
                  "dry_run": dry_run}
    recorded = {**parameters, "output_dir": display_path(profile_dir / spec.name),
                "data_dir": display_path(roles.data_dir),
                "reference_dir": display_path(roles.reference_dir) if roles.reference_dir else ""}
    atomic_write_text(staging / RUN_FILE, json.dumps({
        "notebook": spec.name, "profile": profile.name, "dry_run": dry_run,
        "parameters": recorded, "data_roles": roles.as_record()}, indent=2, sort_keys=True) + "\n")
    executed = staging / f"{spec.name}.ipynb"
    load_at_start = load_average()
    started = time.perf_counter()
    try:
        with _kernel_environment(roles), quiet_papermill_inference():
            papermill.execute_notebook(
                str(spec.path), str(executed), parameters=parameters, kernel_name=KERNEL_NAME,
                cwd=str(paths.REPO_ROOT), progress_bar=sys.stderr.isatty() if progress_bar is None else progress_bar,
                start_timeout=KERNEL_START_TIMEOUT_S, request_save_on_cell_execute=True)
        if not (staging / MANIFEST_FILE).is_file():
            raise NotebookError(f"{spec.name} finished without writing {MANIFEST_FILE} (it must call run.finish())")
    except (Exception, KeyboardInterrupt) as exc:
        wall = time.perf_counter() - started
        if executed.is_file():
            failed_copy.parent.mkdir(parents=True, exist_ok=True)
            _publish_executed(executed, failed_copy)
        shutil.rmtree(staging, ignore_errors=True)
        if isinstance(exc, KeyboardInterrupt):
            raise
        return RunResult(spec.name, "failed", wall, error=_error_text(exc),
                         failed_copy=failed_copy if failed_copy.is_file() else None)
    wall = time.perf_counter() - started
    atomic_write_text(staging / "run.json", json.dumps({
        "notebook": spec.name, "profile": profile.name, "dry_run": dry_run, "status": "ok",
        "wall_time_s": round(wall, 3), "load_average": {"start": load_at_start, "end": load_average()},
        "parameters": recorded, "data_roles": roles.as_record(), "profile_file": _profile_file_record(profile),
        "git": git_state(), "packages": package_versions(), "machine": machine()},
        indent=2, sort_keys=True) + "\n")
    (staging / RUN_FILE).unlink()
    executed_kept = staging.with_name(f"{staging.name}.executed.ipynb")
    os.replace(executed, executed_kept)
    target = profile_dir / spec.name
    replace_folder(staging, target)
    notebooks_dir = profile_dir / "notebooks"
    notebooks_dir.mkdir(parents=True, exist_ok=True)
    _publish_executed(executed_kept, notebooks_dir / f"{spec.name}.ipynb")
    manifest = json.loads((target / MANIFEST_FILE).read_text())
    outputs = [f for o in manifest["outputs"] for f in o["files"]]
    return RunResult(spec.name, "ok", wall, outputs=outputs, output_dir=target)
