"""The rendered Cornell-format grasp dataset: the embedded default of Chapter II (thesis Section 2.3.1).

Layout written (read unchanged by :func:`graspsr_lib.grasp.cornell.load_cornell`)::

    <root>/01/pcd0100r.png       640x480 RGB (rendered, sensor effects, JPEG-quantised, stored as PNG)
    <root>/01/pcd0100d.tiff      float32 range to the camera centre in metres, holes inpainted (as the
                                 GG-CNN tooling makes Cornell's d.tiff from the point clouds)
    <root>/01/pcd0100cpos.txt    physics-verified grasps, 4 lines ``x y`` per rectangle, p0->p1 = opening
    <root>/01/pcd0100cneg.txt    failed candidates whose jaw line crosses the object (near misses)
    <root>/z.txt                 ``image_id object_id description background``, one line per image
    <root>/scenes.jsonl          per image: object, resting pose, camera, friction (for the quality check)
    <root>/manifest.json         parameters, cache key, counts, excluded objects and why, build times
    <root>/key.json              the cache key's inputs (:mod:`graspsr_lib.common.cache`)
    <root>/clutter/              the multi-object set in the same layout (object id = scene id >= 10000;
                                 its scenes.jsonl says which object each rectangle belongs to)

Image ids start at 0100 and run on, 100 per numbered folder; an object's images are consecutive. One
object per image in a random resting pose, ``images_per_object`` views per object on average (Cornell:
about 3.7), each with its own table, floor, lighting, camera distance / tilt / roll, colours and textures.

Two generators (:data:`graspsr_lib.robot.dataset_objects.GENERATORS`): ``families`` (the default: objects
with Cornell's shape vocabulary, :mod:`graspsr_lib.robot.families`, in the Cornell scene of
:mod:`graspsr_lib.robot.cornell_scene` with its light and Kinect colour model) and ``pool`` (the earlier
scaled pybullet_data meshes on a random table with the camera's image noise; the oversized-object test
uses it).

Built on first use into the model cache (:mod:`graspsr_lib.common.cache`), entry
``paths.cache_dir()/rendered_dataset/<digest[:16]>`` of :func:`dataset_key`: the key hashes the parameters,
the seed, the pybullet_data meshes the pool is drawn from, the numerics packages' versions and the code
fingerprint of this module's import closure (rendering, labelling, objects, camera, the Cornell depth
inpainting), so a change of that code makes a new dataset, never a stale one. Finished tasks (one per
object or clutter scene) are kept in the key's work folder, so an interrupted build resumes from them; the
complete dataset appears by one rename, under the entry's lock (a second process building the same
dataset waits, then finds it). Rendering workers end when the building process dies, even by SIGKILL
(:func:`graspsr_lib.common.lifeline.exit_with_parent`). Results do not depend on the number of workers.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
import pybullet_data
import tifffile
from tqdm.auto import tqdm

from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cache import Cache, CacheKey, make_key
from graspsr_lib.common.lifeline import ORPHAN_EXIT_STATUS, exit_with_parent
from graspsr_lib.common.provenance import sha256_file
from graspsr_lib.robot import dataset_objects, labeller, objects
from graspsr_lib.robot.rendered_views import (  # the per-task work of the build, re-exported here
    ABLATIONS,
    CLUTTER_OBJECT_ID_BASE,
    LABELLER_SEED_TAG,
    ObjectViews,
    RenderedDatasetError,
    render_clutter_view,
    render_object_views,
)

DATASET_KIND = "rendered_dataset"
"""Cache kind of a rendered dataset."""
DATASET_ENTRY = "graspsr_lib.robot.rendered_dataset"
"""The module whose import closure is the code fingerprint of every rendered dataset."""
MANIFEST_FILE = "manifest.json"
FIRST_IMAGE_ID = 100
BACKGROUND_NAME = "pcdb_0000"

FAMILY_CLEARANCE_M = (0.006, 0.016)
FAMILY_CENTRE_DRAWS = 1
"""Default labelling (the labeller's own: 8-24 mm, 1 draw): clearance per side and the aligned candidates'
centre draws. 4-12 mm with 3 draws narrowed the openings (median 50.6 px against 54.7, tuning half 46.5)
but its positives held 89.2% under perturbation, under the 90% bar, so the default stays at the measured
6-16 mm, 1 draw (91.7%); see docs/rendered_data.md."""


@dataclass(frozen=True)
class RenderedDatasetParams:
    """Everything that decides the rendered dataset (all of it enters the cache hash).

    Attributes:
        n_objects: pool objects (each gives ``images_per_object`` views on average, at least 1).
        images_per_object: mean views per object; each object gets the floor or the ceiling of it.
        n_clutter_images: multi-object scenes; ``clutter_objects`` objects each (inclusive range).
        seed: the root of every random stream.
        camera_distance_m, camera_tilt_deg, camera_roll_deg: ranges of the dataset camera (uniform).
        table_friction, object_friction: ranges of lateral friction.
        object_image_offset_px: the object's centre from the image centre, ``(du, dv)`` pixels (u right,
            v down), before the aim jitter: on the reference subset the positives' mean centre is at
            (-55, +35) px (sd 18 and 25 px, as the aim jitter of +-6 / +-5 cm gives); centred objects let
            the image-centre baseline score 33% on the rendered set against 0% on the real subset.
        labelling, clutter_labelling: candidate budgets and label counts (single-object / clutter views).
        gripper: the labelling gripper.
        generator: ``families`` (default) or ``pool`` (:data:`graspsr_lib.robot.dataset_objects.GENERATORS`).
        ablate: parts of the ``families`` renderer switched off (:data:`rendered_views.ABLATIONS`; the
            ablation benchmark's arms), none by default.
    """

    n_objects: int = 150
    images_per_object: float = 3.7
    n_clutter_images: int = 30
    clutter_objects: tuple[int, int] = (3, 5)
    seed: int = 0
    camera_distance_m: tuple[float, float] = (0.9, 1.1)
    camera_tilt_deg: tuple[float, float] = (0.0, 25.0)
    camera_roll_deg: tuple[float, float] = (-10.0, 10.0)
    object_friction: tuple[float, float] = (0.7, 1.0)
    object_image_offset_px: tuple[float, float] = (-55.0, 35.0)
    labelling: labeller.LabellerConfig = field(
        default_factory=lambda: labeller.LabellerConfig(clearance_m=FAMILY_CLEARANCE_M,
                                                        centre_draws=FAMILY_CENTRE_DRAWS))
    clutter_labelling: labeller.LabellerConfig = field(
        default_factory=lambda: labeller.LabellerConfig(max_candidates=20, max_positives=3, max_negatives=2)
    )
    gripper: labeller.LabellingGripper = field(default_factory=labeller.LabellingGripper)
    generator: str = "families"
    ablate: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = [a for a in self.ablate if a not in ABLATIONS]
        if unknown or (self.ablate and self.generator != "families"):
            raise ValueError(f"RenderedDatasetParams.ablate = {self.ablate!r}; expected parts of {ABLATIONS} "
                             f"with the 'families' generator (generator = {self.generator!r})")
        if self.generator not in dataset_objects.GENERATORS:
            raise ValueError(f"RenderedDatasetParams.generator = {self.generator!r}; expected one of "
                             f"{dataset_objects.GENERATORS}")
        if self.n_objects < 1:
            raise ValueError(f"RenderedDatasetParams.n_objects = {self.n_objects}; expected >= 1")
        if self.images_per_object < 1:
            raise ValueError(f"RenderedDatasetParams.images_per_object = {self.images_per_object}; expected >= 1")
        if self.n_clutter_images < 0:
            raise ValueError(f"RenderedDatasetParams.n_clutter_images = {self.n_clutter_images}; expected >= 0")
        low, high = self.clutter_objects
        if not 2 <= low <= high:
            raise ValueError(f"RenderedDatasetParams.clutter_objects = {self.clutter_objects}; expected 2 <= low <= high")

    @classmethod
    def smoke(cls) -> RenderedDatasetParams:
        """12 objects, 36 views, 4 clutter scenes: within 2 minutes on 2 cores."""
        return cls(n_objects=12, images_per_object=3.0, n_clutter_images=4)

    @classmethod
    def default(cls) -> RenderedDatasetParams:
        """150 objects, about 555 views, 30 clutter scenes: within 15 minutes on 2 cores."""
        return cls()

    @classmethod
    def paper(cls) -> RenderedDatasetParams:
        """240 objects (Cornell's count), about 890 views (Cornell: 885), 100 clutter scenes."""
        return cls(n_objects=240, images_per_object=3.7, n_clutter_images=100)

    @classmethod
    def named(cls, size: str) -> RenderedDatasetParams:
        """The parameters of a named size: ``"smoke"``, ``"default"`` or ``"paper"``."""
        sizes = {"smoke": cls.smoke, "default": cls.default, "paper": cls.paper}
        if size not in sizes:
            raise ValueError(f"rendered dataset size {size!r}: expected one of {sorted(sizes)}")
        return sizes[size]()

    def views_per_object(self) -> list[int]:
        """Views of each object: floor or ceiling of ``images_per_object``, deterministic in the seed, so
        that the total is the mean times the object count rounded."""
        low = int(math.floor(self.images_per_object))
        n_high = int(round((self.images_per_object - low) * self.n_objects))
        order = np.random.default_rng([self.seed, 11]).permutation(self.n_objects)
        counts = np.full(self.n_objects, low)
        counts[order[:n_high]] += 1
        return counts.tolist()

    def cache_key(self) -> str:
        """The short digest (16 hex digits) of :func:`dataset_key`: the name of the dataset's cache entry."""
        return dataset_key(self).short


def pool_mesh_files() -> dict[str, Path]:
    """Every source mesh a pool may be drawn from (:func:`graspsr_lib.robot.objects.source_mesh_path`):
    ``{path relative to pybullet_data: path}``, the 1000 procedural blobs and the shipped meshes."""
    root = Path(pybullet_data.getDataPath())
    sources = [f"blob{i:03d}" for i in range(objects.N_RANDOM_URDFS)] + sorted(objects.SHIPPED_MESHES)
    return {objects.source_mesh_path(s).relative_to(root).as_posix(): objects.source_mesh_path(s) for s in sources}


def asset_files_digest() -> str:
    """One sha256 over the names and sha256 of :func:`pool_mesh_files` (the asset files a build reads:
    the labelling gripper, textures and hull meshes are generated by the code itself, and no file under
    ``graspsr_lib/robot/assets`` is used by the build)."""
    digest = hashlib.sha256()
    for name, path in sorted(pool_mesh_files().items()):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: pybullet_data mesh missing; expected the pool source {name} "
                                    "(reinstall pybullet)")
        digest.update(f"{name}\0{sha256_file(path)}\n".encode())
    return digest.hexdigest()


def dataset_key(params: RenderedDatasetParams) -> CacheKey:
    """The cache key of the dataset of ``params``: kind :data:`DATASET_KIND`, entries
    ``[DATASET_ENTRY]``, config ``asdict(params)``, files ``{"pybullet_data meshes": asset_files_digest()}``,
    seeds ``{"seed": params.seed}``."""
    return make_key(DATASET_KIND, entries=[DATASET_ENTRY], config=asdict(params),
                    files={"pybullet_data meshes": asset_files_digest()}, seeds={"seed": params.seed})


def rendered_dataset_root(params: RenderedDatasetParams) -> Path:
    """Where the dataset of ``params`` lives once built: its cache entry
    ``paths.cache_dir()/rendered_dataset/<digest[:16]>`` (see :func:`dataset_key`)."""
    return Cache().entry_dir(dataset_key(params))


def clutter_root(root: Path) -> Path:
    """The multi-object set inside a rendered dataset root."""
    return Path(root) / "clutter"


def is_built(params: RenderedDatasetParams) -> bool:
    """Whether the dataset of ``params`` is complete in the cache."""
    return Cache().lookup(dataset_key(params)) is not None


# ---------------------------------------------------------------- writing and the build


def write_rectangles(path: Path, corners: np.ndarray) -> None:
    """Write ``(N, 4, 2)`` corners as Cornell's 4 lines ``x y`` per rectangle."""
    lines = [f"{x:.2f} {y:.2f}" for rectangle in np.asarray(corners).reshape(-1, 4, 2) for x, y in rectangle]
    path.write_text("\n".join(lines) + ("\n" if lines else ""))


def _save_task(folder: Path, result: ObjectViews) -> None:
    """Store a finished task under ``folder`` (its arrays and a ``result.json`` marker written last)."""
    folder.mkdir(parents=True, exist_ok=True)
    for k, view in enumerate(result.views):
        cv2.imwrite(str(folder / f"{k}r.png"), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR))
        tifffile.imwrite(folder / f"{k}d.tiff", view.depth.astype(np.float32))
        np.save(folder / f"{k}pos.npy", view.positives)
        np.save(folder / f"{k}neg.npy", view.negatives)
    meta = {
        "object_id": result.object_id, "name": result.name, "excluded": result.excluded,
        "dropped_views": result.dropped_views,
        "views": [{"record": v.record, "seconds": v.seconds, "cpu_seconds": v.cpu_seconds} for v in result.views],
    }
    atomic_write_text(folder / "result.json", json.dumps(meta))


def _task_done(folder: Path) -> bool:
    """Whether ``folder`` holds a finished task: its ``result.json`` and every file of its views (an
    assembly killed half-way may have moved some out; such a task is rendered again)."""
    marker = Path(folder) / "result.json"
    if not marker.is_file():
        return False
    try:
        views = len(json.loads(marker.read_text())["views"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return all((Path(folder) / f"{k}{suffix}").is_file()
               for k in range(views) for suffix in ("r.png", "d.tiff", "pos.npy", "neg.npy"))


def _worker_started(builder_pid: int) -> None:
    """Initializer of every rendering worker: end with the building process ``builder_pid`` (even after
    its SIGKILL). A worker whose builder died while it was still starting (it is re-parented already,
    so a watch of its current parent would watch the wrong process) ends at once."""
    exit_with_parent()
    if os.getppid() != builder_pid:
        os._exit(ORPHAN_EXIT_STATUS)


def _run_object_task(args: tuple[RenderedDatasetParams, dataset_objects.DatasetObject, int, str]) -> None:
    params, obj, n_views, folder = args
    _save_task(Path(folder), render_object_views(params, obj, n_views))


def _run_clutter_task(args: tuple[RenderedDatasetParams, list[dataset_objects.DatasetObject], int, str]) -> None:
    params, pool, index, folder = args
    _save_task(Path(folder), render_clutter_view(params, pool, index))


def _assemble(tasks: list[Path], out_root: Path) -> dict:
    """Move finished tasks into the Cornell layout under ``out_root``; returns counts and notes."""
    out_root.mkdir(parents=True, exist_ok=True)
    image_id = FIRST_IMAGE_ID
    z_lines, scenes, excluded, dropped, seconds, cpu = [], [], [], [], [], []
    for task in tasks:
        meta = json.loads((task / "result.json").read_text())
        if meta["excluded"]:
            excluded.append({"object_id": meta["object_id"], "name": meta["name"], "reason": meta["excluded"]})
        dropped += [f"{meta['name']}: {note}" for note in meta["dropped_views"]]
        for k, view in enumerate(meta["views"]):
            folder = out_root / f"{image_id // 100:02d}"
            folder.mkdir(exist_ok=True)
            stem = folder / f"pcd{image_id:04d}"
            shutil.move(task / f"{k}r.png", f"{stem}r.png")
            shutil.move(task / f"{k}d.tiff", f"{stem}d.tiff")
            write_rectangles(Path(f"{stem}cpos.txt"), np.load(task / f"{k}pos.npy"))
            write_rectangles(Path(f"{stem}cneg.txt"), np.load(task / f"{k}neg.npy"))
            z_lines.append(f"{image_id:04d} {meta['object_id']} {meta['name']} {BACKGROUND_NAME}")
            scenes.append(json.dumps({"image_id": image_id, **view["record"]}))
            seconds.append(view["seconds"])
            cpu.append(view["cpu_seconds"])
            image_id += 1
    (out_root / "z.txt").write_text("\n".join(z_lines) + "\n")
    (out_root / "scenes.jsonl").write_text("\n".join(scenes) + "\n")
    return {"images": len(z_lines), "excluded": excluded, "dropped_views": dropped,
            "seconds_per_image": float(np.mean(seconds)) if seconds else math.nan,
            "cpu_seconds_per_image": float(np.mean(cpu)) if cpu else math.nan,
            "cpu_seconds": float(np.sum(cpu))}


def build_rendered_dataset(
    params: RenderedDatasetParams | None = None, *, workers: int = 2, progress: bool = True, force: bool = False
) -> Path:
    """Build (or find in the cache) the rendered dataset of ``params``; returns its Cornell root.

    Args:
        params: default :meth:`RenderedDatasetParams.default`.
        workers: processes rendering objects in parallel (1 = in this process); results do not depend on it.
            Each worker ends when this process dies (:func:`graspsr_lib.common.lifeline.exit_with_parent`).
        progress: show a tqdm bar (one update per finished task, at most every 10 s).
        force: rebuild even when a complete copy is cached.

    Raises:
        RenderedDatasetError: a render or physics failure (names the object and seed).
    """
    params = params or RenderedDatasetParams.default()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"build_rendered_dataset: workers = {workers!r}; expected a positive integer")
    cache = Cache()
    key = dataset_key(params)
    if force:
        with cache.lock(key):
            if cache.lookup(key) is not None:
                shutil.rmtree(cache.entry_dir(key))
    root, _ = cache.get_or_build(key, lambda staged, work: _build(params, key, staged, work, workers, progress))
    return root


def _build(params: RenderedDatasetParams, key: CacheKey, staged: Path, work: Path, workers: int,
           progress: bool) -> None:
    """Render every task not finished in ``work`` yet, then assemble the dataset into ``staged``."""
    started = time.perf_counter()
    objects_of = "pool" if "families" in params.ablate else params.generator
    pool = dataset_objects.dataset_pool(objects_of, params.n_objects, params.seed)
    tasks = work / "tasks"
    object_tasks = [(params, obj, n, str(tasks / f"object_{obj.object_id:04d}"))
                    for obj, n in zip(pool, params.views_per_object())]
    clutter_tasks = [(params, pool, i, str(tasks / f"clutter_{i:04d}")) for i in range(params.n_clutter_images)]
    todo = [(_run_object_task, t) for t in object_tasks] + [(_run_clutter_task, t) for t in clutter_tasks]
    pending = [(fn, t) for fn, t in todo if not _task_done(Path(t[3]))]
    bar = tqdm(total=len(todo), initial=len(todo) - len(pending), desc="rendered Cornell dataset",
               disable=not progress, mininterval=10.0, unit="task")
    try:
        if workers <= 1 or len(pending) <= 1:
            for fn, task in pending:
                fn(task)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                     initializer=_worker_started, initargs=(os.getpid(),)) as executor:
                futures = [executor.submit(fn, task) for fn, task in pending]
                for future in futures:
                    future.result()
                    bar.update()
    finally:
        bar.close()
    single = _assemble([Path(t[3]) for t in object_tasks], staged)
    clutter = _assemble([Path(t[3]) for t in clutter_tasks], clutter_root(staged)) \
        if clutter_tasks else {"images": 0, "excluded": [], "dropped_views": [], "seconds_per_image": math.nan,
                               "cpu_seconds_per_image": math.nan, "cpu_seconds": 0.0}
    elapsed = time.perf_counter() - started
    manifest = {
        "cache_kind": key.kind, "cache_key": key.short, "cache_digest": key.digest, "params": asdict(params),
        "objects": params.n_objects - len(single["excluded"]), "images": single["images"],
        "clutter_images": clutter["images"], "excluded_objects": single["excluded"],
        "dropped_views": single["dropped_views"] + clutter["dropped_views"],
        "seconds_per_image_one_core": single["seconds_per_image"],
        "seconds_per_clutter_image_one_core": clutter["seconds_per_image"],
        "cpu_seconds_per_image": single["cpu_seconds_per_image"],
        "cpu_seconds_per_clutter_image": clutter["cpu_seconds_per_image"],
        "cpu_seconds_kept_views": single["cpu_seconds"] + clutter["cpu_seconds"],
        "build_seconds_wall": elapsed, "workers": workers,
    }
    atomic_write_text(staged / MANIFEST_FILE, json.dumps(manifest, indent=2, default=float) + "\n")


def read_manifest(root: Path) -> dict:
    """The ``manifest.json`` of a built dataset."""
    path = Path(root) / MANIFEST_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing: {root} is not a complete rendered dataset")
    return json.loads(path.read_text())


def read_scenes(root: Path) -> dict[int, dict]:
    """Image id -> scene record of ``scenes.jsonl`` under a rendered root (single or clutter)."""
    path = Path(root) / "scenes.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing: {root} is not a rendered Cornell root")
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {record["image_id"]: record for record in records}
