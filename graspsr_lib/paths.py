"""Repository paths and data sources: the one place that resolves where things live.

Two data roles (see ``data/README.md``):

* **sources**: complete real datasets under ``data/`` (or ``--data-dir`` / ``GRASPSR_DATA_DIR``),
  used for training and evaluation when present; embedded defaults otherwise.
* **reference subsets**: small real sets at ``../shared/data`` (or ``--reference-dir`` /
  ``GRASPSR_REFERENCE_DIR``), used only for real-data checks and tests.

Nothing else in the library builds paths from ``__file__`` or the working directory.
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT: Path = Path(__file__).resolve().parent.parent
NOTEBOOKS_DIR: Path = REPO_ROOT / "notebooks"
PROFILES_DIR: Path = NOTEBOOKS_DIR / "profiles"
RESULTS_DIR: Path = REPO_ROOT / "results"
DEFAULT_DATA_DIR: Path = REPO_ROOT / "data"
DEFAULT_REFERENCE_DIR: Path = REPO_ROOT.parent / "shared" / "data"
THESIS_PATH: Path = REPO_ROOT.parent / "shared" / "paper" / "thesis.md"

DATA_DIR_ENV = "GRASPSR_DATA_DIR"
REFERENCE_DIR_ENV = "GRASPSR_REFERENCE_DIR"
CACHE_DIR_ENV = "GRASPSR_CACHE_DIR"


class PathSettingError(FileNotFoundError):
    """A folder named by a parameter or an environment variable is missing, is not a folder, or cannot be
    created. The message names the parameter or variable, the path and what was expected.

    A subclass of ``FileNotFoundError`` so that callers that already handle a missing folder (the CLI
    prints such errors as ``graspsr: error: ...`` with exit status 2) handle this one too.
    """


def _chosen_dir(override: str | os.PathLike[str] | None, env: str, what: str, expected: str) -> Path | None:
    """``override``, else ``$env``, as an existing folder (``None`` when neither is set)."""
    chosen = override or os.environ.get(env)
    if not chosen:
        return None
    source = what if override else f"${env}"
    path = Path(chosen).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise PathSettingError(f"{source} {path} is a file, not a folder: expected a folder holding {expected} "
                               "(see data/README.md)")
    if not path.is_dir():
        raise PathSettingError(f"{what} {path} ({source}) does not exist: expected a folder holding {expected} "
                               "(see data/README.md)")
    return path


def data_dir(override: str | os.PathLike[str] | None = None) -> Path:
    """Folder holding complete real datasets (the *sources* role).

    Precedence: ``override`` (a non-empty parameter), then ``$GRASPSR_DATA_DIR``, then ``data/``.
    An explicitly given folder that does not exist is an error; the default may be empty.
    """
    return _chosen_dir(override, DATA_DIR_ENV, "data-dir", "real datasets in their official layouts") or DEFAULT_DATA_DIR


#: Folder-name patterns of the real datasets a data-dir may hold (see data/README.md).
DATASET_PATTERNS: dict[str, tuple[str, ...]] = {
    "Cornell": ("cornell", "[0-9][0-9]"),
    "DIV2K / NTIRE 2018": ("DIV2K", "div2k", "DIV2K_*"),
    "benchmark sets": ("benchmark",),
}


def datasets_in(folder: Path) -> list[str]:
    """Names of the real datasets whose top-level folders ``folder`` holds (by :data:`DATASET_PATTERNS`)."""
    return [name for name, patterns in DATASET_PATTERNS.items()
            if any(p.is_dir() for pattern in patterns for p in folder.glob(pattern))]


def reference_dir(override: str | os.PathLike[str] | None = None) -> Path | None:
    """Folder of small real reference subsets, or ``None`` when absent.

    Precedence: ``override``, then ``$GRASPSR_REFERENCE_DIR``, then ``../shared/data``.
    An explicitly given folder that does not exist is an error; an absent default is ``None``.
    """
    chosen = _chosen_dir(override, REFERENCE_DIR_ENV, "reference-dir", "cornell/ and sr/ like ../shared/data")
    if chosen is not None:
        return chosen
    return DEFAULT_REFERENCE_DIR if DEFAULT_REFERENCE_DIR.is_dir() else None


def _cache_root() -> Path:
    """Where the cache folder is (``$GRASPSR_CACHE_DIR`` or ``data/cache``), resolved; nothing created or checked."""
    chosen = os.environ.get(CACHE_DIR_ENV)
    return Path(chosen).expanduser().resolve() if chosen else DEFAULT_DATA_DIR / "cache"


def cache_dir() -> Path:
    """Folder for caches (trained models, rendered datasets): ``$GRASPSR_CACHE_DIR`` or ``data/cache``.

    The folder is created when absent.

    Raises:
        PathSettingError: the path exists but is not a folder, or it cannot be created (a parent is a
            file, no permission); the message names ``$GRASPSR_CACHE_DIR`` (or ``data/cache``) and the path.
    """
    path = _cache_root()
    source = f"${CACHE_DIR_ENV}" if os.environ.get(CACHE_DIR_ENV) else "the default cache folder (data/cache)"
    if path.exists() and not path.is_dir():
        raise PathSettingError(f"{source} {path} is a file, not a folder: expected a folder for trained models "
                               f"and rendered datasets (set {CACHE_DIR_ENV} to a folder, or unset it for "
                               "data/cache)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise PathSettingError(f"{source} {path} cannot be created ({error.strerror or error}): expected a "
                               f"folder this user can write (set {CACHE_DIR_ENV} to one)") from None
    return path


def results_dir(profile: str) -> Path:
    """``results/<profile>/``: the committed outputs of one profile."""
    return RESULTS_DIR / profile


#: Prefix of :func:`display_path` for a path inside the cache folder.
CACHE_PREFIX = "cache:"
#: Prefix of :func:`display_path` for a path outside the repository, its parent folder and the cache.
OUTSIDE_PREFIX = "<outside>/"


def _relative(path: Path, base: Path) -> str | None:
    try:
        return path.relative_to(base).as_posix()
    except ValueError:
        return None


def _parent_is_usable() -> bool:
    """Whether the repository's parent folder may be shown as ``../`` (not when it is the file-system root,
    where every absolute path would be "relative" to it)."""
    return REPO_ROOT.parent != Path(REPO_ROOT.anchor)


def _near_repository(resolved: Path) -> str | None:
    """``resolved`` relative to the repository, or as ``../<path>`` inside its parent folder, else ``None``."""
    in_repo = _relative(resolved, REPO_ROOT)
    if in_repo is not None:
        return in_repo
    if _parent_is_usable():
        in_parent = _relative(resolved, REPO_ROOT.parent)
        if in_parent is not None:
            return "../" + in_parent
    return None


def display_path(path: os.PathLike[str] | str) -> str:
    """``path`` as it is written to results/: never an absolute or machine-specific path.

    Forms, first match wins:

    * inside the cache folder (:func:`cache_dir`, wherever it is): ``cache:<path under the cache>``,
      e.g. ``cache:rendered_cornell/d61910086eaf`` (the entry's kind and key, the same on every machine);
    * inside the repository: the repository-relative path (``results/default/01_datasets``);
    * inside the repository's parent folder: ``../<path>`` (``../shared/data``, the reference subsets);
    * inside ``$GRASPSR_DATA_DIR`` / ``$GRASPSR_REFERENCE_DIR`` (when set):
      ``data-dir:<path under it>`` / ``reference-dir:<path under it>``;
    * anywhere else: ``<outside>/<file name>`` (only the last component is kept).

    For records and messages only: use :func:`kernel_path` for a path a process must open.
    """
    resolved = Path(path).expanduser().resolve()
    in_cache = _relative(resolved, _cache_root())
    if in_cache is not None:
        return CACHE_PREFIX + in_cache
    near = _near_repository(resolved)
    if near is not None:
        return near
    for env, prefix in ((DATA_DIR_ENV, "data-dir:"), (REFERENCE_DIR_ENV, "reference-dir:")):
        chosen = os.environ.get(env)
        inside = _relative(resolved, Path(chosen).expanduser().resolve()) if chosen else None
        if inside is not None:
            return prefix + inside
    return OUTSIDE_PREFIX + resolved.name


def kernel_path(path: os.PathLike[str] | str) -> str:
    """``path`` as a process whose working directory is the repository root can open it (a notebook kernel).

    Relative to the repository when inside it (``results/default/.staging/01_datasets``), ``../<path>``
    inside its parent folder, else absolute. Not for records: see :func:`display_path`.
    """
    resolved = Path(path).expanduser().resolve()
    near = _near_repository(resolved)
    return near if near is not None else str(resolved)
