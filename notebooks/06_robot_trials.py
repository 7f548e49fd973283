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
# # 06 Robot grasp trials with six novel objects (Table 2.2, Fig 2.9)
#
# The thesis's grasp experiment (Section 2.3.2) in the simulated workspace: a Dobot-Magician-like 4-axis arm
# with its 27.5 mm gripper, a RealSense-D435-like camera, the learned vision-to-robot calibration of
# `02_calibration`, and six small novel objects (`graspsr_lib.robot.objects.NOVEL_OBJECTS`, never in any
# training set). Each object is dropped `repetitions` times at a random pose with its whole outline inside the
# arm's reach (`graspsr_lib.robot.placement`: a grasp on an object's far end is never out of reach); the 360x360
# workspace crop becomes the detector's input (below), the method's top grasp is mapped with the learned
# calibration, the gripper opens to its maximum, closes, lifts, and the trial succeeds when the object is held for 3 s
# (`graspsr_lib.robot.trials`).
#
# * **No robot in the input**: the camera sees the arm's fixed base. Every pixel whose learned-map robot
#   position lies outside the learned workspace (the calibration placements' bounding box, grown by
#   `workspace_margin_mm`) is replaced by the table's median colour and plane depth before any method sees the
#   image (`graspsr_lib.robot.detector_view`); each trial records the arm pixels left in its input (0) and
#   whether its grasp lies on the arm.
# * **Scale**: by **resampling** (not by moving the camera: the calibration stays that of `02`): the matched-scale
#   variant shows the detector the crop resampled about its centre to the rendered training data's 1.90 mm/px
#   (the camera sees about 1.22 mm/px), padded to 360x360 with the same fill as the mask.
#
# * **Methods**: our reimplementations of Lenz et al. (sliding-window candidates ranked by a small learned
#   classifier) and of Redmon et al.'s MultiGrasp (AlexNet-style grid regression), each first validated on
#   the Cornell-format data; Ours(224) and Ours(360) (Darknet-19, offset, RGB) from `03`'s model cache, trained
#   on the whole rendered dataset. Two reference rows frame the physics: a random grasp on the object's mask
#   (floor) and an oracle executing the best physics-verified grasp (ceiling).
# * **Table 2.2** with the thesis's values and 95% Wilson intervals (lower bounds in the table); the failure
#   breakdown and why grasps missed, read from the depth each plan was made from (the object under an open
#   finger: wider than the 27.5 mm gripper there; nothing between the jaws; or between the jaws); **Fig 2.9**
#   (the candy: the top-5 detections of the four methods with their probabilities on the same detector input,
#   and the executed grasp); a trial strip seen by a side camera (approach, close, lift, hold); **beyond the
#   thesis**: cluttered heaps.
# * `graspsr calibrate SAMPLES.csv` and `graspsr detect --calibration MAP --intrinsics ...` run the same
#   calibration, detector input and grasp planning on a user's own robot (`graspsr_lib.robot.calibrated_detect`).

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one repetition, one object, the smoke dataset (set by the runner)
seed: int = 0  # seed of the trials and of the Lenz and MultiGrasp training [>= 0]
repetitions: int = 10  # trials per object and method (the thesis: 5) [>= 1]
hold_s: float = 3.0  # the object must stay lifted this long, seconds [> 0]
calibration_placements: int = 50  # automatic placements of the calibration (as in 02) [>= 1]
require_03_models: bool = False  # fail naming the cache key when 03's detectors are absent (else train what 03 would)
lenz_epochs: int = 8  # epochs of the Lenz classifier [>= 1]
multigrasp_epochs: int = 6  # epochs of MultiGrasp [>= 1]
multigrasp_width: float = 0.25  # channel multiplier of the MultiGrasp network [> 0]
variant: str = "matched_scale"  # the one declared variant of the primary protocol [one of: none, matched_scale]
variant_mm_per_px: float = 0.0  # detector-input scale of the matched-scale variant, mm/px (0: the rendered training data's) [>= 0]
workspace_margin_mm: float = 50.0  # the learned workspace grown by this much is shown, the rest masked, mm [>= 0]
floor_limit_pct: float = 20.0  # above this random-grasp success the scene counts as too forgiving, % [0, 100]
clutter_heaps: int = 5  # cluttered heaps per method (0: skip) [>= 0]
clutter_objects: int = 4  # objects per heap [>= 1]
threads: int = 2  # torch threads [>= 1]

# %%
import time
from dataclasses import replace

import numpy as np
import pandas as pd
import torch

from graspsr_lib import paths
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.baseline_training import evaluate_on_cornell
from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.grasp.detector_setup import TRAINING_NOTEBOOK, DetectorSetup, cached_transfer_detector
from graspsr_lib.grasp.inference import CropDetector
from graspsr_lib.grasp.lenz import LenzConfig, cached_lenz
from graspsr_lib.grasp.multigrasp import MultiGraspConfig, cached_multigrasp
from graspsr_lib.grasp.sources import dataset_files
from graspsr_lib.grasp.training import load_images
from graspsr_lib.report.run import open_run
from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot import trial_protocols as tp
from graspsr_lib.robot.clutter_trials import clutter_summary, run_clutter_trial
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset
from graspsr_lib.robot.trial_figures import fig_2_9, trial_strip
from graspsr_lib.runner.profiles import notebook_parameters

run = open_run("06_robot_trials", output_dir, profile)
run.set_seed(seed)
torch.set_num_threads(threads)
objects = list(tr.NOVEL_OBJECT_ORDER)
if dry_run:
    repetitions, calibration_placements = 1, 12  # one trial per object and method
    lenz_epochs, multigrasp_epochs, clutter_heaps, objects = 1, 1, 1, ["candy"]
# Ours(224) and Ours(360) are 03's transfer detectors: their setup (data, training, precision, device) comes
# from 03's parameters in this profile, and they are looked up in the model cache by the key 03 gives them.
setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, profile), dry_run=dry_run)
rendered_dataset = setup.rendered_dataset
protocols = tp.declared_protocols(variant, variant_mm_per_px=variant_mm_per_px, margin_mm=workspace_margin_mm)
config = tr.TrialConfig(repetitions=repetitions, hold_s=hold_s, seed=seed, calibration_placements=calibration_placements,
                        view=protocols[0].view)
cache_root = paths.cache_dir()
protocol = {"trial": config.as_dict(), "objects": objects, "protocols": [p.as_dict() for p in protocols],
            "success": f"object held above half the achieved lift for {hold_s} s after closing and lifting",
            "gripper": "opens to its maximum 27.5 mm (the thesis's known w); the predicted width is only reported",
            "calibration": f"affine LASSO map from {calibration_placements} automatic placements (as in 02), never "
                           "the simulator's camera model",
            "interval": "95% Wilson score interval"}

# %% [markdown]
# ## The detectors, and their validation on Cornell-format data

# %%
rendered_root = build_rendered_dataset(RenderedDatasetParams.named(rendered_dataset))
rendered = load_cornell(rendered_root)
run.record_source("rendered", role="source", kind="embedded", root=rendered_root, files=dataset_files(rendered))
run.record_source("robot_simulation", role="source", kind="embedded", root=None,
                  note="PyBullet workspace: 4-axis arm, D435-like camera, the six novel objects")
images = dict(enumerate(load_images(rendered, depth=True)))
ours = {row: cached_transfer_detector(setup, row, rendered, images, cache_root, profile=profile,
                                      train_if_absent=not require_03_models)
        for row in (ex.OURS_224, ex.OURS_360)}
for trained in ours.values():
    trained.model.cpu()  # the trials run on the CPU, wherever 03 trained
print({row.label(): t.record["from_cache"] for row, t in ours.items()}, "(True: reused from 03's cache)")
protocol["detector_cache_keys"] = {row.label(): t.record["key"] for row, t in ours.items()}
protocol["detectors"] = {"from": f"{TRAINING_NOTEBOOK}, profile {profile!r}", **setup.as_dict()}
lenz_config = LenzConfig(seed=seed, epochs=lenz_epochs)
multigrasp_config = MultiGraspConfig(seed=seed, epochs=multigrasp_epochs, width_mult=multigrasp_width)

validation = ex.fold_splits(rendered, "object", k=5, seed=seed, val_fraction=0.0)[0]
train_part = np.concatenate([validation.train, validation.val])
baseline_scores = []
for name, build in (("Lenz (ours)", lambda idx: cached_lenz(rendered, idx, lenz_config, cache_root)),
                    ("MultiGrasp (ours)", lambda idx: cached_multigrasp(rendered, idx, multigrasp_config, cache_root))):
    scores = evaluate_on_cornell(build(train_part), rendered, validation.test)
    baseline_scores.append({"method": name, "split": "object-wise fold 0 of 5", "n_test": len(validation.test),
                            **{ex.THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}})
thesis_21 = thesis_table("table_2_1").set_index("method")
for entry, thesis_name in zip(baseline_scores, ("Lenz [15]", "Redmon [17]")):
    entry["thesis_object_25"] = float(thesis_21.loc[thesis_name, "object_25"])
    entry["thesis_row"] = thesis_name
lenz = cached_lenz(rendered, np.arange(len(rendered)), lenz_config, cache_root)
multigrasp_model = cached_multigrasp(rendered, np.arange(len(rendered)), multigrasp_config, cache_root)
validation_table = pd.DataFrame(baseline_scores)
run.write_table(validation_table, "baselines_on_cornell_format", caption=(
    "Lenz and MultiGrasp reimplementations validated on the rendered Cornell-format data (object-wise fold 0 of "
    "5, top-1 rectangle-metric accuracy %), beside the thesis's Table 2.1 object-wise 25% value for them"),
    thesis_ref="Table 2.1", protocol={"lenz": lenz_config.as_dict(), "multigrasp": multigrasp_config.as_dict()})
validation_table

# %% [markdown]
# ## The declared protocols
#
# Named here, before any trial runs, and written as a table: the **primary** protocol is the thesis's (the
# method's top-1 grasp, executed; the image at the camera's own scale, no rescaling), with the robot masked out
# of the detector's input; at most one **variant** (`variant`), the same with the input resampled to the
# training data's mm/px. The reference rows (random grasp on the mask, oracle) never see the detector input, so
# they run in the primary protocol only.

# %%
protocol_table = tp.protocol_table(protocols)
run.write_table(protocol_table, "protocols", caption="The declared protocols of the trials (written before the run)",
                thesis_ref="Section 2.3.2", protocol=protocol)
protocol_table

# %% [markdown]
# ## The trials (Table 2.2)

# %%
# The trials run the detectors on torch, pinned (graspsr_lib.grasp.export.trial_backend would allow another
# runtime only with the identical top-k on every trial image); the backend is recorded in the protocol.
TRIAL_BACKEND = "torch"
methods = [lenz, multigrasp_model, CropDetector(ours[ex.OURS_224].model, "Ours(224)", backend=TRIAL_BACKEND),
           CropDetector(ours[ex.OURS_360].model, "Ours(360)", backend=TRIAL_BACKEND)]
thesis_names = {"Lenz (ours)": "Lenz*", "MultiGrasp (ours)": "Redmon*", "Ours(224)": "Ours(224)",
                "Ours(360)": "Ours(360)"}
references = tr.reference_methods(seed)
tic = time.perf_counter()
calibration = tr.calibrate_setup(config, progress=True)
calibration_seconds = time.perf_counter() - tic
print(f"calibration: {calibration.n_samples} placements found, held-out error {calibration.held_out}, "
      f"{calibration.mm_per_px(np.array([179.5, 179.5])):.3f} mm/px at the crop centre ({calibration_seconds:.0f} s)")
runs = {}
for declared in protocols:
    tic = time.perf_counter()
    chosen = [*methods, *references] if declared.primary else methods
    runs[declared.name] = tr.run_trials(chosen, objects, replace(config, view=declared.view), calibration=calibration)
    print(f"{declared.name}: {len(runs[declared.name])} trials in {time.perf_counter() - tic:.0f} s")
trials = tp.label_trials(runs)
timing = tp.trial_timing(runs)
tp.check_no_arm_in_inputs(trials)
thesis_22 = thesis_table("table_2_2")
tables = {name: tp.table_with_thesis(tr.success_table(rows), thesis_22, thesis_names) for name, rows in runs.items()}
primary = protocols[0].name
run.write_table(tables[primary], "table_2_2", caption=(
    f"Table 2.2 (primary protocol: {protocols[0].description}): grasp success per object ({repetitions} trials each) "
    "and method, % with its 95% Wilson interval (ci_low_pct is the lower bound), beside the thesis's values "
    "(random-on-mask floor and physics-verified oracle have no thesis value)"),
    thesis_ref="Table 2.2", protocol={**protocol, "protocol": protocols[0].as_dict(), "detector_backend": TRIAL_BACKEND,
                                      "calibration_held_out": calibration.held_out, "timing": timing.to_dict("records")})
for declared in protocols[1:]:
    run.write_table(tables[declared.name], f"table_2_2_{declared.name}", caption=(
        f"Table 2.2, variant {declared.name} ({declared.description}): success %, 95% Wilson interval, thesis values"),
        thesis_ref="Table 2.2", protocol={**protocol, "protocol": declared.as_dict()})
summary = tp.protocol_summary(tables)
run.write_table(summary, "protocol_summary", caption=(
    "Average success per protocol and method with the 95% Wilson interval and its lower bound, and whether the "
    "thesis's ordering Ours(360) >= Ours(224) > MultiGrasp, Lenz holds in the measured rates"),
    thesis_ref="Table 2.2", protocol=protocol)
print(tp.ordering_sentence(summary))
tr.success_matrix(tables[primary])

# %%
failures = pd.concat([tr.failure_breakdown(rows).assign(protocol=name) for name, rows in runs.items()],
                     ignore_index=True)
run.write_table(failures, "failure_breakdown", caption="Failures per protocol and method: no detection, unreachable, "
                "missed, slipped (counts over all trials)", thesis_ref="Section 2.4.2", protocol=protocol)
misses = pd.concat([tr.miss_causes(rows).assign(protocol=name) for name, rows in runs.items()], ignore_index=True)
run.write_table(misses, "miss_causes", caption=(
    "Why grasps missed, per protocol and method, from the depth the plan was made from (what the robot saw before "
    f"it moved): the object under an open finger (at least {tr.UNDER_JAWS_MIN_MM:g} mm high: wider than the open "
    "gripper there), nothing between the jaws, or material between the jaws and none under them"),
    thesis_ref="Section 2.4.2", protocol=protocol)
audit = tp.arm_audit(trials)
run.write_table(audit, "arm_audit", caption=(
    "The robot in the detector's input: arm pixels left in the inputs (simulator segmentation) and top-1 grasps "
    "whose centre lies on the arm, per protocol and method"), thesis_ref="Section 2.3.2", protocol=protocol)
run.write_table(timing, "trial_timing", caption="Wall time of the trials per protocol and method (s)",
                protocol=protocol)
frame = tp.physics_frame(tables[primary], references[0].name, references[1].name, thesis_22, limit_pct=floor_limit_pct)
run.write_table(frame, "physics_frame", caption=(
    f"How forgiving the simulated physics is: the random-grasp floor and the physics-verified oracle ceiling "
    f"(average success %, primary protocol, Wilson interval), against the {floor_limit_pct:g}% limit"),
    thesis_ref="Table 2.2", protocol=protocol)
print(frame["verdict"].iloc[0])
failures

# %% [markdown]
# ## Fig 2.9: the candy, four methods on the same camera image
#
# Every method met the same candy pose in repetition 0 (trial seeds depend only on the object and the
# repetition); the panels show the primary protocol's detector input (masked: no robot in view), each method's
# top 5 grasps after NMS numbered with their probabilities and, thick, the grasp it executed.

# %%
primary_trials = runs[primary]
candy = primary_trials[(primary_trials["object"] == "candy") & (primary_trials["repetition"] == 0)].set_index("method")
run.write_table(trials, "trials", caption=(
    "Every trial: protocol, method, object, repetition, outcome, grasp (crop pixels) with its probability, robot "
    "pose, arm pixels in the input"), protocol=protocol)
fig = fig_2_9(candy, methods, config, calibration, "candy", 0)
run.write_figure(fig, "fig_2_9", caption=(
    "Fig 2.9: multigrasp detections (top 5 after NMS, probabilities printed) of the four methods on the same "
    "detector input of the candy (primary protocol, robot masked out), the executed top-1 grasp thick, with the "
    "trial's outcome"), thesis_ref="Fig 2.9", protocol=protocol, sources=["robot_simulation"])

# %%
# the first successful Ours(360) trial; the oracle's when Ours(360) succeeded in none (said in the caption)
strip_method = next(m for m in methods if m.name == "Ours(360)")
winner = primary_trials[(primary_trials["method"] == "Ours(360)") & primary_trials["success"]]
if not len(winner):
    strip_method = references[1]
    winner = primary_trials[(primary_trials["method"] == strip_method.name) & primary_trials["success"]]
if len(winner):
    first = winner.iloc[0]
    strip = trial_strip(strip_method, first["object"], int(first["repetition"]), config, calibration)
    fallback = "" if strip_method.name == "Ours(360)" else " (Ours(360) succeeded in no trial: the oracle's)"
    run.write_figure(strip, "trial_strip", caption=(
        f"One successful {strip_method.name} trial{fallback} ({first['object']}, repetition "
        f"{int(first['repetition'])}, primary protocol): the detector input with the executed grasp, then a side "
        f"camera at the approach, after closing, after lifting and at the end of the {hold_s:g} s hold"),
        protocol=protocol, sources=["robot_simulation"])
else:
    run.record_not_run("trial_strip", kind="figure", caption="Image strip of a successful trial",
                       reason="neither Ours(360) nor the oracle succeeded in any trial")

# %% [markdown]
# ## Beyond the thesis: cluttered heaps
#
# Several novel objects dropped together (`clutter_heaps` heaps of `clutter_objects`, the same heaps for every
# method); the method picks until the heap is empty or two attempts in a row fail (the multigrasp detector's
# stated advantage is multi-object scenes). Primary protocol; picks and failure causes per heap.

# %%
if clutter_heaps > 0:
    attempts = pd.concat([run_clutter_trial(m, clutter_objects, seed=seed + heap, config=config, calibration=calibration)
                          for m in [*methods, *references] for heap in range(clutter_heaps)], ignore_index=True)
    clutter = clutter_summary(attempts)
    run.write_table(clutter, "clutter_trials", caption=(
        f"Cluttered heaps of {clutter_objects} novel objects: picks and failures by cause per method and heap "
        "(stop when empty or after two failures in a row)"), protocol={**protocol, "heaps": clutter_heaps})
    clutter_methods = tp.clutter_by_method(clutter)
    run.write_table(clutter_methods, "clutter_by_method", caption=(
        f"Cluttered heaps per method: heaps, picks of the {clutter_heaps * clutter_objects} objects, failures by cause"),
        protocol={**protocol, "heaps": clutter_heaps})
    print(clutter_methods)
else:
    run.record_not_run("clutter_trials", kind="table", caption="Cluttered heaps", reason="clutter_heaps = 0")
run.finish()
