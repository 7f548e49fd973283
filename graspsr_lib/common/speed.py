"""Before/after speed comparison of this repository's code: an earlier commit against the working tree.

:func:`compare_commits` checks the earlier commit out as a detached ``git worktree`` in a temporary
folder (removed afterwards), then times the same Python snippet (or script) against both versions,
interleaved in rounds (before, after / after, before / ...: alternating, or shuffled with a seed), each
run in its own fresh subprocess whose ``PYTHONPATH`` and working folder are that version's tree root,
with the same thread limits. Whatever drifts during the run (other load, CPU clock, caches) thus falls on
both versions alike, and per-round ratios pair runs made seconds apart.

The subprocess does the timing itself (``time.perf_counter`` around each execution of the statement,
after its setup and untimed warm-up executions) and reports JSON; the harness checks that the module it
was asked about (``graspsr_lib`` by default) was imported from the intended tree. The result names both
commits in full, says whether the working tree ("after") was dirty, and holds the CPU capabilities,
threads, rounds, the schedule and every time. :func:`write_comparison` writes it as a benchmark record.

The worktree holds the commit's tracked files only: ignored data (``data/``, caches) is not there, so a
statement that needs data should find it through the environment (``GRASPSR_DATA_DIR``, ...), which
both subprocesses inherit.
"""
from __future__ import annotations

import json
import math
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Literal

from graspsr_lib import paths
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.common.provenance import git_state

Version = Literal["before", "after"]
VERSIONS: tuple[Version, Version] = ("before", "after")

#: Thread-count variables of the numerics libraries, all set to ``threads`` in every timed subprocess.
THREAD_VARIABLES: tuple[str, ...] = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                     "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")

#: Coverage of the interval of the median per-round ratio that a verdict rests on.
CONFIDENCE = 0.95

# Runs in the timed subprocess under ``python -c``; it imports nothing from graspsr_lib itself, so any
# tree can be timed. argv: the job JSON file, the result JSON file.
_CHILD = r"""
import importlib, json, os, runpy, sys, time
job_path, result_path = sys.argv[1], sys.argv[2]
with open(job_path) as handle:
    job = json.load(handle)
namespace = {"__name__": "__graspsr_speed__"}
exec(compile(job["setup"], "<setup>", "exec"), namespace)
if "torch" in sys.modules:
    sys.modules["torch"].set_num_threads(job["threads"])
if job["script"] is not None:
    def once():
        sys.argv = [job["script"], *job["script_args"]]
        runpy.run_path(job["script"], run_name="__main__")
else:
    code = compile(job["statement"], "<statement>", "exec")
    def once():
        exec(code, namespace)
for _ in range(job["warmup"]):
    once()
seconds, cpu_seconds = [], []
for _ in range(job["repeats"]):
    start, cpu_start = time.perf_counter(), time.process_time()
    once()
    seconds.append(time.perf_counter() - start)
    cpu_seconds.append(time.process_time() - cpu_start)
module_file = None
if job["check_module"]:
    module_file = getattr(importlib.import_module(job["check_module"]), "__file__", None)
result = {"seconds": seconds, "cpu_seconds": cpu_seconds, "module_file": module_file, "python": sys.version.split()[0],
          "torch_threads": sys.modules["torch"].get_num_threads() if "torch" in sys.modules else None}
with open(result_path, "w") as handle:
    json.dump(result, handle)
"""


class SpeedError(RuntimeError):
    """A comparison could not run: a ref that is no commit, a failing run, a module from the wrong tree."""


def _git(repo: Path, *args: str) -> str:
    """stdout of ``git -C repo args``; :class:`SpeedError` naming the command and git's message."""
    done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise SpeedError(f"git {' '.join(args)} in {repo} failed: {done.stderr.strip() or done.stdout.strip()}")
    return done.stdout


def resolve_commit(repo: Path, ref: str) -> str:
    """The full hash of the commit ``ref`` names in ``repo`` (a hash, a tag, ``HEAD~3``, ...)."""
    if not ref or ref.startswith("-"):
        raise SpeedError(f"before={ref!r}: expected a commit, branch, tag or relative ref such as HEAD~1")
    done = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}"],
                          capture_output=True, text=True, timeout=120)
    if done.returncode != 0 or not done.stdout.strip():
        raise SpeedError(f"before={ref!r} names no commit of {repo} (a shallow clone may lack it: "
                         "git fetch --unshallow)")
    return done.stdout.strip()


@contextmanager
def commit_worktree(repo: Path, commit: str) -> Iterator[Path]:
    """A detached ``git worktree`` of ``commit`` in a new temporary folder, removed (and pruned) on exit."""
    holder = Path(tempfile.mkdtemp(prefix="graspsr-speed-"))
    tree = holder / "tree"
    try:
        _git(repo, "worktree", "prune")  # forget worktrees of earlier runs that were killed before removal
        # no hooks: a post-checkout hook has no business in a throwaway tree
        _git(repo, "-c", "core.hooksPath=/dev/null", "worktree", "add", "--detach", str(tree), commit)
        yield tree
    finally:
        if tree.exists():
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)],
                           capture_output=True, timeout=120)
        shutil.rmtree(holder, ignore_errors=True)
        subprocess.run(["git", "-C", str(repo), "worktree", "prune"], capture_output=True, timeout=120)


def schedule(rounds: int, order: Literal["alternate", "random"], seed: int) -> list[tuple[Version, Version]]:
    """The order of the two versions in each of ``rounds`` rounds.

    ``"alternate"``: before first in even rounds, after first in odd ones (so neither version is always
    first); ``"random"``: a fair coin per round from ``random.Random(seed)``.
    """
    if order == "alternate":
        return [VERSIONS if i % 2 == 0 else VERSIONS[::-1] for i in range(rounds)]
    if order == "random":
        rng = random.Random(seed)
        return [VERSIONS if rng.random() < 0.5 else VERSIONS[::-1] for _ in range(rounds)]
    raise ValueError(f"order={order!r}; expected 'alternate' or 'random'")


def _quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    """(first quartile, median, third quartile) of ``values`` (inclusive method; one value: itself thrice)."""
    if len(values) == 1:
        return values[0], values[0], values[0]
    q1, q2, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, q2, q3


def median_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """A distribution-free confidence interval of the median of ``values``: order statistics (sign test).

    The interval ``[v_(k), v_(n+1-k)]`` of the sorted values covers the median with probability
    ``1 - 2 P(Binomial(n, 1/2) < k)``; the largest ``k`` with coverage at least ``confidence`` is used.
    ``None`` when even ``[min, max]`` covers less (fewer than 6 values at 95%).
    """
    n = len(values)
    below = 0.0  # P(Binomial(n, 1/2) < k), k = 1, 2, ...
    best: int | None = None
    for k in range(1, n // 2 + 1):
        below += math.comb(n, k - 1) / 2.0 ** n
        if 1.0 - 2.0 * below < confidence:
            break
        best = k
    if best is None:
        return None
    ordered = sorted(values)
    return ordered[best - 1], ordered[n - best]


def summarise(before: Sequence[float], after: Sequence[float]) -> dict[str, Any]:
    """Medians, bests and quartiles (seconds) of per-round times, and the after/before ratios.

    ``before[i]`` and ``after[i]`` are round ``i``'s times. ``of_medians`` is median(after) /
    median(before); the spread is the quartiles of the per-round ratios ``after[i] / before[i]`` (runs of
    one round were made back to back, so drift largely cancels in them) and a :data:`CONFIDENCE` interval
    of their median (:func:`median_interval`). ``verdict``: ``"after faster"`` when that interval lies
    below 1, ``"after slower"`` when above, ``"within noise"`` when it holds 1, and ``"too few rounds"``
    when there is no interval (under 6 rounds).
    """
    if len(before) != len(after) or not before:
        raise ValueError(f"before and after need one time per round each, got {len(before)} and {len(after)}")
    if min(*before, *after) <= 0:
        raise ValueError("times must be positive seconds")

    def side(values: Sequence[float]) -> dict[str, float]:
        q1, median, q3 = _quartiles(values)
        return {"median_s": median, "best_s": min(values), "q1_s": q1, "q3_s": q3, "iqr_s": q3 - q1}

    ratios = [a / b for a, b in zip(after, before)]
    r1, r2, r3 = _quartiles(ratios)
    interval = median_interval(ratios)
    of_medians = statistics.median(after) / statistics.median(before)
    if interval is None:
        verdict = "too few rounds"
    else:
        verdict = "after faster" if interval[1] < 1.0 else "after slower" if interval[0] > 1.0 else "within noise"
    return {
        "before": side(before),
        "after": side(after),
        "ratio_after_over_before": {
            "of_medians": of_medians,
            "of_bests": min(after) / min(before),
            "per_round": ratios,
            "per_round_median": r2,
            "per_round_q1": r1,
            "per_round_q3": r3,
            "per_round_median_interval": None if interval is None else list(interval),
            "interval_confidence": CONFIDENCE,
        },
        "speedup_of_medians": 1.0 / of_medians,
        "verdict": verdict,
    }


def _environment(tree: Path, threads: int) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["PYTHONHASHSEED"] = "0"
    for name in THREAD_VARIABLES:
        env[name] = str(threads)
    return env


def _run_once(tree: Path, job: dict[str, Any], *, python: str, threads: int, timeout_s: float,
              what: str) -> dict[str, Any]:
    """One timed subprocess in ``tree``; its result JSON, the module check applied."""
    with tempfile.TemporaryDirectory(prefix="graspsr-speed-run-") as scratch:
        job_file, result_file = Path(scratch) / "job.json", Path(scratch) / "result.json"
        job_file.write_text(json.dumps(job))
        started = time.perf_counter()
        try:
            done = subprocess.run([python, "-c", _CHILD, str(job_file), str(result_file)], cwd=tree,
                                  env=_environment(tree, threads), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise SpeedError(f"{what}: still running after timeout_s={timeout_s} s; stopped") from None
        wall = time.perf_counter() - started
        if done.returncode != 0 or not result_file.is_file():
            tail = "\n".join(done.stderr.strip().splitlines()[-15:])
            ended = (f"exited with status {done.returncode}" if done.returncode != 0
                     else "exited without writing its result (did the statement call sys.exit or os._exit?)")
            raise SpeedError(f"{what}: the timed process {ended}:\n{tail}")
        result = json.loads(result_file.read_text())
    module_file = result["module_file"]
    if job["check_module"]:
        if module_file is None or not Path(module_file).resolve().is_relative_to(tree.resolve()):
            raise SpeedError(f"{what}: {job['check_module']} was imported from {module_file}, not from the tree "
                             f"{tree}; is it installed non-editable, or shadowed on sys.path?")
    return {**result, "process_wall_s": wall}


def _after_state(repo: Path) -> dict[str, Any]:
    """The working tree as "after": HEAD's full hash, whether it is dirty, and the changed paths."""
    state = git_state(repo)
    if state["commit"] is None:
        raise SpeedError(f"{repo} is not a git checkout: no commit to compare against")
    changed = _git(repo, "status", "--porcelain", "--untracked-files=normal", "--", ".", ":(exclude)results")
    files = [line[3:] for line in changed.splitlines() if line.strip()]
    return {"ref": "working tree", "commit": state["commit"], "dirty": bool(state["dirty"]),
            "changed_files": files[:100], "changed_files_count": len(files)}


def compare_commits(
    before: str,
    statement: str | Path,
    *,
    rounds: int,
    threads: int,
    setup: str = "",
    repeats: int = 3,
    warmup: int = 1,
    order: Literal["alternate", "random"] = "alternate",
    seed: int = 0,
    script_args: Sequence[str] = (),
    check_module: str | None = "graspsr_lib",
    repo: Path = paths.REPO_ROOT,
    python: str = sys.executable,
    timeout_s: float = 600.0,
) -> dict[str, Any]:
    """Time ``statement`` against commit ``before`` and against the working tree of ``repo``, interleaved.

    ``statement``: Python source (a ``str``) executed in the namespace ``setup`` filled, or a script
    (a ``Path``, resolved now, so both versions run the same file) executed with ``runpy`` as
    ``__main__`` with ``script_args``. The statement is the same for both versions; only the library
    under it changes. A script that writes results writes them into each version's tree (for "after",
    this repository's ``results/``). Each of ``rounds`` rounds starts one subprocess per version, in the order of
    :func:`schedule`; a subprocess runs ``setup`` once (untimed), the statement ``warmup`` times untimed
    and ``repeats`` times timed; the round's time is the fastest of those ``repeats`` (seconds).
    ``threads`` sets ``OMP_NUM_THREADS`` and the other :data:`THREAD_VARIABLES`, and
    ``torch.set_num_threads`` after setup when torch is imported. ``check_module`` (imported after the
    timing) must come from the version's own tree, else :class:`SpeedError`.

    Returns a JSON-able dict: ``before`` / ``after`` (ref, full commit hash; for after the dirty flag and
    changed paths), the settings, the ``schedule``, per-round wall ``times`` and :func:`summarise`'s
    ``summary`` of them, the same for process CPU time (``cpu_times``, ``cpu_summary``: the one to trust on
    a loaded machine, for single-threaded work), the CPU capabilities and the load average before and after.
    """
    for name, value, least in (("rounds", rounds, 1), ("threads", threads, 1), ("repeats", repeats, 1),
                               ("warmup", warmup, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name}={value!r}; expected an integer >= {least}")
    repo = Path(repo).resolve()
    script: str | None = None
    if isinstance(statement, Path):
        if not statement.is_file():
            raise FileNotFoundError(f"statement script {statement} does not exist")
        script = str(statement.resolve())
    elif not statement.strip():
        raise ValueError("statement is empty; expected Python source or a script Path")
    before_commit = resolve_commit(repo, before)
    after_state = _after_state(repo)
    plan = schedule(rounds, order, seed)
    job = {"setup": setup, "statement": None if script else statement, "script": script,
           "script_args": list(script_args), "warmup": warmup, "repeats": repeats, "threads": threads,
           "check_module": check_module}
    times: dict[Version, list[float]] = {"before": [], "after": []}
    cpu_times: dict[Version, list[float]] = {"before": [], "after": []}
    runs: list[dict[str, Any]] = []
    load_before = os.getloadavg()
    started = time.perf_counter()
    with commit_worktree(repo, before_commit) as before_tree:
        trees: dict[Version, Path] = {"before": before_tree, "after": repo}
        for index, pair in enumerate(plan):
            for version in pair:
                commit = before_commit if version == "before" else after_state["commit"]
                at = time.perf_counter() - started
                result = _run_once(trees[version], job, python=python, threads=threads, timeout_s=timeout_s,
                                   what=f"round {index + 1} of {rounds}, {version} ({commit[:12]})")
                times[version].append(min(result["seconds"]))
                cpu_times[version].append(min(result["cpu_seconds"]))
                runs.append({"round": index, "version": version, "started_s": at,
                             "seconds": result["seconds"], "cpu_seconds": result["cpu_seconds"],
                             "process_wall_s": result["process_wall_s"],
                             "torch_threads": result["torch_threads"]})
    load_after = os.getloadavg()
    return {
        "what": "before/after speed comparison: the same statement timed against two versions of the code, "
        "interleaved in rounds, one fresh subprocess per version and round",
        "statement": statement if script is None else None,
        "script": None if script is None else _display(Path(script), repo),
        "script_args": list(script_args),
        "setup": setup,
        "before": {"ref": before, "commit": before_commit,
                   "subject": _git(repo, "log", "-1", "--format=%s", before_commit).strip(),
                   "tree": "temporary detached git worktree (removed)"},
        "after": after_state,
        "commits_between": int(_git(repo, "rev-list", "--count", f"{before_commit}..{after_state['commit']}")),
        "rounds": rounds,
        "repeats_per_round": repeats,
        "warmup_per_round": warmup,
        "round_time": "fastest of the round's repeats, seconds (time.perf_counter in the subprocess)",
        "threads": threads,
        "thread_variables": list(THREAD_VARIABLES),
        "order": order,
        "seed": seed,
        "schedule": [list(pair) for pair in plan],
        "times": {"before_s": times["before"], "after_s": times["after"]},
        "cpu_times": {"before_s": cpu_times["before"], "after_s": cpu_times["after"]},
        "runs": runs,
        "summary": summarise(times["before"], times["after"]),
        "cpu_summary": (summarise(cpu_times["before"], cpu_times["after"])
                        if min(*cpu_times["before"], *cpu_times["after"]) > 0 else None),
        "cpu_summary_note": "the same from process CPU time (all threads of the subprocess): less sensitive to "
        "other load on a shared machine than wall time; None when a version used no measurable CPU time",
        "cpu_capabilities": cpu_capabilities().as_record(),
        "cpu_count": os.cpu_count(),
        "load_average_1min_before_after": [load_before[0], load_after[0]],
        "wall_s": time.perf_counter() - started,
    }


def _display(path: Path, repo: Path) -> str:
    """``path`` relative to ``repo`` when inside it, else as given (no absolute paths into results)."""
    try:
        return path.resolve().relative_to(repo).as_posix()
    except ValueError:
        return path.name


def _is_comparison(record: Any) -> bool:
    return (isinstance(record, Mapping) and isinstance(record.get("before"), Mapping)
            and isinstance(record.get("after"), Mapping) and "commit" in record["before"]
            and "commit" in record["after"])


def write_comparison(name: str, result: Mapping[str, Any], *, out_dir: Path | None = None) -> Path:
    """Write ``result`` to ``<out_dir>/<name>.json`` (default ``results/benchmarks/``) with provenance.

    ``result`` is a :func:`compare_commits` dict, or a record whose ``cases`` maps case names to such
    dicts. The file has the layout of ``graspsr_lib.common.benchmarks.write_benchmark`` (the record plus
    ``provenance``: git state, packages, machine), written atomically.
    """
    cases = result.get("cases")
    if not (_is_comparison(result) or (isinstance(cases, Mapping) and cases
                                       and all(_is_comparison(c) for c in cases.values()))):
        raise ValueError(f"comparison {name!r}: expected a compare_commits result (naming the before and after "
                         "commits) or a record whose 'cases' are such results")
    return write_benchmark(name, result, out_dir=out_dir)
