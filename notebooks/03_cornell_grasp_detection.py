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
# # 03 Cornell grasp detection (Table 2.1, Figs 2.8 and 1.2)
#
# The single-stage FCNN grasp detector of Chapter II (`graspsr_lib.grasp`): a 12x12 grid at 360 (7x7 at
# 224), 7 anchors with the offset reparametrisation, grasp probability trained towards the IoU, angle as
# one of 18 classes; AlexNet, Darknet-19 and ResNet-50 backbones.
#
# * **Table 2.1**: every "ours" row, image-wise and object-wise cross-validation at Jaccard 25/30/35/40%,
#   mean and spread over the folds run, ms per image and MB, beside the thesis's values; the literature
#   rows as the thesis reports them.
# * **Convergence**: every fold's training judged converged or not by a stated rule (validation plateau,
#   and 20 points above the trivial baseline), its learning curve recorded and drawn.
# * **The thesis's claims** (offset beats no offset; 360 beats 224; Darknet-19 and ResNet-50 beat
#   AlexNet) judged on paired per-image outcomes of the object-wise folds (McNemar's test).
# * **Transfer**: Ours(360) and Ours(224) trained on the whole rendered dataset, scored on real Cornell
#   images, beside a trivial baseline; and Ours(360) fine-tuned on the real training folds (object-wise),
#   scored on the real test folds.
# * **Fig 2.8** (one image, every row's top-5 detections marked correct or incorrect) and **Fig 1.2 left**
#   (multigrasp on a multi-object image).
#
# Data: the real Cornell dataset under the data folder when present, else the Cornell-format dataset
# rendered by the PyBullet scene (`01_datasets`). The transfer models are always trained on the rendered
# dataset (they are also the models the robot trials use).

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one epoch, one fold, the smoke dataset (set by the runner)
seed: int = 0  # seed of folds, initialisation and augmentation [>= 0]
rendered_dataset: str = "default"  # size of the rendered dataset [one of: smoke, default, paper]
k_folds: int = 3  # folds of each cross-validation split (the thesis: 5) [>= 2]
claim_folds: int = 3  # object-wise folds run for the five rows the claims rest on [>= 0]
other_folds: int = 1  # object-wise folds run for the other three rows [>= 0]
image_folds: int = 1  # image-wise folds run for every row [>= 0]
val_fraction: float = 0.15  # share of the training folds (whole objects object-wise) kept for model selection [> 0, < 1]
min_val_images: int = 80  # at least this many validation images (more whole training objects) [>= 0]
epochs: int = 20  # training epochs per fold [>= 1]
batch_size: int = 8  # images per step [>= 1]
learning_rate: float = 0.002  # Adam learning rate (cosine decay) [> 0]
width_darknet19: float = 0.25  # channel multiplier of Darknet-19 (1.0: the full network of the thesis) [> 0]
width_resnet50: float = 0.125  # channel multiplier of ResNet-50 [> 0]
width_alexnet: float = 0.25  # channel multiplier of AlexNet [> 0]
bf16: str = "auto"  # bf16 autocast; auto: only with native bf16 (CPU avx512_bf16/AMX, or GPU) [one of: auto, true, false]
pretrained_dir: str = ""  # folder with local ImageNet weights (torchvision .pth, darknet19.weights); empty: none
transfer_epochs: int = 20  # epochs of the transfer models trained on the whole rendered dataset [>= 1]
real_finetune_folds: int = 3  # object-wise folds of the real images Ours(360) is fine-tuned on (0: skip) [>= 0]
finetune_epochs: int = 10  # epochs of each fine-tuning on a real training fold [>= 1]
finetune_learning_rate: float = 0.0005  # Adam learning rate of the fine-tuning (cosine decay) [> 0]
latency_repeats: int = 10  # timed forward passes per row (warm, batch 1) [>= 1]
threads: int = 2  # torch threads [>= 1]
device: str = "auto"  # cpu, cuda, or auto (cuda when available) [one of: auto, cpu, cuda]

# %%
import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from graspsr_lib import paths
from graspsr_lib.common.proportions import wilson_interval
from graspsr_lib.grasp import claims as cl
from graspsr_lib.grasp import convergence as cv
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.cornell import find_cornell_root, load_cornell
from graspsr_lib.grasp.detect import CACHE_KEY_ENTRY
from graspsr_lib.grasp.detector import build_detector, save_checkpoint, weight_size_mb
from graspsr_lib.grasp.detector_setup import SETUP_PARAMETERS, DetectorSetup
from graspsr_lib.grasp import fine_tune as ft
from graspsr_lib.grasp.fig_2_8 import marked_detections, marked_detections_figure
from graspsr_lib.grasp.figures import learning_curves_figure, multigrasp_figure
from graspsr_lib.grasp.inference import latency_ms, multigrasp
from graspsr_lib.grasp.sources import cornell_source, dataset_files
from graspsr_lib.grasp.training import evaluation_samples, load_images, network_input
from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.report.run import open_run
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset, clutter_root

run = open_run("03_cornell_grasp_detection", output_dir, profile)
run.set_seed(seed)
torch.set_num_threads(threads)
if dry_run:
    k_folds, claim_folds, other_folds, image_folds, real_finetune_folds, latency_repeats = 3, 1, 1, 1, 2, 1
    finetune_epochs = 1
# The training setup (configs, widths, validation part, device, precision) from the parameters; 06 builds the
# same from this notebook's parameters in its profile to find the transfer detectors by their cache key.
setup = DetectorSetup.from_parameters({name: globals()[name] for name in SETUP_PARAMETERS}, dry_run=dry_run)
rendered_dataset, device, widths, pretrained = setup.rendered_dataset, setup.device, setup.widths, setup.pretrained
config, transfer_config, use_bf16 = setup.config, setup.transfer_config, setup.precision["bf16"]
cache_root = paths.cache_dir()  # the model cache: detectors in detector/<key>/, keyed by config, data and code
rendered_params = RenderedDatasetParams.named(rendered_dataset)
protocol = {
    "metric": "rectangle metric: Jaccard > threshold and angle difference < 30 deg, top-1 grasp per image",
    "test_crop": "label-free 360x360 window centred on the image (224: that crop resized, area interpolation)",
    "splits": f"{k_folds}-fold image-wise and object-wise cross-validation, seed {seed}; validation = "
              f"{val_fraction:.0%} of the training folds, at least {setup.min_val_images} images (whole objects "
              "object-wise, from the training folds only) for model selection",
    "selection": "epoch of best validation accuracy at Jaccard 25%",
    "convergence": cv.RULE,
    "training": config.as_dict(), "widths": widths, "precision": setup.precision,
    "pretrained": pretrained or "none: random initialisation (no ImageNet weights available)",
    "grid": "stride 32: 12x12 at 360, 7x7 at 224; 7 thesis anchors with the offset, one predictor without",
    "angle": "18 classes k*pi/18, nearest modulo pi (0 and pi one class)",
    "device": device, "torch_threads": threads,
}

# %% [markdown]
# ## Data

# %%
sources_dir = Path(data_dir) if data_dir else None
source = cornell_source(sources_dir)
rendered_root = build_rendered_dataset(rendered_params)
rendered = load_cornell(rendered_root)
if source.kind == "absent":
    source = cornell_source(sources_dir, embedded_root=rendered_root)
cornell = rendered if source.kind == "embedded" else load_cornell(source.root)
print(source.description, f"({len(cornell)} images, {len({s.object_id for s in cornell})} objects)")
run.record_source("cornell", role="source", kind=source.kind, root=source.root, files=dataset_files(cornell))
if source.kind == "real":
    run.record_source("rendered", role="source", kind="embedded", root=rendered_root, files=dataset_files(rendered))
real_root = source.root if source.kind == "real" else (
    find_cornell_root(Path(reference_dir)) if reference_dir and Path(reference_dir).is_dir() else None)
real = None
if real_root is not None and source.kind != "real":
    real = load_cornell(real_root)
    run.record_source("cornell_reference", role="reference", kind="real", root=real_root, files=dataset_files(real))
elif source.kind == "real":
    real = cornell
print("real images for the transfer test:", "none" if real is None else f"{len(real)} at {paths.display_path(real_root)}")
images = dict(enumerate(load_images(cornell)))
rendered_images = images if cornell is rendered else dict(enumerate(load_images(rendered)))

# %% [markdown]
# ## Cross-validation (Table 2.1)
#
# Every fold trains a fresh detector (seeded), selects its epoch on the validation objects, and scores the
# test fold. Trained models are cached by a key of their spec, training config, data files, seed, package
# versions and the code that trains them (`docs/cache.md`): a change of the code retrains, never reuses.

# %%
claim_labels = {row.label() for row in ex.CLAIM_ROWS}
plan_folds = {}
for row in ex.THESIS_ROWS:
    plan_folds[(row.label(), "object")] = claim_folds if row.label() in claim_labels else other_folds
    plan_folds[(row.label(), "image")] = image_folds
plan = ex.Plan(folds=plan_folds, width_mult=widths, config=config, k=k_folds, val_fraction=val_fraction,
               seed=seed, pretrained=pretrained or None, min_val_images=setup.min_val_images)
per_fold, models, outcomes = ex.cross_validate(cornell, images, plan, cache_root, device=device)
summary = ex.summarise(per_fold)
per_fold

# %%
def _latency_and_size(row: ex.RowSpec) -> dict:
    trained = next(m for (label, split, fold), m in models.items() if label == row.label())
    timing = latency_ms(trained.model, (row.input_size, row.input_size), repeats=latency_repeats, warmup=2,
                        channels_last=True, bf16=use_bf16)
    full = build_detector(row.backbone, input_size=row.input_size, offset=row.offset, channels=row.channels)
    return {"ms_per_image": timing["median_ms"], "timed_on": device, "mb_trained_fp32": weight_size_mb(trained.model),
            "mb_full_width_fp32": weight_size_mb(full)}


costs = {row.label(): _latency_and_size(row) for row in ex.THESIS_ROWS}
thesis_21 = thesis_table("table_2_1")
table_rows = []
for row in ex.THESIS_ROWS:
    entry = {**row.thesis_key(), "width": widths[row.backbone]}
    for split in ex.SPLITS:
        found = summary[(summary["row"] == row.label()) & (summary["split"] == split)]
        entry[f"{split}_folds"] = int(found["folds"].iloc[0]) if len(found) else 0
        entry[f"{split}_converged"] = bool(found["converged"].iloc[0]) if len(found) else None
        for column in ex.THRESHOLD_COLUMNS.values():
            entry[f"{split}_{column}"] = float(found[f"{column}_mean"].iloc[0]) if len(found) else math.nan
            entry[f"{split}_{column}_sd"] = float(found[f"{column}_std"].iloc[0]) if len(found) else math.nan
    entry.update(costs[row.label()])
    table_rows.append(entry)
ours_21 = pd.DataFrame(table_rows)
keys = ["method", "input_size", "offset", "backbone", "data_type"]
value_columns = [f"{s}_{c}" for s in ex.SPLITS for c in ex.THRESHOLD_COLUMNS.values()]
table_21 = ex.table_2_1(ours_21, thesis_21, keys=keys, value_columns=value_columns)
run.write_table(table_21, "table_2_1", caption=(
    "Table 2.1: Cornell-format cross-validation, top-1 rectangle-metric accuracy (%), mean over the folds run "
    "(_sd: standard deviation over folds, NaN with one fold), beside the thesis's five-fold means; _converged: "
    "every fold's training converged by the stated rule (False: a row that cannot test a claim at this budget); "
    "ms per image (warm, batch 1, this CPU, trained width) and fp32 weight MB (trained width and full width)"),
    thesis_ref="Table 2.1", protocol={**protocol, "data": source.description})
table_21

# %%
literature = thesis_21[thesis_21["method"] != "Ours"].reset_index(drop=True)
run.write_table(literature, "table_2_1_literature", caption=(
    "Table 2.1, literature rows as reported by the thesis (not rerun here; Lenz and MultiGrasp are "
    "reimplemented in 06_robot_trials)"), thesis_ref="Table 2.1")
run.write_table(per_fold, "table_2_1_folds", caption="Table 2.1 per fold: accuracy (%) of every row and the "
                "trivial baseline on each test fold run, with each training's convergence and its reason",
                thesis_ref="Table 2.1", protocol=protocol)
run.write_table(outcomes, "table_2_1_outcomes", caption="Table 2.1 per test image: scorable, and whether the top-1 "
                "grasp of each row is correct at each Jaccard threshold (the paired outcomes the claims are judged on)",
                thesis_ref="Table 2.1", protocol=protocol)
literature

# %% [markdown]
# ## Learning curves
#
# Validation accuracy (Jaccard 25%) against epoch for every row and fold; the rule that calls a training
# converged is in the protocol.

# %%
curves = cv.learning_curves({key: trained.history for key, trained in models.items()})
run.write_table(curves, "learning_curves", caption="Per-epoch history of every Table 2.1 training: training loss, "
                "validation accuracy (%) at the four thresholds, learning rate", thesis_ref="Table 2.1", protocol=protocol)
if (curves["split"] == "object").any():
    fig_curves = learning_curves_figure(curves, split="object")
    run.write_figure(fig_curves, "fig_learning_curves", caption=(
        "Validation accuracy (Jaccard 25%) against epoch, object-wise: one line per row (mean over its folds), the "
        "folds thin"), thesis_ref="Table 2.1", protocol=protocol, sources=["cornell"])
else:
    run.record_not_run("fig_learning_curves", kind="figure", caption="Learning curves, object-wise",
                       reason="no object-wise fold was run (claim_folds = other_folds = 0)")

# %% [markdown]
# ## The thesis's claims
#
# Each claim is judged at Jaccard 25% on the per-image outcomes of the object-wise test images both rows were
# scored on, pooled over their shared folds: McNemar's test on the images where only one of the two is
# correct, the effect in points beside the verdict. A claim resting on a row that did not converge is "not
# testable at this budget", never "contradicted".

# %%
claims = cl.judge_claims(outcomes, per_fold, split="object", threshold=0.25)
run.write_table(claims, "claims_table_2_1", caption=(
    "The thesis's Table 2.1 claims judged on paired per-image outcomes (object-wise, Jaccard 25%): effect in points, "
    "discordant images, McNemar's p, convergence of both rows"), thesis_ref="Section 2.4.1",
    protocol={**protocol, "rule": cl.RULE},
    verdicts={c: v for c, v in claims.groupby("claim")["claim_verdict"].first().items()})
claims

# %% [markdown]
# ## Against the trivial baseline
#
# The trivial baseline predicts the crop-centre grasp with the mean training size and the most common
# angle class. The best row must beat it object-wise at 25% by at least 20 points.

# %%
object_25 = summary[summary["split"] == "object"].set_index("row")["25_mean"]
baseline_25 = float(object_25.get("trivial baseline", math.nan))
best_label = object_25.drop("trivial baseline", errors="ignore").idxmax()
baseline_check = pd.DataFrame([{"best_row": best_label, "best_object_25": float(object_25[best_label]),
                                "trivial_object_25": baseline_25,
                                "margin_points": float(object_25[best_label]) - baseline_25,
                                "required_points": 20.0,
                                "met": bool(float(object_25[best_label]) - baseline_25 >= 20.0)}])
baseline_check

# %% [markdown]
# ## Transfer to real images
#
# Ours(360) and Ours(224) (Darknet-19, offset, RGB) trained on the whole rendered dataset, scored on every
# real image (Wilson intervals beside); beside the trivial baseline fitted on the rendered data. Then Ours(360)
# fine-tuned on the real images: an object-wise split of the real images into folds; for each, the
# rendered-trained Ours(360) starts from its weights, trains on the real training folds, its epoch chosen on
# whole objects held out of them (never on a real test image), and is scored on the real test fold, beside the
# rendered-trained model as it is and the trivial baseline fitted on the real training folds, on the same test
# images. The trivial baseline's rendered score must lie within 10 points of its real one.

# %%
transfer = {row.label(): setup.transfer_detector(row, rendered, rendered_images, cache_root)
            for row in (ex.OURS_360, ex.OURS_224)}
finetune_config = dataclasses.replace(config, epochs=finetune_epochs, learning_rate=finetune_learning_rate)
transfer_rows, finetune_folds = [], None
if real is not None:
    real_images = list(load_images(real, depth=False))
    for row in (ex.OURS_360, ex.OURS_224):
        scores, unscorable = ex.transfer_scores(transfer[row.label()], row, real_images, bf16=use_bf16,
                                                channels_last=True)
        transfer_rows.append({"model": f"{row.label()} trained on rendered", "tested_on": "real, all images",
                              "n_images": len(real_images), "unscorable": unscorable,
                              **{ex.THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}})
    scores, unscorable = ex.score_trivial(list(rendered_images.values()), real_images, 360)
    transfer_rows.append({"model": "trivial baseline fitted on rendered", "tested_on": "real, all images",
                          "n_images": len(real_images), "unscorable": unscorable,
                          **{ex.THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}})
    if real_finetune_folds >= 2:
        finetune_folds = ft.fine_tune_folds(transfer[ex.OURS_360.label()], ex.OURS_360, real, dict(enumerate(real_images)),
                                            finetune_config, cache_root, k=real_finetune_folds, seed=seed,
                                            val_fraction=val_fraction, device=device).per_fold
        for entry in ft.summarise_fine_tuning(finetune_folds).to_dict("records"):
            transfer_rows.append({"model": f"{ex.OURS_360.label()}: {entry['model']}" if entry["model"] != ft.TRIVIAL
                                  else entry["model"], "tested_on": f"real test folds, {entry['folds']} object-wise folds",
                                  "n_images": entry["n_test"], "unscorable": entry["unscorable"],
                                  **{c: entry[c] for c in ex.THRESHOLD_COLUMNS.values()}})
        run.write_table(finetune_folds, "finetune_real_folds", caption=(
            "Ours(360) fine-tuned on the real training folds, per fold: accuracy (%) on the real test fold of the "
            "fine-tuned model, of the rendered-trained model as it is, and of the trivial baseline fitted on the real "
            "training folds; epoch selected on whole objects of the real training folds"),
            protocol={**protocol, "finetune_training": finetune_config.as_dict(), "real_images": paths.display_path(real_root)})
    transfer_table = pd.DataFrame(transfer_rows)
    n_scored = (transfer_table["n_images"] - transfer_table["unscorable"]).clip(lower=0)
    for column in ex.THRESHOLD_COLUMNS.values():
        low, high = zip(*[wilson_interval(int(round(p * n / 100.0)), int(n)) if n > 0 and p == p else (math.nan, math.nan)
                          for p, n in zip(transfer_table[column], n_scored)])
        transfer_table[f"{column}_wilson_low"], transfer_table[f"{column}_wilson_high"] = np.multiply(low, 100), np.multiply(high, 100)
    run.write_table(transfer_table, "transfer_to_real", caption=(
        "Transfer: detectors trained on the rendered dataset scored on real Cornell images, beside the trivial "
        "baseline; Ours(360) fine-tuned on the real training folds and scored on the real test folds (pooled over "
        "the folds); accuracy %, rectangle metric, with 95% Wilson intervals"),
        protocol={**protocol, "transfer_training": transfer_config.as_dict(),
                  "finetune_training": finetune_config.as_dict(), "real_images": paths.display_path(real_root)})
else:
    run.record_not_run("transfer_to_real", kind="table", caption="Transfer to real Cornell images",
                       reason="no real Cornell images: no data-dir Cornell and no reference subset")
pd.DataFrame(transfer_rows)

# %%
rendered_trivial = float(object_25.get("trivial baseline", math.nan)) if source.kind == "embedded" else math.nan
real_trivial = next((r["25"] for r in transfer_rows if r["model"] == ft.TRIVIAL), math.nan)
difficulty = pd.DataFrame([{"trivial_rendered_object_25": rendered_trivial, "trivial_real_object_25": real_trivial,
                            "difference_points": rendered_trivial - real_trivial, "allowed_points": 10.0,
                            "met": bool(abs(rendered_trivial - real_trivial) <= 10.0)}])
run.write_table(pd.concat([baseline_check.assign(check="best row beats trivial baseline by >= 20 points"),
                           difficulty.assign(check="trivial baseline on rendered within 10 points of real")]),
                "baseline_checks", caption=(
                    "The issue's checks: the best row against the trivial baseline (object-wise, 25%), and the "
                    "trivial baseline's rendered score against its real one (real test folds, fitted on the real "
                    "training folds, 25%)"), protocol=protocol)
difficulty

# %% [markdown]
# ## Fig 2.8: one image, every row's top-5 detections marked correct or incorrect
#
# A test image of object-wise fold 0; each row's fold-0 detector proposes its 5 most probable grasps after
# rectangle NMS, each marked correct (solid green) or incorrect (dashed magenta) by the rectangle metric at
# Jaccard 25% against the ground-truth positives (blue), all on the 360 crop (the 224 rows' proposals mapped
# back to it). The thesis reads this figure as low resolution and simple networks missing small graspable areas.

# %%
fold0 = ex.fold_splits(cornell, "object", k=k_folds, seed=seed, val_fraction=val_fraction,
                       min_val_images=setup.min_val_images)[0]
shown = images[int(fold0.test[0])]
display = evaluation_samples([shown], 360)[0]
panels = []
for row in ex.THESIS_ROWS:
    trained = models.get((row.label(), "object", 0))
    if trained is not None:
        sample = evaluation_samples([shown], row.input_size)[0]
        panels.append((row.label(), marked_detections(trained.model, sample, row.channels, k=5, display=display)))
fig_28 = marked_detections_figure(display.rgb, display.positives, panels)
run.write_figure(fig_28, "fig_2_8", caption=(
    f"Fig 2.8: image {shown.image_id} (object {shown.object_id}, object-wise test fold 0), each row's top-5 "
    "multigrasp detections (rectangle NMS) marked correct (solid green) or incorrect (dashed magenta) by the "
    "rectangle metric at Jaccard 25%, ground-truth positives in blue, 360 crop"), thesis_ref="Fig 2.8",
    protocol=protocol, sources=["cornell"])

# %% [markdown]
# ## Fig 1.2 (left): multigrasp on a multi-object image
#
# The transfer Ours(360) on a rendered clutter scene: the 5 most probable grasps after rectangle NMS.

# %%
clutter = load_cornell(clutter_root(rendered_root))
scene = load_images(clutter, [0], depth=False, progress=False)[0]
sample = evaluation_samples([scene], 360)[0]
model_360 = transfer[ex.OURS_360.label()].model
with torch.no_grad():
    decoded = model_360.eval().decode(model_360(torch.from_numpy(network_input(sample, "rgb"))[None].to(device)))
found = multigrasp(decoded, k=5)[0]
fig_12 = multigrasp_figure(sample.rgb, found.corners, found.probability,
                           title=f"Ours(360) multigrasp, rendered clutter scene {scene.image_id}")
run.record_source("rendered_clutter", role="source", kind="embedded", root=clutter_root(rendered_root),
                  files=dataset_files(clutter))
run.write_figure(fig_12, "fig_1_2_multigrasp", caption=(
    "Fig 1.2 (left): multigrasp output of Ours(360) (trained on the rendered dataset) on a rendered multi-object "
    "scene, top 5 after rectangle NMS (Jaccard 0.25, 30 deg), grasp probabilities printed"), thesis_ref="Fig 1.2",
    protocol=protocol, sources=["rendered_clutter"])

# %% [markdown]
# ## The Ours(360) weights for `graspsr detect`

# %%
weights_path = run.output_dir / "ours360.pt"
size_mb = weight_size_mb(model_360)
record_360 = transfer[ex.OURS_360.label()].record
if size_mb < 20:
    save_checkpoint(model_360, weights_path, extra={"record": record_360,
                                                    CACHE_KEY_ENTRY: transfer[ex.OURS_360.label()].key.as_record()})
    run.write_table(pd.DataFrame([{"file": weights_path.name, "detector": model_360.config.describe(),
                                   "weight_mb_fp32": size_mb, "trained_on": "whole rendered dataset",
                                   "best_epoch": record_360["best_epoch"], "pretrained": record_360["pretrained"],
                                   "model_key": record_360["key"]}]), "ours360_weights", caption=(
        "The Ours(360) checkpoint beside this table, used by `graspsr detect` and the robot trials"),
        protocol={**protocol, "training": transfer_config.as_dict()}, sources=["rendered"] if source.kind == "real"
        else ["cornell"])
else:
    run.record_not_run("ours360_weights", kind="table", caption="The Ours(360) checkpoint",
                       reason=f"weights are {size_mb:.1f} MB, over the 20 MB committed-file limit")
run.finish()
