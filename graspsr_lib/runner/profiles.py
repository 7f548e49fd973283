"""Profiles (``notebooks/profiles/<name>.yaml``) and the validation of every parameter value.

A profile file::

    description: what this profile is for
    notebooks:
      01_datasets:
        n_cornell_panels: 6

``--profile NAME`` takes a name only (``[a-z0-9_-]+``, a file of ``notebooks/profiles/``);
``--profile-file PATH`` reads an explicit file whose name is its stem. Results always go to
``<results-dir>/<name>/``. Duplicate keys anywhere in a profile are refused (naming file, line and key).
Every value is checked against the notebook's declared parameters (type, finiteness, declared range)
before any kernel starts.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from graspsr_lib import paths
from graspsr_lib.runner.notebooks import RUNNER_PARAMETERS, NotebookError, NotebookSpec, check_value, find

PROFILE_KEYS = ("description", "notebooks")
PROFILE_NAME = re.compile(r"^[a-z0-9_-]+$")


@dataclass(frozen=True)
class Profile:
    """A named set of parameter values per notebook (``path``: the file it was read from, if any)."""

    name: str
    description: str
    notebooks: dict[str, dict[str, Any]] = field(default_factory=dict)
    path: Path | None = None


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that refuses a mapping holding the same key twice."""

    file_name = "<profile>"

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the base class reports it
                continue
            if first is not None:
                raise NotebookError(f"{self.file_name}: line {line}: duplicate key {key!r} "
                                    f"(first given on line {first}); each key may appear once")
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def load_yaml_unique(text: str, file_name: str) -> Any:
    """Parse YAML ``text`` safely, refusing duplicate mapping keys (errors name ``file_name``)."""
    loader = _UniqueKeyLoader(text)
    loader.file_name = file_name
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def available_profiles(profiles_dir: Path = paths.PROFILES_DIR) -> list[str]:
    """Names of the profiles in ``profiles_dir``."""
    return sorted(p.stem for p in Path(profiles_dir).glob("*.yaml"))


def check_profile_name(name: str, *, origin: str = "--profile") -> str:
    """``name`` if it is a profile name (``[a-z0-9_-]+``); a path is refused pointing to ``--profile-file``."""
    if PROFILE_NAME.match(name):
        return name
    if "/" in name or "\\" in name or name.endswith((".yaml", ".yml")) or name.startswith("."):
        raise NotebookError(f"{origin} {name!r} looks like a path: --profile takes a profile name "
                            f"(a file of {paths.display_path(paths.PROFILES_DIR)}/); "
                            "use --profile-file PATH for a profile file elsewhere")
    raise NotebookError(f"{origin} {name!r}: a profile name may hold only lower-case letters, digits, "
                        "'_' and '-'")


def load_profile(name: str, profiles_dir: Path = paths.PROFILES_DIR) -> Profile:
    """Read ``<profiles_dir>/<name>.yaml`` (``name`` must be a profile name, not a path)."""
    check_profile_name(name)
    path = Path(profiles_dir) / f"{name}.yaml"
    if not path.is_file():
        raise NotebookError(f"unknown profile {name!r}: no {path}; available: {available_profiles(profiles_dir)}")
    return _read_profile(path, name)


def load_profile_file(path: Path, profiles_dir: Path = paths.PROFILES_DIR) -> Profile:
    """Read the explicit profile file ``path``; its name (the file stem) must be a profile name, and not
    the name of another file of ``profiles_dir`` (its results would mix with that profile's)."""
    path = Path(path)
    if not path.is_file():
        raise NotebookError(f"--profile-file {path}: no such file (expected a profile YAML file)")
    name = check_profile_name(path.stem, origin=f"--profile-file {path}: name")
    shipped = Path(profiles_dir) / f"{name}.yaml"
    if shipped.is_file() and shipped.resolve() != path.resolve():
        raise NotebookError(f"--profile-file {path}: its name {name!r} is that of the profile {shipped}, and its "
                            f"results would go to the same results/{name}/ folder; rename the file "
                            f"(or use --profile {name})")
    return _read_profile(path, name)


def _read_profile(path: Path, name: str) -> Profile:
    try:
        data = load_yaml_unique(path.read_text(), str(path)) or {}
    except yaml.YAMLError as exc:
        raise NotebookError(f"{path}: not valid YAML ({exc})") from None
    except UnicodeDecodeError:
        raise NotebookError(f"{path}: not a UTF-8 text file") from None
    if not isinstance(data, dict):
        raise NotebookError(f"{path}: expected a mapping with keys {PROFILE_KEYS}")
    unknown = sorted(str(k) for k in set(data) - set(PROFILE_KEYS))
    if unknown:
        raise NotebookError(f"{path}: unknown keys {unknown}; expected {PROFILE_KEYS}")
    notebooks = data.get("notebooks") or {}
    if not isinstance(notebooks, dict) or not all(isinstance(v, dict) for v in notebooks.values()):
        raise NotebookError(f"{path}: 'notebooks' must map notebook names to parameter mappings")
    return Profile(name, str(data.get("description", "")), {str(k): dict(v) for k, v in notebooks.items()},
                   path)


def check_profile(profile: Profile, specs: list[NotebookSpec]) -> None:
    """Every notebook the profile names exists and every value it sets is a declared, valid parameter."""
    names = {s.name: s for s in specs}
    for notebook in profile.notebooks:
        if notebook not in names:
            raise NotebookError(f"profile {profile.name!r} names unknown notebook {notebook!r}; "
                                f"notebooks: {sorted(names)}")
        resolve_parameters(names[notebook], profile, {})


def resolve_parameters(spec: NotebookSpec, profile: Profile, overrides: dict[str, Any]) -> dict[str, Any]:
    """Declared defaults, then the profile's values, then ``overrides`` (``-p``), all validated.

    Raises :class:`NotebookError` naming the notebook and parameter for an unknown name, a runner-set
    name, a value of the wrong type, a non-finite float or a value outside the declared range.
    """
    resolved = {k: p.default for k, p in spec.user_parameters.items()}
    for origin, values in ((f"profile {profile.name!r}", profile.notebooks.get(spec.name, {})),
                           ("-p", overrides)):
        for name, value in values.items():
            where = f"notebook {spec.name} ({origin})"
            if name in RUNNER_PARAMETERS:
                raise NotebookError(f"{where}: parameter {name!r} is set by the runner "
                                    "(use --profile, --data-dir, --reference-dir or --dry-run)")
            if name not in spec.user_parameters:
                raise NotebookError(f"{where}: unknown parameter {name!r}; "
                                    f"declared: {sorted(spec.user_parameters)}")
            resolved[name] = check_value(spec.parameters[name], value, where=where)
    return resolved


def parse_cli_value(text: str, type_name: str | None) -> Any:
    """A ``-p NAME VALUE`` value: kept as text for a ``str`` parameter, else read as YAML
    (``3`` -> int, ``0.5`` -> float, ``true`` -> bool, ``[1, 2]`` -> list). ``nan`` and ``inf`` are read
    as the floats they name, so that the validation refuses them with a clear message."""
    if type_name == "str":
        return text
    if type_name == "float":
        try:
            return float(text)
        except ValueError:
            pass
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str) and value.strip().lower().lstrip("+-") in ("nan", "inf", "infinity"):
        return float(value)
    return value


def notebook_parameters(notebook: str, profile: str, *, notebooks_dir: Path = paths.NOTEBOOKS_DIR,
                        profiles_dir: Path = paths.PROFILES_DIR) -> dict[str, Any]:
    """The parameter values ``notebook`` runs with under the profile named ``profile`` (its declared
    defaults, then the profile's values, validated; no ``-p`` overrides), e.g. for another notebook that
    must find that notebook's models in the cache. :class:`NotebookError` for an unknown notebook or profile
    (a ``--profile-file`` profile is not found by its name)."""
    return resolve_parameters(find(notebook, notebooks_dir), load_profile(profile, profiles_dir), {})
