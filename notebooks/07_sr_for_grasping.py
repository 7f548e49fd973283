# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 Super-resolution as the front end of a low-resolution grasp camera (beyond the thesis)
#
# The thesis joins its two chapters with one argument (Chapter I and the conclusion): a camera on the gripper
# is small and low-resolution, a camera far away sees little detail; super-resolution should let the grasp
# detector work from such images, and high resolution is what made the detector accurate (360 beat 224). The
# thesis never measures it. Here it is measured (`graspsr_lib.sr_grasp`):
#
# * **Cameras**: the 360x360 test crop (x1), MATLAB-bicubic x2 (180 px) and x4 (90 px), and a **low-cost**
#   x4 camera with the blur and noise of the NTIRE 2018 mild track (no shift), on the rendered test fold and
#   on the real reference Cornell images.
# * **Ways back to 360**: bicubic; EDSR, EDSR+ (self-ensemble), EDSR-PP (x2), EMBSR and EMBSR+ (self-ensemble),
#   each (a) as `04_div2k_sr` trained it on the photographs (its cached modules, by key) and (b) trained on
#   rendered Cornell-format scenes (the training objects of the scored fold only); and, as the competing
#   answer, a detector trained directly at the camera's resolution. The detector behind the front ends is
#   Ours(360) of `03_cornell_grasp_detection`, never retrained on SR outputs.
# * **The table** "grasp accuracy vs camera resolution" at Jaccard 25% and 35%, each row against bicubic by
#   paired per-image outcomes (the front-end rule, stated in the provenance), the SR cost in ms per frame on
#   this CPU beside each row; a row on a network that did not converge is "not testable at this budget".
# * **Robot check**: Table 2.2's protocol (primary, robot masked out) for Ours(360) with the robot camera
#   reduced x4, with bicubic and with the SR front end declared before the run, same seeds and poses, Wilson
#   intervals.
# * **Figure**: a rendered scene at x4 (and a real one when the real Cornell dataset is a source), bicubic vs
#   SR vs the 360 camera, with the detections.

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one SR iteration of small networks, two test images, one trial per method (set by the runner)
seed: int = 0  # seed of the low-cost camera, the ensemble subset, the SR patches and the trials [>= 0]
fold: int = 0  # object-wise fold of 03's cross-validation whose test fold is scored [>= 0]
max_test_images: int = 60  # test images per dataset, the first of the fold or reference set (0: all) [>= 0]
ensemble_images: int = 10  # declared fixed subset of test images of the self-ensembled rows (0: all) [>= 0]
rendered_sr_iterations: int = 1000  # iterations of each SR module trained on rendered scenes [>= 1]
rendered_validation_images: int = 4  # validation images of the fold held apart for the rendered SR modules [>= 1]
lowres_epochs: int = 0  # epochs of the low-resolution detectors (0: 03's epochs) [>= 0]
lowres_epochs_x4: int = 0  # epochs of the x4 (90 px) low-resolution detectors (0: lowres_epochs) [>= 0]
cost_repeats: int = 3  # timed frames per front end and scale (after one warm-up) [>= 1]
require_models: bool = False  # fail naming the cache key when 03's detectors are absent (else train what 03 would)
robot_repetitions: int = 5  # trials per object and method of the robot check (0: skip) [>= 0]
robot_front_end: str = "EMBSR (rendered scenes)"  # the robot check's SR front end (a label), declared before the run
robot_calibration_placements: int = 50  # automatic placements of the calibration (as in 06) [>= 1]
threads: int = 2  # torch threads [>= 1]

# %%
from pathlib import Path

import pandas as pd
import torch

from graspsr_lib import paths
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.cornell import find_cornell_root, load_cornell
from graspsr_lib.grasp.convergence import RULE as DETECTOR_CONVERGENCE_RULE
from graspsr_lib.grasp.detector_setup import TRAINING_NOTEBOOK, DetectorSetup, cached_transfer_detector
from graspsr_lib.grasp.inference import CropDetector
from graspsr_lib.grasp.sources import cornell_source, dataset_files
from graspsr_lib.grasp.training import as_cache, evaluation_samples, load_images, run_key
from graspsr_lib.report.run import open_run
from graspsr_lib.robot import trial_protocols as tp
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset
from graspsr_lib.runner.profiles import notebook_parameters
from graspsr_lib.sr.experiments import cached_fingerprints, resolve_device as resolve_sr_device
from graspsr_lib.sr.training import CONVERGENCE_RULE as SR_CONVERGENCE_RULE
from graspsr_lib.sr_grasp import cameras as cm
from graspsr_lib.sr_grasp import detectors as dt
from graspsr_lib.sr_grasp import front_ends as fe
from graspsr_lib.sr_grasp import photo_sr, rendered_sr, reports
from graspsr_lib.sr_grasp import resolution as rs
from graspsr_lib.sr_grasp import tables as tb
from graspsr_lib.sr_grasp import verdicts as vd
from graspsr_lib.sr_grasp.figure import scene_panels, x4_figure
from graspsr_lib.sr_grasp.robot_check import ReducedCameraMethod, robot_summary

run = open_run("07_sr_for_grasping", output_dir, profile)
run.set_seed(seed)
torch.set_num_threads(threads)
if dry_run:
    max_test_images, ensemble_images, rendered_sr_iterations, rendered_validation_images = 2, 1, 1, 1
    cost_repeats, robot_repetitions, robot_calibration_placements = 1, 1, 12
    lowres_epochs = lowres_epochs_x4 = 0  # the dry run's one epoch
detector_parameters = notebook_parameters(TRAINING_NOTEBOOK, profile)
setup = DetectorSetup.from_parameters(detector_parameters, dry_run=dry_run)
k_folds = 3 if dry_run else int(detector_parameters["k_folds"])
cache_root = paths.cache_dir()
THRESHOLDS = ["25", "35"]
protocol = {
    "cameras": {c.name: c.describe() for c in cm.CAMERAS},
    "metric": "rectangle metric: Jaccard > threshold and angle difference < 30 deg, top-1 grasp per image, on the "
              "label-free 360 crop (the low-resolution detector: the same crop at its size, rectangles scaled)",
    "front-end rule": vd.RULE, "sr convergence rule": SR_CONVERGENCE_RULE,
    "detector convergence rule": DETECTOR_CONVERGENCE_RULE,
    "lowres_detectors": (f"x2 {lowres_epochs}, x4 {lowres_epochs_x4 or lowres_epochs} epochs" if lowres_epochs
                         else "03's epochs") +
                        f" (03: fold {setup.config.epochs}, transfer {setup.transfer_config.epochs} epochs)",
    "self_ensemble_subset": f"{ensemble_images or 'all'} test images per dataset drawn with seed {seed}, the same "
                            "for every self-ensembled row (EDSR+, EMBSR+), paired with bicubic on those images",
    "sr_cost": f"median wall time of {cost_repeats} frames after one warm-up, torch threads {threads}, this CPU",
    "cpu": cpu_capabilities().as_record(), "detectors": {"from": f"{TRAINING_NOTEBOOK}, profile {profile!r}", **setup.as_dict()},
}

# %% [markdown]
# ## Data and detectors
#
# The rendered Cornell-format dataset, split as 03 splits it (object-wise, `k_folds` folds); fold `fold`'s
# test objects are scored and never trained on (neither by Ours(360) of that fold nor by the rendered SR
# modules nor by the low-resolution detectors). The real reference images are scored with 03's transfer
# Ours(360) (trained on the whole rendered dataset) and low-resolution detectors trained the same way.

# %%
rendered_root = build_rendered_dataset(RenderedDatasetParams.named(setup.rendered_dataset))
rendered = load_cornell(rendered_root)
run.record_source("rendered", role="source", kind="embedded", root=rendered_root, files=dataset_files(rendered))
images = dict(enumerate(load_images(rendered, depth=False)))
split = dt.fold_split(setup, rendered, k_folds=k_folds, fold=fold)
train_images = [images[int(i)] for i in split.train]
val_images = [images[int(i)] for i in split.val]
test_images = [images[int(i)] for i in split.test][: max_test_images or None]
ours_spec = setup.transfer_spec(ex.OURS_360)
fold_key = run_key(ours_spec, setup.config, rendered, split.train, split.val, device=setup.device)
if require_models and as_cache(cache_root).lookup(fold_key) is None:
    raise LookupError(f"Ours(360) of fold {fold}: not in the model cache under {fold_key.short}; run "
                      f"`graspsr run {TRAINING_NOTEBOOK} --profile {profile}` first")
ours_fold = dt.fold_detector(setup, ours_spec, rendered, split, images, cache_root)
ours_transfer = cached_transfer_detector(setup, ex.OURS_360, rendered, images, cache_root, profile=profile,
                                         train_if_absent=not require_models)
lowres_epochs_of = {2: lowres_epochs, 4: lowres_epochs_x4 or lowres_epochs}
lowres_fold = {s: dt.fold_detector(setup, dt.lowres_spec(setup, s), rendered, split, images, cache_root,
                                   epochs=lowres_epochs_of[s]) for s in (2, 4)}
lowres_whole = {s: dt.whole_dataset_detector(setup, dt.lowres_spec(setup, s), rendered, images, cache_root,
                                             epochs=lowres_epochs_of[s]) for s in (2, 4)}
for trained in [ours_fold, ours_transfer, *lowres_fold.values(), *lowres_whole.values()]:
    trained.model.cpu()
real_source = cornell_source(Path(data_dir)) if data_dir else None  # the real Cornell dataset, when a source
if real_source is not None and real_source.kind == "real":
    real_name, real_role, real_root = "cornell", "source", real_source.root
else:
    real_name, real_role = "cornell_reference", "reference"
    real_root = find_cornell_root(Path(reference_dir)) if reference_dir and Path(reference_dir).is_dir() else None
real = load_cornell(real_root) if real_root is not None else None
if real is not None:
    run.record_source(real_name, role=real_role, kind="real", root=real_root, files=dataset_files(real))
    real_images = load_images(real, depth=False)[: max_test_images or None]
else:
    run.record_source(real_name, role=real_role, kind="absent", root=None,
                      note="no real Cornell dataset or reference subset: the real half of the table is not run")
    real_images = []
print(f"rendered: {len(train_images)} training, {len(val_images)} validation, {len(test_images)} test images "
      f"(fold {fold} of {k_folds}); real: {len(real_images)} images")

# %% [markdown]
# ## The SR modules
#
# (a) 04's modules, found by the keys 04 gives them with its parameters in this profile (trained as 04 would
# when absent); (b) the same networks trained on the 360 crops of the fold's training objects, validation
# objects held apart for the convergence rule.

# %%
photo_parameters = notebook_parameters(photo_sr.SR_NOTEBOOK, profile)
settings = photo_sr.settings_from_parameters(photo_parameters)
if dry_run:
    settings = photo_sr.dry_run_settings(settings)
sr_cache = cache_root / "sr_modules"
photo_data = photo_sr.photo_data(photo_parameters, Path(data_dir) if data_dir else None, dry_run=dry_run)
run.record_source("sr_train", role="source", kind=photo_data.kind, root=photo_data.root,
                  files=photo_data.train_files.values(), note=photo_data.description)
sr_device = resolve_sr_device(photo_parameters["device"])  # 04's training device; inference runs on the CPU
cached_before = cached_fingerprints(sr_cache)  # what the cache held before this run (the from_cache column)
photo_modules = photo_sr.photo_modules(photo_data, settings, sr_cache, device=sr_device)
held = val_images[:rendered_validation_images]
hr_set = rendered_sr.rendered_hr_set(train_images, held, test_images)
rendered_settings = rendered_sr.rendered_settings(settings, iterations=rendered_sr_iterations,
                                                  n_validation=0 if dry_run else len(held))
rendered_modules = rendered_sr.rendered_modules(hr_set, rendered_settings, sr_cache, device=sr_device)
for module in [*photo_modules.values(), *rendered_modules.values()]:
    module.model.cpu()
modules_table = reports.modules_table({fe.PHOTOGRAPHS: photo_modules, fe.RENDERED: rendered_modules}, cached_before)
run.write_table(modules_table, "sr_modules", caption=(
    "The SR modules behind the front ends: where trained, network, scale, iterations, whether taken from the "
    "cache, and convergence by Chapter III's rule (validation PSNR on held-apart training-side images)"),
    protocol={**protocol, "settings_04": settings.as_dict(), "rendered_settings": rendered_settings.as_dict(),
              "photographs": photo_data.description, "rendered_training": f"360 crops of {len(train_images)} "
              f"training images of fold {fold}, the last {len(held)} validation images held apart"})
modules_table

# %% [markdown]
# ## The front ends and their cost
#
# The cost is measured on one frame of the camera's size (180 px for x2, 90 px for x4), here, on this CPU.

# %%
front_ends = {s: [fe.bicubic_front_end(s),
                  *fe.sr_front_ends(photo_modules, fe.PHOTOGRAPHS, s, settings),
                  *fe.sr_front_ends(rendered_modules, fe.RENDERED, s, settings)]
              for s in (2, 4)}
declared = fe.front_end_named(front_ends[4], robot_front_end)  # the robot check's and the figure's, checked now
costs = {(end.label, s): fe.cost_ms_per_frame(end, cm.CROP_SIZE_PX // s, repeats=cost_repeats, seed=seed)
         for s, ends in front_ends.items() for end in ends}
pd.Series(costs, name="ms per frame")

# %% [markdown]
# ## Detector convergence
#
# Ours(360) and the low-resolution detectors, each judged on its own test images by Chapter II's rule.

# %%
bf16 = bool(setup.precision["bf16"])
rendered_samples = evaluation_samples(test_images, cm.CROP_SIZE_PX)
rendered_ids = [i.image_id for i in test_images]
real_samples = evaluation_samples(real_images, cm.CROP_SIZE_PX)
real_ids = [i.image_id for i in real_images]
training_whole = list(images.values())
judge_rows, lowres, detector_problem = [], {"rendered": {}, "real": {}}, {}
for dataset, detector360, lows, samples, ids, train_for_trivial, tests in (
        ("rendered", ours_fold, lowres_fold, rendered_samples, rendered_ids, train_images, test_images),
        ("real", ours_transfer, lowres_whole, real_samples, real_ids, training_whole, real_images)):
    if not tests:
        continue
    for name, trained, scale in [("Ours(360)", detector360, 1), *((f"Ours({360 // s}) at the camera's resolution", t, s)
                                                                  for s, t in lows.items())]:
        camera = cm.CAMERAS[0] if scale == 1 else cm.camera_named(f"x{scale}")
        score = reports.detector_test_score(trained.model, samples, ids, camera, seed=seed, bf16=bf16)
        judged = dt.judged(trained, score, train_for_trivial, tests)
        if scale == 1 and not judged.convergence.converged:
            detector_problem[dataset] = f"Ours(360) did not converge ({judged.convergence.reason})"
        if scale > 1:
            lowres[dataset][scale] = rs.LowresDetector(trained.model, scale, judged.convergence.converged,
                                                       judged.convergence.reason)
        judge_rows.append(reports.detector_row(dataset, name, trained, judged))
detectors_table = pd.DataFrame(judge_rows)
run.write_table(detectors_table, "detectors", caption=(
    "The detectors of the table: test accuracy at Jaccard 25% on their own camera, the trivial baseline on the "
    "same images, convergence by Chapter II's rule and its reason, cache key and whether taken from the cache"),
    protocol=protocol)
detectors_table

# %% [markdown]
# ## Grasp accuracy vs camera resolution

# %%
results = []
for dataset, detector360, samples, ids in (("rendered", ours_fold, rendered_samples, rendered_ids),
                                           ("real", ours_transfer, real_samples, real_ids)):
    if not samples:
        continue
    result = rs.evaluate_dataset(rs.DatasetSetup(
        name=dataset, detector=detector360.model, samples=samples, image_ids=ids, cameras=cm.CAMERAS,
        front_ends=front_ends, lowres=lowres[dataset], thresholds=THRESHOLDS,
        ensemble_ids=rs.ensemble_subset(ids, ensemble_images, seed=seed), costs_ms=costs, seed=seed, bf16=bf16,
        detector_problem=detector_problem.get(dataset, "")))
    results.append(result)
long = pd.concat([r.table for r in results], ignore_index=True)
per_image = pd.concat([r.outcomes for r in results], ignore_index=True)
table = tb.resolution_table(long, [c.name for c in cm.CAMERAS], THRESHOLDS)
sentence = tb.conclusion(long, "25")
verdicts = {"conclusion (Jaccard 25%)": sentence, "conclusion (Jaccard 35%)": tb.conclusion(long, "35")}
if caveat := tb.ensemble_caveat(long, "25"):
    verdicts["self-ensembled rows"] = caveat
run.write_table(table, "grasp_accuracy_vs_resolution", caption=(
    "Grasp accuracy (%) vs camera resolution: rows = the way back to 360 (and where its networks were trained), "
    "columns = camera (x1, x2, x4, low-cost) and Jaccard threshold, on the rendered test fold and the real "
    "reference images; each row's verdict against bicubic on the same images by the front-end rule; SR cost in "
    "ms per frame on this CPU (x2: 180 px, x4: 90 px input)"),
    protocol=protocol, verdicts=verdicts, sources=["rendered", "sr_train"])
run.write_table(long, "resolution_comparisons", caption=(
    "Every comparison of the table: accuracy, bicubic on the same images, gain (points), discordant images, "
    "McNemar's p and the verdict, per dataset, camera, row and threshold"), protocol=protocol)
run.write_table(per_image, "resolution_outcomes", caption=(
    "Per test image: scorable and whether the top-1 grasp is correct at each Jaccard threshold, per dataset, "
    "camera and row (the paired outcomes of the verdicts)"), protocol=protocol)
print(sentence, caveat)
table

# %% [markdown]
# ## Robot check
#
# Table 2.2's primary protocol (06's: top-1 grasp, the camera's own scale, robot masked out) for Ours(360) at
# the full camera, with the robot camera reduced x4 and bicubic, and with the SR front end declared before the
# run (`robot_front_end`: by default EMBSR, the thesis's chain, trained on rendered scenes, the robot's domain;
# never chosen by its accuracy on the test images above), same seeds and poses. The detectors run on torch.

# %%
TRIAL_BACKEND = "torch"  # as in 06: the trials run the detectors on torch
if robot_repetitions > 0:
    ours_method = CropDetector(ours_transfer.model, "Ours(360)", backend=TRIAL_BACKEND)
    methods = [ours_method, ReducedCameraMethod(ours_method, front_ends[4][0], "Ours(360), x4 camera + bicubic"),
               ReducedCameraMethod(ours_method, declared, f"Ours(360), x4 camera + {declared.label}")]
    trial_protocol = tp.declared_protocols("none")[0]
    config = tr.TrialConfig(repetitions=robot_repetitions, seed=seed, calibration_placements=robot_calibration_placements,
                            view=trial_protocol.view)
    calibration = tr.calibrate_setup(config)
    objects = ["candy"] if dry_run else list(tr.NOVEL_OBJECT_ORDER)
    trials = tr.run_trials(methods, objects, config, calibration=calibration)
    success = tr.success_table(trials)
    robot = robot_summary(success, methods[1].name)
    run.record_source("robot_simulation", role="source", kind="embedded", root=None,
                      note="PyBullet workspace of 06: 4-axis arm, D435-like camera, the six novel objects")
    robot_protocol = {**protocol, "trial": config.as_dict(), "protocol": trial_protocol.as_dict(), "objects": objects,
                      "front_end": declared.label, "front_end_choice": "declared before the run (parameter "
                      "robot_front_end), not chosen on test accuracy", "detector_backend": TRIAL_BACKEND,
                      "interval": "95% Wilson score interval"}
    run.write_table(success, "robot_check", caption=(
        f"Robot check: grasp success per object and method ({robot_repetitions} trials each, same poses), % with its "
        "95% Wilson interval, Ours(360) at the full camera, with the camera reduced x4 and bicubic, and with the "
        f"declared SR front end ({declared.label})"), protocol=robot_protocol, sources=["robot_simulation"])
    run.write_table(robot, "robot_check_summary", caption=(
        "Robot check, average over objects: success %, 95% Wilson interval, difference from the x4 + bicubic "
        "method and whether the intervals overlap"), protocol=robot_protocol, sources=["robot_simulation"])
    display_robot = robot
else:
    run.record_not_run("robot_check", kind="table", caption="Robot check with the camera reduced x4",
                       reason="robot_repetitions = 0")
    display_robot = None
display_robot

# %% [markdown]
# ## Figure: a scene at x4
#
# The x4 camera view, bicubic, the declared SR front end (`robot_front_end`) and the 360 camera, with Ours(360)'s
# top 3 detections (thick: the top-1, green when correct at Jaccard 25%). Figures draw the sources only (never
# the real reference subsets), so the real scene is drawn only when the real Cornell dataset is this run's source
# (found under `data_dir`; it is then also the real half of the table, scored by the transfer Ours(360)).

# %%
scored = [k for k, s in enumerate(rendered_samples) if s.scorable]
shown = scored[0] if scored else 0
scene = scene_panels(ours_fold.model, rendered_samples[shown], cm.camera_named("x4"), [front_ends[4][0], declared],
                     seed=seed, image_id=rendered_ids[shown])
rows = [(f"rendered test image {rendered_ids[shown]}", rendered_samples[shown], scene)]
real_scored = [k for k, s in enumerate(real_samples) if s.scorable]
if real_role == "source" and real_scored:  # a real scene is drawn only from a real source, never a reference subset
    k = real_scored[0]
    rows.append((f"real Cornell image {real_ids[k]}", real_samples[k],
                 scene_panels(ours_transfer.model, real_samples[k], cm.camera_named("x4"), [front_ends[4][0], declared],
                              seed=seed, image_id=real_ids[k])))
real_part = f" and a real Cornell scene (image {real_ids[real_scored[0]]}, transfer Ours(360))" if len(rows) > 1 else ""
real_note = "" if len(rows) > 1 else ("; the real scene is drawn only when the real Cornell dataset is a source "
                                      "(data-dir), never from the reference subset")
fig = x4_figure(rows)
run.write_figure(fig, "fig_x4_scene", caption=(
    f"A rendered test scene (image {rendered_ids[shown]}, fold {fold}){real_part} seen by the x4 camera, brought "
    f"back by bicubic and by {declared.label}, beside the 360 camera, with Ours(360)'s top-3 detections (thick: top-1, "
    f"green correct / red wrong at Jaccard 25%; grey: ground truth){real_note}"),
    protocol=protocol, sources=["rendered", *(["cornell"] if len(rows) > 1 else [])])
run.finish()
