"""The one model cache: every trained artefact (detectors, baselines, SR modules and chains, rendered
datasets) is stored under a key that hashes everything that decides it.

A key (:class:`CacheKey`) hashes, as canonical JSON:

* ``kind``: what the artefact is (``"detector"``, ``"baseline/multigrasp"``, ``"sr_module"``, ...);
* ``config``: the full configuration (plain JSON values);
* ``files``: the exact input files, ``{name: sha256}`` (or digests of data already in memory);
* ``seeds``; ``parents``: the keys of artefacts it starts from (a fine-tuned module's parent);
* ``packages``: the versions of the numerics-relevant packages (:data:`NUMERICS_PACKAGES`);
* ``code``: the code fingerprint of its entry modules (:mod:`graspsr_lib.common.fingerprint`).

An entry is the folder ``<cache>/<kind>/<digest[:16]>/`` holding the artefact's files and ``key.json`` (the
key's inputs, so ``graspsr cache ls`` can say why two entries differ). Entries appear by one rename of
a complete staged folder, under a per-entry lock, so concurrent writers of one entry are safe: the second
waits for the first and then finds the entry. Work in progress (resumable checkpoints) lives in
``<cache>/<kind>/.<digest[:16]>.work/`` and is never read as an entry.
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text, fsync_folder
from graspsr_lib.common.fingerprint import code_fingerprint
from graspsr_lib.common.locks import file_lock
from graspsr_lib.common.provenance import package_versions

#: Packages whose versions can change the numbers an artefact holds.
NUMERICS_PACKAGES: tuple[str, ...] = ("torch", "torchvision", "numpy", "scipy", "opencv-python-headless",
                                      "pybullet", "pillow", "scikit-image")
KEY_FILE = "key.json"
KEY_FORMAT = 1
DIGEST_CHARS = 16


def _plain(value: Any, where: str) -> Any:
    """``value`` as canonical JSON values (tuples to lists); non-finite floats and other types refused."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cache key: {where} is {value!r}; expected a finite number")
        return value
    if value is None or isinstance(value, (bool, int, str)):
        return value
    item = getattr(value, "item", None)  # numpy scalars
    if callable(item):
        return _plain(item(), where)
    raise TypeError(f"cache key: {where} is a {type(value).__name__} ({value!r}); expected JSON values")


@dataclass(frozen=True)
class CacheKey:
    """What decides one artefact (``inputs``) and its sha256 (``digest``, hex)."""

    kind: str
    inputs: dict[str, Any]
    digest: str
    #: The entry modules whose import closure is ``inputs["code"]`` (recorded so staleness can redo it).
    entries: tuple[str, ...] = ()

    @property
    def short(self) -> str:
        """The first :data:`DIGEST_CHARS` hex digits: the entry's folder name."""
        return self.digest[:DIGEST_CHARS]

    def as_record(self) -> dict[str, Any]:
        """The key as written to ``key.json``."""
        return {"format": KEY_FORMAT, "kind": self.kind, "digest": self.digest, "entries": list(self.entries),
                "inputs": self.inputs}


def make_key(kind: str, *, entries: Iterable[str], config: Mapping[str, Any],
             files: Mapping[str, str] | None = None, seeds: Mapping[str, int] | None = None,
             parents: Mapping[str, str] | None = None,
             packages: Iterable[str] = NUMERICS_PACKAGES) -> CacheKey:
    """The key of an artefact of ``kind`` produced by the code of ``entries`` (module names) from ``config``,
    input ``files`` (``{name: sha256}``), ``seeds`` and ``parents`` (``{role: parent digest}``)."""
    entries = tuple(sorted(set(entries)))
    if not kind or not all(part.isidentifier() for part in kind.split("/")):
        raise ValueError(f"cache kind {kind!r}: expected identifiers joined by '/'")
    inputs = {
        "kind": kind,
        "config": _plain(dict(config), "config"),
        "files": _plain(dict(files or {}), "files"),
        "seeds": _plain(dict(seeds or {}), "seeds"),
        "parents": _plain(dict(parents or {}), "parents"),
        "packages": package_versions(packages),
        "code": code_fingerprint(entries),
    }
    canonical = json.dumps(inputs, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return CacheKey(kind, inputs, hashlib.sha256(canonical.encode("utf-8")).hexdigest(), entries)


def key_differences(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted paths at which two key input records differ (``code.graspsr_lib.grasp.loss``, ``config.lr``)."""
    differences: list[str] = []
    for name in sorted(set(a) | set(b)):
        where = f"{prefix}{name}"
        left, right = a.get(name, "<absent>"), b.get(name, "<absent>")
        if isinstance(left, Mapping) and isinstance(right, Mapping):
            differences += key_differences(left, right, where + ".")
        elif left != right:
            differences.append(where)
    return differences


class Cache:
    """The cache folder (default ``paths.cache_dir()``): entries by key, their locks and work folders."""

    def __init__(self, root: Path | None = None) -> None:
        self.root = Path(root) if root is not None else paths.cache_dir()

    def entry_dir(self, key: CacheKey) -> Path:
        """``<root>/<kind>/<short digest>``: where the entry of ``key`` lives once complete."""
        return self.root / key.kind / key.short

    def work_dir(self, key: CacheKey) -> Path:
        """``<root>/<kind>/.<short digest>.work``: resumable work in progress for ``key``."""
        return self.root / key.kind / f".{key.short}.work"

    def lookup(self, key: CacheKey) -> Path | None:
        """The complete entry of ``key``, or ``None``; an entry whose ``key.json`` disagrees is an error."""
        folder = self.entry_dir(key)
        key_file = folder / KEY_FILE
        if not key_file.is_file():
            return None
        try:
            recorded = json.loads(key_file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{key_file}: unreadable cache key ({exc}); delete {folder}") from None
        if recorded.get("digest") != key.digest:
            raise ValueError(f"{folder}: holds key {str(recorded.get('digest'))[:16]}..., not {key.digest[:16]}... "
                             f"(a digest prefix collision or a hand-copied entry); delete {folder}")
        return folder

    @contextmanager
    def lock(self, key: CacheKey) -> Iterator[None]:
        """Exclusive lock of the entry of ``key`` (waits for another process that holds it)."""
        with file_lock(self.root / key.kind / f".{key.short}.lock", wait=True,
                       what=f"cache entry {key.kind}/{key.short}"):
            yield

    def publish(self, key: CacheKey, staged: Path) -> Path:
        """Write ``key.json`` into the complete folder ``staged`` and rename it to the entry (call under
        :meth:`lock`). An existing entry of the same key is kept and ``staged`` is discarded."""
        folder = self.entry_dir(key)
        if self.lookup(key) is not None:
            shutil.rmtree(staged, ignore_errors=True)
            return folder
        atomic_write_text(Path(staged) / KEY_FILE, json.dumps(key.as_record(), indent=1, sort_keys=True) + "\n")
        if folder.exists():  # an incomplete folder without key.json: never an entry
            shutil.rmtree(folder)
        Path(staged).rename(folder)
        fsync_folder(folder.parent)
        return folder

    def get_or_build(self, key: CacheKey, build: Callable[[Path, Path], None]) -> tuple[Path, bool]:
        """The entry of ``key``; built first when absent by ``build(staged, work)`` under the entry lock.

        ``staged`` is an empty folder to fill with the artefact's files; ``work`` is the key's resumable
        work folder (kept across interrupted attempts, removed after success). Returns (entry, built now).
        """
        found = self.lookup(key)
        if found is not None:
            return found, False
        with self.lock(key):
            found = self.lookup(key)
            if found is not None:
                return found, False
            staged = self.root / key.kind / f".{key.short}.staging"
            if staged.exists():
                shutil.rmtree(staged)
            staged.mkdir(parents=True)
            work = self.work_dir(key)
            work.mkdir(parents=True, exist_ok=True)
            try:
                build(staged, work)
            except BaseException:
                shutil.rmtree(staged, ignore_errors=True)
                raise
            folder = self.publish(key, staged)
            shutil.rmtree(work, ignore_errors=True)
            return folder, True


@dataclass(frozen=True)
class CacheEntry:
    """One entry found in the cache folder, and whether the current code would produce it."""

    kind: str
    folder: Path
    record: dict[str, Any]
    size_bytes: int
    stale: list[str]

    @property
    def digest(self) -> str:
        return str(self.record.get("digest", ""))


def _folder_size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def staleness(record: Mapping[str, Any]) -> list[str]:
    """Why the current code could not produce an entry with key ``record`` (empty when it could):
    the modules whose code changed and the packages whose version changed."""
    inputs = record.get("inputs")
    if record.get("format") != KEY_FORMAT or not isinstance(inputs, Mapping):
        return [f"key format {record.get('format')!r}, expected {KEY_FORMAT}"]
    reasons: list[str] = []
    recorded_code = inputs.get("code") or {}
    # The closure is recomputed from the recorded entry modules when the record names them (so a module
    # the entry no longer imports counts too); older records: from every module they list.
    entries = record.get("entries") or list(recorded_code)
    try:
        current_code = code_fingerprint(entries)
    except ModuleNotFoundError as exc:
        return [str(exc)]
    reasons += [f"code of {m} changed" for m in sorted(recorded_code)
                if m in current_code and current_code[m] != recorded_code[m]]
    reasons += [f"code of {m} is now imported" for m in sorted(set(current_code) - set(recorded_code))]
    reasons += [f"code of {m} is no longer imported" for m in sorted(set(recorded_code) - set(current_code))]
    recorded_packages = inputs.get("packages") or {}
    current_packages = package_versions(recorded_packages)
    reasons += [f"{name} {recorded_packages[name]} -> {current_packages[name]}"
                for name in sorted(recorded_packages) if recorded_packages[name] != current_packages[name]]
    return reasons


def list_entries(root: Path | None = None) -> list[CacheEntry]:
    """Every complete entry (a folder with ``key.json``) under the cache ``root``, sorted by kind and age."""
    root = Path(root) if root is not None else paths.cache_dir()
    found: list[CacheEntry] = []
    for key_file in sorted(root.rglob(KEY_FILE)):
        folder = key_file.parent
        if any(part.startswith(".") for part in folder.relative_to(root).parts):
            continue
        try:
            record = json.loads(key_file.read_text())
        except (OSError, json.JSONDecodeError):
            record = {}
        kind = str(record.get("kind", folder.parent.relative_to(root).as_posix()))
        found.append(CacheEntry(kind, folder, record, _folder_size(folder), staleness(record)))
    return sorted(found, key=lambda e: (e.kind, e.folder.stat().st_mtime))


def prune(root: Path | None = None, *, dry_run: bool = False) -> list[CacheEntry]:
    """Remove the entries the current code cannot produce; returns the removed (or, dry, removable) ones.

    Work folders (``.<digest>.work``) are left alone: they may belong to a build running now.
    """
    removed = [entry for entry in list_entries(root) if entry.stale]
    if not dry_run:
        for entry in removed:
            # The entry's own lock: a process loading or publishing it right now finishes first.
            with file_lock(entry.folder.with_name(f".{entry.folder.name}.lock"), wait=True,
                           what=f"cache entry {entry.kind}/{entry.folder.name}"):
                shutil.rmtree(entry.folder, ignore_errors=True)
    return removed

