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
# training set). Each object is dropped at a random reachable pose `repetitions` times; the 360x360 workspace
# crop goes to the method, its top grasp is mapped with the learned calibration, the gripper opens to its
# maximum, closes, lifts, and the trial succeeds when the object is held for 3 s (`graspsr_lib.robot.trials`).
#
# * **Methods**: our reimplementations of Lenz et al. (sliding-window candidates ranked by a small learned
#   classifier) and of Redmon et al.'s MultiGrasp (AlexNet-style grid regression), each first validated on
#   the Cornell-format data; Ours(224) and Ours(360) (Darknet-19, offset, RGB) from `03`'s model cache, trained
#   on the whole rendered dataset. Two reference rows frame the physics: a random grasp on the object's mask
#   (floor) and an oracle executing the best physics-verified grasp (ceiling).
# * **Table 2.2** with the thesis's values and 95% Wilson intervals; the failure breakdown; **Fig 2.9**
#   (the candy: the multigrasp detections of the four methods on the same camera image, and the executed
#   grasp); an image strip of one successful trial; **beyond the thesis**: cluttered heaps.

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one repetition, one object, the smoke dataset (set by the runner)
seed: int = 0  # seed of the trials and of the Lenz and MultiGrasp training [>= 0]
repetitions: int = 5  # trials per object and method (the thesis: 5) [>= 1]
hold_s: float = 3.0  # the object must stay lifted this long, seconds [> 0]
calibration_placements: int = 50  # automatic placements of the calibration (as in 02) [>= 1]
require_03_models: bool = False  # fail naming the cache key when 03's detectors are absent (else train what 03 would)
lenz_epochs: int = 8  # epochs of the Lenz classifier [>= 1]
multigrasp_epochs: int = 6  # epochs of MultiGrasp [>= 1]
multigrasp_width: float = 0.25  # channel multiplier of the MultiGrasp network [> 0]
clutter_heaps: int = 1  # cluttered heaps per method (0: skip) [>= 0]
clutter_objects: int = 4  # objects per heap [>= 1]
threads: int = 2  # torch threads [>= 1]

# %%
import time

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
from graspsr_lib.robot.clutter_trials import clutter_summary, run_clutter_trial
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset
from graspsr_lib.robot.trial_figures import fig_2_9, trial_strip
from graspsr_lib.runner.profiles import notebook_parameters

run = open_run("06_robot_trials", output_dir, profile)
run.set_seed(seed)
torch.set_num_threads(threads)
objects = list(tr.NOVEL_OBJECT_ORDER)
if dry_run:
    repetitions, calibration_placements = 1, 12
    lenz_epochs, multigrasp_epochs, clutter_heaps, objects = 1, 1, 1, ["candy"]
# Ours(224) and Ours(360) are 03's transfer detectors: their setup (data, training, precision, device) comes
# from 03's parameters in this profile, and they are looked up in the model cache by the key 03 gives them.
setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, profile), dry_run=dry_run)
rendered_dataset = setup.rendered_dataset
config = tr.TrialConfig(repetitions=repetitions, hold_s=hold_s, seed=seed, calibration_placements=calibration_placements)
cache_root = paths.cache_dir()
protocol = {"trial": config.as_dict(), "objects": objects,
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
trials = tr.run_trials([*methods, *references], objects, config, calibration=calibration)
trial_seconds = time.perf_counter() - tic
print(f"{len(trials)} trials in {trial_seconds:.0f} s")
table = tr.success_table(trials)
thesis_22 = thesis_table("table_2_2")
thesis_22["object"] = thesis_22["object"].str.replace(" ", "_").replace({"Average": "average"})
named = table.assign(thesis_method=table["method"].map(thesis_names))
table_22 = named.merge(thesis_22.rename(columns={"method": "thesis_method", "success_pct": "thesis_success_pct"}),
                       on=["object", "thesis_method"], how="left")
run.write_table(table_22, "table_2_2", caption=(
    f"Table 2.2: grasp success per object ({repetitions} trials each) and method, % with 95% Wilson interval, beside "
    "the thesis's values (random-on-mask floor and physics-verified oracle have no thesis value)"),
    thesis_ref="Table 2.2", protocol={**protocol, "seconds_all_trials": trial_seconds,
                                      "detector_backend": TRIAL_BACKEND})
tr.success_matrix(table)

# %%
failures = tr.failure_breakdown(trials)
run.write_table(failures, "failure_breakdown", caption="Failures per method: no detection, unreachable, missed, "
                "slipped (counts over all trials)", thesis_ref="Section 2.4.2", protocol=protocol)
averages = table[table["object"] == "average"].set_index("method")["success_pct"]
floor, ceiling = float(averages[references[0].name]), float(averages[references[1].name])
frame = pd.DataFrame([{"floor_random_on_mask_pct": floor, "ceiling_oracle_pct": ceiling,
                       "lowest_thesis_method_pct": float(thesis_22[thesis_22["object"] == "average"]["success_pct"].min()),
                       "verdict": ("forgiving: the random floor reaches the thesis's weakest method" if floor >= 33.0
                                   else "not forgiving: the random floor stays below the thesis's weakest method (33%)")}])
run.write_table(frame, "physics_frame", caption=(
    "How forgiving the simulated physics is: the random-grasp floor and the physics-verified oracle ceiling "
    "(average success %), against the thesis's weakest method"), thesis_ref="Table 2.2", protocol=protocol)
failures

# %% [markdown]
# ## Fig 2.9: the candy, four methods on the same camera image
#
# Every method met the same candy pose in repetition 0 (trial seeds depend only on the object and the
# repetition); the panels show each method's top 5 grasps after NMS and, thick, the grasp it executed.

# %%
candy = trials[(trials["object"] == "candy") & (trials["repetition"] == 0)].set_index("method")
run.write_table(trials, "trials", caption="Every trial: method, object, repetition, outcome, grasp and robot pose",
                protocol=protocol)
fig = fig_2_9(candy, methods, config, "candy", 0)
run.write_figure(fig, "fig_2_9", caption=(
    "Fig 2.9: multigrasp detections (top 5 after NMS) of the four methods on the same robot-camera crop of the "
    "candy, the executed top-1 grasp thick, with the trial's outcome"), thesis_ref="Fig 2.9", protocol=protocol,
    sources=["robot_simulation"])

# %%
winner = trials[(trials["method"] == "Ours(360)") & trials["success"]]
if len(winner):
    first = winner.iloc[0]
    strip = trial_strip(methods[-1], first["object"], int(first["repetition"]), config, calibration)
    run.write_figure(strip, "trial_strip", caption=(
        f"One successful Ours(360) trial ({first['object']}, repetition {int(first['repetition'])}): the crop with "
        "the detected grasp, after closing, after lifting, at the end of the hold"), protocol=protocol,
        sources=["robot_simulation"])
else:
    run.record_not_run("trial_strip", kind="figure", caption="Image strip of a successful Ours(360) trial",
                       reason="Ours(360) succeeded in no trial")

# %% [markdown]
# ## Beyond the thesis: cluttered heaps
#
# Several novel objects dropped together; the method picks until the heap is empty or two attempts in a row
# fail (the multigrasp detector's stated advantage is multi-object scenes).

# %%
if clutter_heaps > 0:
    attempts = pd.concat([run_clutter_trial(m, clutter_objects, seed=seed + heap, config=config, calibration=calibration)
                          for m in [*methods, *references] for heap in range(clutter_heaps)], ignore_index=True)
    clutter = clutter_summary(attempts)
    run.write_table(clutter, "clutter_trials", caption=(
        f"Cluttered heaps of {clutter_objects} novel objects: picks per object and failures per method and heap "
        "(stop when empty or after two failures in a row)"), protocol={**protocol, "heaps": clutter_heaps})
    print(clutter.groupby("method", sort=False)[["picked_fraction", "failures"]].mean())
else:
    run.record_not_run("clutter_trials", kind="table", caption="Cluttered heaps", reason="clutter_heaps = 0")
run.finish()
