"""The rendered dataset with real processes: no orphan workers after a SIGKILL, resume after a kill,
two builders of one dataset, and its cache key (what changes it and what does not).

Each build runs in a child Python started on this checkout with ``GRASPSR_CACHE_DIR`` set to a temporary
folder, so the tests never touch the user's cache.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import pytest

from graspsr_lib.common.fingerprint import PACKAGE_ROOT, import_closure
from graspsr_lib.robot import labeller
from graspsr_lib.robot import rendered_dataset as rd

REPO = PACKAGE_ROOT.parent

BUILD_SCRIPT = textwrap.dedent("""
    import sys
    from graspsr_lib.robot import labeller
    from graspsr_lib.robot import rendered_dataset as rd

    n_objects, workers = int(sys.argv[1]), int(sys.argv[2])
    params = rd.RenderedDatasetParams(
        n_objects=n_objects, images_per_object=1.0, n_clutter_images=0, clutter_objects=(2, 2),
        labelling=labeller.LabellerConfig(max_candidates=8, max_positives=3, max_negatives=1))
    real = rd.render_object_views

    def announced(params_, obj, n_views, **kwargs):
        print("rendering", obj.object_id, flush=True)
        return real(params_, obj, n_views, **kwargs)

    rd.render_object_views = announced  # seen by workers=1 builds (in this process) only
    print("key", params.cache_key(), flush=True)
    print("root", rd.build_rendered_dataset(params, workers=workers, progress=False), flush=True)
""")


def small_params(n_objects: int) -> rd.RenderedDatasetParams:
    """The parameters of :data:`BUILD_SCRIPT` (kept in step with it)."""
    return rd.RenderedDatasetParams(
        n_objects=n_objects, images_per_object=1.0, n_clutter_images=0, clutter_objects=(2, 2),
        labelling=labeller.LabellerConfig(max_candidates=8, max_positives=3, max_negatives=1))


def start_build(cache: Path, n_objects: int, workers: int) -> subprocess.Popen:
    env = {**os.environ, "GRASPSR_CACHE_DIR": str(cache), "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-c", BUILD_SCRIPT, str(n_objects), str(workers)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def children(pid: int) -> list[int]:
    """Live (non-zombie) processes whose parent is ``pid``, from a scan of ``/proc``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat_fields(int(entry.name))
            if fields is not None and fields[1] == str(pid) and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def _stat_fields(pid: int) -> list[str] | None:
    """``[state, ppid, ...]`` of ``/proc/<pid>/stat`` (``None`` when the process is gone)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def alive(pid: int) -> bool:
    fields = _stat_fields(pid)
    return fields is not None and fields[0] != "Z"


def _describe(pid: int) -> str:
    """State, parent and thread count of a live process (for a failure message)."""
    fields = _stat_fields(pid) or ["?", "?"]
    try:
        threads = len(list(Path(f"/proc/{pid}/task").iterdir()))
    except OSError:
        threads = -1
    return f"state {fields[0]}, parent {fields[1]}, {threads} threads"


def is_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def wait_for(condition, timeout_s: float, what: str, process: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if process is not None and process.poll() is not None:
            raise AssertionError(f"{what}: the build ended first (status {process.returncode}): "
                                 f"{process.stderr.read()[-2000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(0.1)


def test_rendered_dataset_code_fingerprint_does_not_cover_the_grasp_loss() -> None:
    closure = import_closure([rd.DATASET_ENTRY])
    assert "graspsr_lib.robot.rendered_dataset" in closure and "graspsr_lib.robot.labeller" in closure
    assert "graspsr_lib.grasp.loss" not in closure and "graspsr_lib.grasp.training" not in closure


def test_dataset_key_records_params_seed_and_meshes() -> None:
    params = small_params(2)
    key = rd.dataset_key(params)
    assert key.kind == "rendered_dataset" and params.cache_key() == key.short
    assert key.inputs["seeds"] == {"seed": 0} and key.inputs["config"]["n_objects"] == 2
    assert list(key.inputs["files"]) == ["pybullet_data meshes"]
    assert "graspsr_lib.robot.objects" in key.inputs["code"]
    assert rd.dataset_key(params).digest == key.digest
    others = {rd.dataset_key(replace(params, seed=1)).digest, rd.dataset_key(replace(params, n_objects=3)).digest,
              rd.dataset_key(replace(params, labelling=replace(params.labelling, max_positives=4))).digest}
    assert key.digest not in others and len(others) == 3
    assert len(rd.pool_mesh_files()) == 1000 + len(rd.objects.SHIPPED_MESHES)


def test_sigkill_of_the_building_process_leaves_no_worker_alive(tmp_path: Path) -> None:
    build = start_build(tmp_path, n_objects=6, workers=2)
    workers: list[int] = []
    try:
        def rendering() -> bool:
            workers[:] = [pid for pid in children(build.pid) if is_worker(pid)]
            return len(workers) == 2 and any((tmp_path / "urdf").glob("labelling_gripper-*.urdf"))

        wait_for(rendering, 240, "two rendering workers", build)
        assert all(alive(pid) for pid in workers)
        os.kill(build.pid, signal.SIGKILL)
        build.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        survivors = {pid: _describe(pid) for pid in workers if alive(pid)}
        assert not survivors, f"rendering workers outlived the killed build: {survivors}"
    finally:
        for pid in workers:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        if build.poll() is None:
            build.kill()
        build.communicate(timeout=30)


def test_a_killed_build_restarts_from_its_finished_tasks(tmp_path: Path) -> None:
    params = small_params(3)
    tasks = tmp_path / "rendered_dataset" / f".{rd.dataset_key(params).short}.work" / "tasks"
    build = start_build(tmp_path, n_objects=3, workers=1)
    try:
        wait_for(lambda: (tasks / "object_0000" / "result.json").is_file(), 240, "the first task", build)
        os.kill(build.pid, signal.SIGKILL)
    finally:
        build.communicate(timeout=30)
    finished = sorted(t.name for t in tasks.iterdir() if (t / "result.json").is_file())
    assert "object_0002" not in finished, "the build was not interrupted"
    kept = {t: (tasks / t / "0r.png").stat().st_ino for t in finished if (tasks / t / "0r.png").is_file()}
    restarted = start_build(tmp_path, n_objects=3, workers=1)
    out, err = restarted.communicate(timeout=600)
    assert restarted.returncode == 0, err[-3000:]
    rendered = sorted(int(line.split()[1]) for line in out.splitlines() if line.startswith("rendering"))
    assert rendered == [i for i in range(3) if f"object_{i:04d}" not in finished]
    root = Path(out.split("root ", 1)[1].strip())
    assert root == tmp_path / "rendered_dataset" / params.cache_key() and rd.read_manifest(root)["images"] >= 1
    inodes = {p.stat().st_ino for p in root.rglob("pcd*r.png")}
    assert set(kept.values()) <= inodes, "images of finished tasks were rendered again"
    assert not tasks.parent.exists()


def test_two_processes_building_one_dataset_make_one_entry(tmp_path: Path) -> None:
    first, second = start_build(tmp_path, n_objects=2, workers=1), start_build(tmp_path, n_objects=2, workers=1)
    outputs = [p.communicate(timeout=600) for p in (first, second)]
    assert [p.returncode for p in (first, second)] == [0, 0], [err[-2000:] for _, err in outputs]
    roots = {out.split("root ", 1)[1].strip() for out, _ in outputs}
    rendered = sorted(int(line.split()[1]) for out, _ in outputs for line in out.splitlines()
                      if line.startswith("rendering"))
    assert rendered == [0, 1], "each object must be rendered once, by the process holding the entry lock"
    entries = [p.name for p in (tmp_path / "rendered_dataset").iterdir() if not p.name.startswith(".")]
    assert entries == [small_params(2).cache_key()] and len(roots) == 1
    root = Path(roots.pop())
    assert json.loads((root / "key.json").read_text())["digest"] == rd.dataset_key(small_params(2)).digest
    assert rd.read_manifest(root)["cache_key"] == root.name
    assert not [p for p in (tmp_path / "rendered_dataset").iterdir() if p.name.endswith((".staging", ".work"))]


@pytest.mark.parametrize("workers", [0, -1, True])
def test_bad_worker_counts_are_named(workers) -> None:
    with pytest.raises(ValueError, match="workers"):
        rd.build_rendered_dataset(small_params(1), workers=workers, progress=False)
