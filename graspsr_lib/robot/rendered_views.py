"""One object's views and one clutter scene of the rendered dataset: scene, drop, camera, render, labels.

The per-task work of :func:`graspsr_lib.robot.rendered_dataset.build_rendered_dataset` (which documents the
dataset); a task's result is an :class:`ObjectViews` of finished views, written by the build.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np
import pybullet as p

from graspsr_lib.grasp.cornell import inpaint_depth
from graspsr_lib.robot import camera, cornell_scene, dataset_objects, families, labeller, objects, scene

if TYPE_CHECKING:
    from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams

ABLATIONS: tuple[str, ...] = ("textures", "lighting", "colour_model", "families")
"""Parts of the ``families`` renderer an ablation arm switches off (:attr:`RenderedDatasetParams.ablate`):
``textures``: each object one flat muted colour instead of printed atlases; ``lighting``: one fixed light
(:func:`cornell_scene.fixed_lighting`) instead of random direction, intensity and colour temperature;
``colour_model``: the rendered frame without the Kinect colour model (no white balance, cast, exposure, tone
curve, blur or noise; JPEG stays); ``families``: the earlier pool's scaled meshes instead of the object
families, in the same Cornell scene and look."""
CLUTTER_OBJECT_ID_BASE = 10000
LABELLER_SEED_TAG = 1
"""Seed streams: ``[seed, 1, task, view]`` label; the quality check uses ``[seed, 2, ...]`` (never 1)."""


class RenderedDatasetError(RuntimeError):
    """Building the rendered dataset failed; the message names the object and the seed."""


@dataclass
class _Scene:
    client: int
    table: int
    handle: labeller.GripperHandle


def _build_scene(seed: list[int], rng: np.random.Generator, gripper: labeller.LabellingGripper,
                 generator: str = "pool") -> _Scene:
    """A fresh client: for ``families`` the Cornell scene (:func:`cornell_scene.build_cornell_scene`), for
    ``pool`` a table (random size, light colour, texture, position), floor, sometimes a back board; and the
    parked labelling gripper."""
    client = scene.connect(seed=int(np.random.SeedSequence(seed).generate_state(1)[0]))
    if generator == "families":
        built = cornell_scene.build_cornell_scene(client, rng)
        return _Scene(client, built.plate, labeller.load_gripper(client, gripper))
    size = (float(rng.uniform(0.9, 1.3)), float(rng.uniform(0.7, 1.0)))
    centre = (float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.12, 0.12)))
    table = scene.add_table(client, size=size, centre=centre, yaw_deg=float(rng.uniform(-8, 8)), rng=rng)
    scene.add_floor(client, height=-float(rng.uniform(0.6, 0.8)), rng=rng)
    if rng.random() < 0.5:
        scene.add_backdrop(
            client, distance_m=centre[1] + size[1] / 2 + float(rng.uniform(0.0, 0.1)),
            height_m=float(rng.uniform(0.3, 0.7)), yaw_deg=float(rng.uniform(-10, 10)),
            colour=scene.random_light_colour(rng),
        )
    return _Scene(client, table, labeller.load_gripper(client, gripper))


def _dataset_camera(params: RenderedDatasetParams, rng: np.random.Generator, target_xy: np.ndarray) -> camera.CameraSpec:
    """A randomised Kinect-like camera aimed near ``target_xy`` on the table (leaning back towards -y), then
    re-aimed so that ``target_xy`` appears about :attr:`RenderedDatasetParams.object_image_offset_px` from the
    image centre, where Cornell's objects sit."""
    target = (float(target_xy[0] + rng.uniform(-0.06, 0.06)), float(target_xy[1] + rng.uniform(-0.05, 0.05)), 0.0)
    image_noise = camera.ImageNoise(
        blur_sigma_px=float(rng.uniform(0.3, 1.0)), gain_jitter=0.02, noise_std=float(rng.uniform(1.0, 4.0))
    )
    pose = {"distance_m": float(rng.uniform(*params.camera_distance_m)),
            "tilt_deg": float(rng.uniform(*params.camera_tilt_deg)),
            "azimuth_deg": float(-90 + rng.uniform(-20, 20)),
            "roll_deg": float(rng.uniform(*params.camera_roll_deg))}
    spec = camera.kinect_dataset_camera(**pose, target=target, image_noise=image_noise)
    du, dv = params.object_image_offset_px
    if du == 0.0 and dv == 0.0:
        return spec
    k = spec.intrinsics
    ray = camera.pixel_rays(spec, np.array([[k.cx - du, k.cy - dv]]))[0]
    eye = np.asarray(spec.pose.eye)
    aim = eye + ray * (-eye[2] / ray[2])
    return camera.kinect_dataset_camera(**pose, target=(float(aim[0]), float(aim[1]), 0.0), image_noise=image_noise)


@dataclass(frozen=True)
class _Look:
    """How a view is lit and how its colour is recorded: the light, and the light colour the Kinect colour
    model corrects (``None``: the camera's own image noise, the ``pool`` generator)."""

    lighting: camera.Lighting
    light_rgb: np.ndarray | None


def _view_look(params: RenderedDatasetParams, rng: np.random.Generator) -> _Look:
    if params.generator != "families":
        return _Look(camera.Lighting.random(rng), None)
    lighting, light_rgb = cornell_scene.random_lighting(rng)
    if "lighting" in params.ablate:
        lighting, light_rgb = cornell_scene.fixed_lighting()
    return _Look(lighting, None if "colour_model" in params.ablate else light_rgb)


def load_view_object(params: RenderedDatasetParams, client: int, obj: dataset_objects.DatasetObject,
                     rng: np.random.Generator) -> int:
    """Create ``obj`` at 0.5 m with random surfaces (the body id); under the ``textures`` ablation an object
    of the families gets one flat muted colour instead of its printed atlas."""
    if "textures" not in params.ablate or not isinstance(obj, families.FamilyObject):
        return dataset_objects.load_dataset_object(client, obj, (0, 0, 0.5), rng=rng)
    body = families.load_family_object(client, obj, (0, 0, 0.5), rng=None)
    colour = np.clip(rng.uniform(0.15, 0.85, 3) * rng.uniform(0.6, 1.0), 0.0, 1.0)
    p.changeVisualShape(body, -1, rgbaColor=[*colour.tolist(), 1.0], physicsClientId=client)
    return body


def _view_camera(params: RenderedDatasetParams, rng: np.random.Generator, target_xy: np.ndarray) -> camera.CameraSpec:
    """:func:`_dataset_camera`; for ``families`` without the camera's image noise (the Kinect colour model
    replaces it)."""
    spec = _dataset_camera(params, rng, target_xy)
    return replace(spec, image_noise=camera.ImageNoise.none()) if params.generator == "families" else spec


def _sensor_outputs(spec: camera.CameraSpec, frame: camera.RGBD, rng: np.random.Generator,
                    look: _Look | None = None) -> tuple[np.ndarray, np.ndarray]:
    """RGB (through the Kinect colour model when ``look`` has a light colour) after a JPEG round trip
    (quality 80-95) and Cornell-style depth (range, holes inpainted)."""
    colour = frame.rgb
    if look is not None and look.light_rgb is not None:
        colour = cornell_scene.KinectColour.random(rng).apply(frame.rgb, look.light_rgb, rng)
    quality = int(rng.integers(80, 96))
    ok, encoded = cv2.imencode(".jpg", cv2.cvtColor(colour, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    rgb = cv2.cvtColor(cv2.imdecode(encoded, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) if ok else colour
    depth = inpaint_depth(camera.range_from_depth(spec, frame.depth))
    return rgb, depth


def _pose_record(client: int, body: int) -> dict:
    position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=client)
    return {"position": list(position), "orientation": list(orientation)}


def _grasps_record(grasps: list[labeller.WorldGrasp]) -> list[dict]:
    return [asdict(g) for g in grasps]


def _on_table(client: int, body: int, table: int) -> bool:
    return bool(p.getContactPoints(body, table, physicsClientId=client))


@dataclass
class _View:
    """One finished image before it gets its id: arrays plus the scene record."""

    rgb: np.ndarray
    depth: np.ndarray
    positives: np.ndarray
    negatives: np.ndarray
    record: dict
    seconds: float
    cpu_seconds: float


@dataclass
class ObjectViews:
    """What one object task produced: its views, or why it was excluded, and per-view notes."""

    object_id: int
    name: str
    views: list[_View]
    excluded: str | None = None
    dropped_views: list[str] = field(default_factory=list)


def render_object_views(
    params: RenderedDatasetParams, obj: dataset_objects.DatasetObject, n_views: int, *, render=camera.render
) -> ObjectViews:
    """Render and label ``n_views`` views of one pool object (the per-object task of the build).

    An object whose smallest jaw-line extent exceeds the gripper's opening is excluded (reported, not an
    error); views where the object left the table or got no positive are dropped and noted.

    Raises:
        RenderedDatasetError: a PyBullet or render failure, naming the object and the seed.
    """
    result = ObjectViews(obj.object_id, obj.name, [])
    gripper = params.gripper
    for view in range(n_views):
        seed = [params.seed, LABELLER_SEED_TAG, obj.object_id, view]
        rng = np.random.default_rng(seed)
        start, cpu_start = time.perf_counter(), time.process_time()
        try:
            built = _build_scene(seed, rng, gripper, params.generator)
        except (p.error, scene.SceneError) as error:
            raise RenderedDatasetError(f"object {obj.name} (id {obj.object_id}), seed {seed}: {error}") from error
        try:
            c = built.client
            body = load_view_object(params, c, obj, rng)
            friction = float(rng.uniform(*params.object_friction))
            drop_xy = rng.uniform(-0.08, 0.08, 2)
            objects.drop_to_rest(c, body, rng, xy=drop_xy)
            if not _on_table(c, body, built.table):
                result.dropped_views.append(f"view {view}: object left the table")
                continue
            rest = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=c)[0])
            spec = _view_camera(params, rng, rest[:2])
            look = _view_look(params, rng)
            frame = render(c, spec, rng, lighting=look.lighting)
            hmap = labeller.height_map(spec, frame, body)
            if hmap is None:
                result.dropped_views.append(f"view {view}: object not visible")
                continue
            smallest = labeller.min_graspable_width(hmap, gripper)
            limit = gripper.max_opening_m - 2 * params.labelling.clearance_m[0]
            if smallest > limit:
                result.excluded = (
                    f"too large for the gripper: narrowest jaw-line extent {smallest * 1000:.0f} mm exceeds the "
                    f"{gripper.max_opening_m * 1000:.0f} mm opening less clearance ({limit * 1000:.0f} mm)"
                )
                result.views = []
                return result
            state = p.saveState(physicsClientId=c)
            labels = labeller.label_view(
                built.handle, body, spec, frame, state, rng, params.labelling, base_friction=friction
            )
            if not labels.positives:
                result.dropped_views.append(f"view {view}: no positive among {labels.candidates} candidates")
                continue
            rgb, depth = _sensor_outputs(spec, frame, rng, look)
            record = {
                "object": asdict(obj),
                **_pose_record(c, body),
                "friction": friction,
                "camera": camera.spec_to_dict(spec),
                "seed": seed,
                "positives_world": _grasps_record(labels.positives),
                "negatives_world": _grasps_record(labels.negatives),
                "executions": labels.executions,
                "candidates": labels.candidates,
                "outcomes": labels.outcomes,
            }
            result.views.append(
                _View(rgb, depth, labels.positive_rectangles, labels.negative_rectangles, record,
                      time.perf_counter() - start, time.process_time() - cpu_start)
            )
        except (p.error, camera.RenderError, objects.ObjectError, scene.SceneError) as error:
            raise RenderedDatasetError(f"object {obj.name} (id {obj.object_id}), seed {seed}: {error}") from error
        finally:
            scene.disconnect(built.client)
    return result


CLUTTER_MAX_EXTENT_M = 0.25
"""Clutter scenes use pool objects no longer than this (the largest size family's limit)."""
CLUTTER_ATTEMPTS = 3


def render_clutter_view(params: RenderedDatasetParams, pool: list[dataset_objects.DatasetObject],
                        index: int) -> ObjectViews:
    """One multi-object scene: ``params.clutter_objects`` pool objects (at most :data:`CLUTTER_MAX_EXTENT_M`
    long) dropped close together, every object on the table labelled with the others as obstacles. A scene
    without any positive is drawn again with the next seed, up to :data:`CLUTTER_ATTEMPTS` times."""
    scene_id = CLUTTER_OBJECT_ID_BASE + index
    result = ObjectViews(scene_id, "clutter", [])
    candidates = [o for o in pool if max(o.extents_m) <= CLUTTER_MAX_EXTENT_M]
    for attempt in range(CLUTTER_ATTEMPTS):
        seed = [params.seed, LABELLER_SEED_TAG, scene_id, attempt]
        view = _clutter_attempt(params, candidates, seed)
        if view is not None:
            result.name = f"clutter_{len(view.record['objects'])}objects"
            result.views.append(view)
            return result
        result.dropped_views.append(f"clutter scene {index} attempt {attempt}: no positive")
    return result


def _clutter_attempt(params: RenderedDatasetParams, pool: list[dataset_objects.DatasetObject],
                     seed: list[int]) -> _View | None:
    rng = np.random.default_rng(seed)
    count = int(rng.integers(params.clutter_objects[0], params.clutter_objects[1] + 1))
    chosen = [pool[int(k)] for k in rng.choice(len(pool), size=min(count, len(pool)), replace=False)]
    names = ", ".join(o.name for o in chosen)
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        built = _build_scene(seed, rng, params.gripper, params.generator)
    except (p.error, scene.SceneError) as error:
        raise RenderedDatasetError(f"clutter scene ({names}), seed {seed}: {error}") from error
    try:
        c = built.client
        bodies = []
        for obj in chosen:
            body = load_view_object(params, c, obj, rng)
            objects.drop_to_rest(c, body, rng, xy=rng.uniform(-0.16, 0.16, 2))
            bodies.append(body)
        scene.step(c, 120)
        on_table = [(o, b) for o, b in zip(chosen, bodies) if _on_table(c, b, built.table)]
        if not on_table:
            return None
        centre = np.mean([p.getBasePositionAndOrientation(b, physicsClientId=c)[0][:2] for _, b in on_table], axis=0)
        spec = _view_camera(params, rng, centre)
        look = _view_look(params, rng)
        frame = camera.render(c, spec, rng, lighting=look.lighting)
        state = p.saveState(physicsClientId=c)
        friction = float(np.mean(params.object_friction))
        positives, negatives, owners_pos, owners_neg, per_object = [], [], [], [], []
        for obj, body in on_table:
            others = [b for _, b in on_table if b != body]
            labels = labeller.label_view(
                built.handle, body, spec, frame, state, rng, params.clutter_labelling,
                base_friction=friction, obstacles=others,
            )
            positives.append(labels.positive_rectangles)
            negatives.append(labels.negative_rectangles)
            owners_pos += [obj.object_id] * len(labels.positives)
            owners_neg += [obj.object_id] * len(labels.negatives)
            per_object.append({"object": asdict(obj), **_pose_record(c, body),
                               "positives_world": _grasps_record(labels.positives),
                               "negatives_world": _grasps_record(labels.negatives)})
        if not owners_pos:
            return None
        rgb, depth = _sensor_outputs(spec, frame, rng, look)
        record = {"objects": per_object, "camera": camera.spec_to_dict(spec), "seed": seed,
                  "positive_objects": owners_pos, "negative_objects": owners_neg, "friction": friction}
        return _View(rgb, depth, np.concatenate(positives), np.concatenate(negatives), record,
                     time.perf_counter() - start, time.process_time() - cpu_start)
    except (p.error, camera.RenderError, objects.ObjectError, scene.SceneError) as error:
        raise RenderedDatasetError(f"clutter scene ({names}), seed {seed}: {error}") from error
    finally:
        scene.disconnect(built.client)
