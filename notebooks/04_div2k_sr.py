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
# # 04 DIV2K super-resolution (Tables 3.1 and 3.2)
#
# Thesis Section 3.3.3: bicubic, SRCNN, VDSR, EDSR and EMBSR at x2, x4 and x8 (Table 3.1), and DnCNN
# against DnResNet trained on misaligned and on registered pairs (Table 3.2).
#
# * **Data**: DIV2K when present under the data folder (training HR 0001-0800 for training, validation
#   HR from 0801 for evaluation); otherwise the embedded photographs, split by scene group so that no
#   image (and no scene) is both trained and evaluated on. Numbers on the embedded photographs are not
#   comparable with the thesis's; the orderings are what can be compared.
# * **EMBSR** (Fig 3.1): three x2 EDSR-PP modules (x8 -> x4 -> x2 -> x1), each for its own step of the
#   MATLAB-bicubic pyramid, self-ensembled per module, the later ones re-trained sequentially on the
#   ensemble outputs of the earlier ones. EMBSR x4 = modules 2 and 3, x2 = module 3. With `recycle_pyramid`
#   (this profile; the thesis trains all three long) only module 3 (x2 -> x1) is a long training, and
#   modules 2 and 1 are recycled from the next finer one by a short fine-tuning on their own step: the
#   coarse levels of a few photographs hold too few pixels to train a module from scratch.
# * **Conventions**: outputs clipped and rounded to 8 bit; the DIV2K convention of the EDSR family
#   (RGB PSNR, shave = scale + 6) for Table 3.1, and the benchmark convention (Y, shave = scale) on Set5
#   of the reference subset.
# * **Caveats of the thesis's columns** (`docs/protocols.md`): its DIV2K bicubic values
#   (31.01 / 26.66 / 24.51) are the EDSR paper's 100-image values although it says it used 10 images
#   (0801-0810); its "EDSR" column is likely EDSR+ (self-ensembled), so it is put beside our EDSR+.
# * **Verdicts** follow one noise rule (`graspsr_lib/sr/verdicts.py`, printed with every verdict table): a
#   claim "A beats B" is judged on the per-image paired PSNR differences over the same images; it holds only
#   when their mean exceeds both 0.05 dB and two standard errors. A method resting on a module whose
#   validation PSNR had not stopped improving is "not testable at this budget".
# * Every module is cached by a key of its settings, data, seed, package versions and code (`docs/cache.md`);
#   `05_ntire2018_tracks` reuses them.

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one iteration per training and one small image per table (set by the runner)
seed: int = 0  # seed of the split, the patches, the weights and the synthetic degradations [>= 0]
n_train_images: int = 0  # training HR images (0 takes every image of the training side) [>= 0]
n_eval_images: int = 5  # evaluation HR images (DIV2K from 0801; the thesis used 10) [>= 1]
n_validation_images: int = 2  # training-side images held apart to measure convergence (never evaluated on) [>= 0]
grey_training: bool = True  # the grey embedded photographs join the training side (embedded data only)
sr_blocks: int = 4  # residual blocks of EDSR-PP and EDSR (thesis 32) [>= 1]
sr_width: int = 32  # feature channels of EDSR-PP and EDSR (thesis 256) [>= 1]
sr_res_scale: float = 1.0  # residual scaling of EDSR-PP and EDSR (thesis 0.1) [> 0]
pyramid_variant: str = "thesis"  # EDSR-PP pyramid: thesis (bins 1 to 4) or authors (identity and bins 1 to 3) [one of: thesis, authors]
bicubic_residual: bool = True  # EDSR-PP and EDSR predict a residual over bicubic (CPU profiles; off in the thesis)
dn_blocks: int = 4  # residual blocks of DnResNet (thesis 16) [>= 1]
dn_width: int = 32  # feature channels of DnResNet (thesis 128) [>= 1]
dncnn_depth: int = 8  # layers of DnCNN (thesis 17) [>= 2]
dncnn_width: int = 32  # feature channels of DnCNN (thesis 64) [>= 1]
vdsr_depth: int = 6  # layers of VDSR (published 20) [>= 2]
vdsr_width: int = 24  # feature channels of VDSR (published 64) [>= 1]
srcnn_channels: list = [64, 32]  # hidden channels of SRCNN 9-1-5 (published 64 and 32) [each >= 1]
batch_size: int = 8  # patches per batch (thesis 16) [>= 1]
patch: int = 32  # LR input patch of each module in pixels (thesis 48; SRCNN and VDSR use twice this at HR) [>= 4]
x8_patch: int = 16  # LR input patch of the single-network EDSR x8 (HR 128 px, as EDSR x4 at patch 32) [>= 4]
iterations: int = 3000  # batches of each long training (thesis 300 epochs of 1000 batches) [>= 1]
lr: float = 0.001  # Adam learning rate (thesis 1e-4) [> 0]
lr_step_fraction: float = 0.6666666666666666  # fraction of a long training after which the rate drops (thesis 1/3) [0, 1]
lr_decay: float = 0.1  # factor of that drop (thesis 0.1) [> 0, <= 1]
fine_tune_iterations: int = 500  # batches of each re-training of a recycled module (thesis 100 epochs) [>= 0]
fine_tune_lr: float = 0.0001  # Adam learning rate of the re-training (thesis 1e-5) [> 0]
dn_iterations: int = 12000  # batches of each denoiser's training, DnCNN and DnResNet (0: iterations, as the thesis); at 6000 DnCNN (aligned) still rose 0.25 dB in the last quarter [>= 0]
dn_draws: int = 8  # degradation draws per training photograph for the denoisers (synthetic tracks only; the real NTIRE files have one): new kernels, noise and shifts for a few photographs [>= 1]
dn_grey: str = "first_draw"  # the grey training photographs in the denoisers' training: every_draw, first_draw (draw 0 only; the extra draws degrade the colour ones) or none; with every draw they learn R = G = B and desaturate colour inputs, without any DnCNN over-fits the two colour ones [one of: every_draw, first_draw, none]
precision: str = "auto"  # training precision: auto (bf16 only on a CPU with native bf16, else fp32), fp32 or bf16 [one of: auto, fp32, bf16]
channels_last: bool = True  # train in the channels-last memory format (faster CPU convolutions)
validate_every: int = 250  # iterations between validation PSNR measurements (learning curves) [>= 1]
keep_best: bool = True  # each module keeps the weights of its best validation point (held-apart training-side images), not its last
srcnn_lr: float = 0.0001  # Adam learning rate of SRCNN (higher rates kill its ReLUs under L1) [> 0]
sequential_retraining: bool = True  # re-train EMBSR x8's later modules on the ensemble outputs of the earlier ones
recycle_pyramid: bool = True  # fine-tune EMBSR's x4->x2 and x8->x4 modules from the finer one, no long training (thesis: off)
self_ensemble: bool = True  # 8-variant geometric self-ensemble per module (EMBSR) and for EDSR+
edsr_budget: str = "module"  # EDSR iterations: module (as one EMBSR module) or chain (as the whole EMBSR chain) [one of: module, chain]
single_networks_at_x8: bool = False  # also train SRCNN and VDSR at x8 (the thesis has none)
tile: int = 256  # tile side of the inference in LR pixels [>= 1]
overlap: int = 16  # tile overlap in LR pixels [>= 0]
threads: int = 0  # torch CPU threads of training and inference (0 keeps torch's default: all cores) [>= 0]
device: str = "auto"  # auto, cpu or cuda
figure_crop_px: int = 128  # side of the HR crops in the figure [>= 1]
shift_factor: float = 1.0  # misalignment range of the synthetic track-2 inputs relative to the default (+-1 x4 LR px); > 1 is harder, registration searches up to 8 LR px [> 0]
export_weights_mb: float = 20.0  # export the trained EMBSR chains beside the results below this size in MB [>= 0]

# %%
import atexit
import shutil
import tempfile
from pathlib import Path

import pandas as pd
import torch
from IPython.display import Markdown, display

from graspsr_lib import paths
from graspsr_lib.report.run import open_run
from graspsr_lib.sr import evaluation as ev
from graspsr_lib.sr import experiments as ex
from graspsr_lib.sr import figures as srfig
from graspsr_lib.sr import findings, tables
from graspsr_lib.sr import track_evaluation as te
from graspsr_lib.sr import verdicts as vd
from graspsr_lib.sr.embsr import embsr_chain, track1_role
from graspsr_lib.sr.training import CONVERGENCE_RULE
from graspsr_lib.sr.upscale import export_chains, register_chains

run = open_run("04_div2k_sr", output_dir, profile)
run.set_seed(seed)
if threads:
    torch.set_num_threads(threads)
device_name = ex.resolve_device(device)
settings = ex.SRSettings(
    sr_blocks=sr_blocks, sr_width=sr_width, sr_res_scale=sr_res_scale, pyramid_variant=pyramid_variant,
    bicubic_residual=bicubic_residual, dn_blocks=dn_blocks, dn_width=dn_width, dncnn_depth=dncnn_depth,
    dncnn_width=dncnn_width, vdsr_depth=vdsr_depth, vdsr_width=vdsr_width, srcnn_channels=tuple(srcnn_channels),
    batch_size=batch_size, patch=patch, iterations=iterations, lr=lr, lr_step_fraction=lr_step_fraction,
    lr_decay=lr_decay, fine_tune_iterations=fine_tune_iterations, fine_tune_lr=fine_tune_lr,
    dn_iterations=dn_iterations or None, bf16=ex.training_bf16(precision), channels_last=channels_last,
    validation_images=n_validation_images, validate_every=validate_every, srcnn_lr=srcnn_lr, x8_patch=x8_patch,
    keep_best=keep_best,
    threads=threads or None, seed=seed,
    sequential_retraining=sequential_retraining, recycle_pyramid=recycle_pyramid, self_ensemble=self_ensemble,
    edsr_budget=edsr_budget,
    single_networks_at_x8=single_networks_at_x8, tile=tile, overlap=overlap)
crops = {}
if dry_run:
    settings = settings.for_dry_run()
    n_train_images, n_eval_images = 1, 1
    crops = {"train_crop_px": ex.DRY_RUN_TRAIN_CROP_PX, "eval_crop_px": ex.DRY_RUN_EVAL_CROP_PX}
cache_root = Path(tempfile.mkdtemp(prefix="graspsr-dry-sr-")) if dry_run else paths.cache_dir() / "sr_modules"
if dry_run:
    atexit.register(shutil.rmtree, cache_root, True)
cached_before = ex.cached_fingerprints(cache_root)
data = ex.load_sr_data(Path(data_dir) if data_dir else None, n_train=n_train_images, n_eval=n_eval_images,
                       seed=seed, n_validation=0 if dry_run else n_validation_images,
                       grey_training=grey_training, **crops)
run.record_source("sr_train", role="source", kind=data.kind, root=data.root, files=data.train_files.values(),
                  note=data.description)
run.record_source("sr_eval", role="source", kind=data.kind, root=data.root, files=data.eval_files.values(),
                  note=data.description)
reference = Path(reference_dir) if reference_dir else None
set5_root = reference / "sr" / "Set5" if reference is not None and (reference / "sr" / "Set5" / "HR").is_dir() else None
if set5_root is not None:
    run.record_source("set5_reference", role="reference", kind="real", root=set5_root,
                      files=sorted(set5_root.rglob("*.png")))
else:
    run.record_source("set5_reference", role="reference", kind="absent", root=None, note="Set5 not in the reference subsets")
common = {"cache_root": cache_root, "progress": True, "device": device_name}
recorded = {"settings": settings.as_dict(), "data": data.description, "dry_run": dry_run, "device": device_name}
judged = {vd.NOISE_RULE_KEY: vd.NOISE_RULE}
print(data.description)

# %% [markdown]
# ## Training
#
# EMBSR's five track-1 modules (three long trainings, two sequential re-trainings), EDSR at each scale
# with the same width and depth, and SRCNN and VDSR on the MATLAB-bicubic-upscaled input. The EDSR budget
# is recorded with the table below.

# %%
models = ex.train_sr_models(data, settings, **common)
chains = {s: embsr_chain(models.track1, s, self_ensemble=settings.self_ensemble,
                         sequential_retraining=settings.sequential_retraining) for s in ex.SCALES}

# %% [markdown]
# ## Table 3.1: PSNR on the evaluation images (DIV2K convention)

# %%
figure_images = data.evaluation.names[:2]
outputs = {}
frames = []
methods31 = {s: ev.table_3_1_methods(models, chains, settings, s, device=device_name) for s in ex.SCALES}
for scale in ex.SCALES:
    pairs = ev.bicubic_eval_pairs(data, scale, rounding=settings.rounding,
                                  degradation=ev.DIV2K_LR_DEGRADATION[scale])
    frames.append(ev.evaluate(methods31[scale], pairs, ev.DIV2K_CONVENTION, outputs=outputs if scale == 4 else None,
                              keep=figure_images))
per_image = pd.concat(frames, ignore_index=True)
means = ev.summarise(per_image)
table31 = tables.table_3_1(means)
untestable = vd.untestable_methods([m for s in ex.SCALES for m in methods31[s]])
known = {m.fingerprint: m for m in [*models.track1.values(), *models.edsr.values(), *models.srcnn.values(),
                                    *models.vdsr.values()]}
budget = tables.budget_table([m for s in ex.SCALES for m in methods31[s]], known)
iterations_of = budget.set_index(["scale", "method"])["training_iterations"]
claims31 = vd.beats_bicubic_verdicts(per_image, untestable=untestable)
claims31[f"EDSR-PP > EDSR at x2 (equal width; {iterations_of[(2, 'EDSR')]} iterations each; single pass)"] = \
    vd.paired_verdict("EDSR-PP", "EDSR", per_image, scale=2, untestable=untestable)
for s in ex.SCALES:
    spent = f"EMBSR {iterations_of[(s, 'EMBSR')]} vs EDSR {iterations_of[(s, 'EDSR')]} iterations"
    claims31[f"EMBSR > EDSR at x{s} (equal width; {spent})"] = vd.paired_verdict(
        "EMBSR", "EDSR", per_image, scale=s, untestable=untestable)
    if settings.self_ensemble:
        claims31[f"EMBSR > EDSR+ at x{s} (both self-ensembled; {spent})"] = vd.paired_verdict(
            "EMBSR", "EDSR+", per_image, scale=s, untestable=untestable)
run.write_table(table31, "table_3_1_div2k", thesis_ref="Table 3.1", sources=["sr_train", "sr_eval"],
                caption=f"Mean PSNR (dB) on {len(data.evaluation.images)} evaluation images ({data.kind}: "
                        f"{data.description}), DIV2K convention (RGB, shave = scale + 6), beside the thesis's "
                        "Table 3.1. The thesis's EDSR column (likely EDSR+) is beside our EDSR+; its bicubic row "
                        "is the EDSR paper's 100-image DIV2K value.",
                protocol={**ev.DIV2K_CONVENTION.as_dict(), **judged, **recorded}, verdicts=vd.with_rule(claims31))
run.write_table(per_image, "table_3_1_per_image", sources=["sr_train", "sr_eval"],
                caption="Table 3.1 per evaluation image: PSNR, SSIM and runtime of each method (the paired "
                        "differences of the verdicts are taken over these rows).",
                protocol={**ev.DIV2K_CONVENTION.as_dict(), **recorded})
for claim, verdict in vd.with_rule(claims31).items():
    print(f"{claim}: {verdict}")
table31

# %% [markdown]
# ## Set5 in the benchmark convention (Y, shave = scale)
#
# The same networks on the provided Set5 LR files of the reference subset. The classic bicubic route
# (Y resized in float) is shown beside the published bicubic values as a check of the protocol.

# %%
names31 = list(dict.fromkeys(per_image["method"]))
set5_means, set5_per_image = ev.benchmark_results(
    set5_root, lambda s: ev.table_3_1_methods(models, chains, settings, s, device=device_name), ex.SCALES, names31,
    limit=1 if dry_run else 0, crop_px=ex.DRY_RUN_EVAL_CROP_PX if dry_run else 0)
set5_claims = {"every learned method beats bicubic at every scale (Set5)": "not run: Set5 absent"}
if set5_root is not None:
    set5_claims = vd.beats_bicubic_verdicts(set5_per_image, label=" (Set5)", untestable=untestable)
    classic = ev.bicubic_classic_rows([p for s in (2, 4) for p in ev.benchmark_eval_pairs(
        set5_root, s, limit=1 if dry_run else 0, crop_px=ex.DRY_RUN_EVAL_CROP_PX if dry_run else 0)])
    set5_means = pd.concat([set5_means, classic], ignore_index=True)
run.write_table(set5_means, "set5_benchmark", sources=["sr_train", "set5_reference"],
                caption="Mean PSNR (dB) and SSIM on Set5 (provided LR files of the reference subset), benchmark "
                        "convention (Y of BT.601 rounded to 8 bit, shave = scale); 'not run' where Set5 is absent.",
                protocol={**ev.BENCHMARK_CONVENTION.as_dict(), **judged, **recorded}, verdicts=vd.with_rule(set5_claims))
for claim, verdict in vd.with_rule(set5_claims).items():
    print(f"{claim}: {verdict}")
set5_means

# %% [markdown]
# ## Runtime per image, parameters and training budget
#
# Equal width: EDSR and EDSR-PP share blocks, channels and residual scaling; EDSR-PP adds the pyramid
# branches. The budget counts each method's training iterations (a recycled module's include its
# parent's) and seconds on this machine.

# %%
runtime = tables.runtime_table(means, budget)
run.write_table(runtime, "runtime_parameters", sources=["sr_train", "sr_eval"],
                caption=f"Runtime per evaluation image ({device_name}, {torch.get_num_threads()} threads, tiled "
                        f"{settings.tile} px / overlap {settings.overlap}) and per output megapixel, parameters and "
                        "training budget of each method.",
                protocol={"edsr_budget": settings.edsr_budget, **recorded})
runtime

# %% [markdown]
# ## Table 3.2: DnCNN and DnResNet on misaligned and registered pairs (track 2), against doing nothing
#
# The networks are trained on the track-2 ("mild") training inputs against the x4 bicubic downscale
# of HR, either as given (misaligned) or registered to it by a sub-pixel translation (Section 3.3.2).
# All four are evaluated on the same registered evaluation pairs in the x4 domain (RGB PSNR, 6 pixels
# shaved after the registration margin). Rows the thesis does not have: what doing nothing scores (the
# degraded input registered to the target and scored as is, and the input as given, the same border
# cropped), and the two networks trained on misaligned pairs run on the evaluation inputs as given (no
# registration anywhere; the thesis does not say on which inputs its misaligned networks were scored). There is no bicubic row: the x4 domain has no change of size, so bicubic
# interpolation would be the identity; the registration itself resamples the input by a sub-pixel shift.
# Each denoiser is judged against the registered input by the noise rule. Those trained on misaligned pairs
# learn the average of the shifted targets (a blur of the shift range) and fall below it from the first
# steps, even started as the identity (`benchmarks/diag_misaligned_denoisers.py`, `docs/protocols.md`): the
# thesis's finding that registration is critical, not under-training. Without the real NTIRE 2018 files,
# the inputs come from the synthetic mild track (`graspsr_lib/sr/degradations.py`; `shift_factor` widens
# its misalignment), whose parameters are recorded below. Each colour training photograph is degraded
# `dn_draws` times with new kernels, noise and shifts, each grey one once (`dn_grey`: with every draw of
# the grey ones the outputs lose saturation on colour inputs; with none DnCNN over-fits the two colour
# photographs; `docs/protocols.md`, "Denoiser training data").

# %%
degraded_train = ex.track_inputs(data, "mild", side="train", seed=seed, shift_factor=shift_factor)
degraded_eval = ex.track_inputs(data, "mild", side="evaluation", seed=seed, shift_factor=shift_factor)
extra_draws = ex.denoiser_draws(data, "mild", seed=seed, draws=dn_draws, shift_factor=shift_factor,
                               grey=dn_grey)
denoisers = ex.train_denoisers(degraded_train, data, settings, extra_draws=extra_draws,
                               colour_only=ex.grey_left_out(dn_grey), **common)
dn_per_image = te.evaluate_denoisers(denoisers, degraded_eval, data, settings, device=device_name)
dn_means = ev.summarise(dn_per_image, ["method"])
table32 = tables.table_3_2(dn_means)
dn_untestable = vd.untestable_methods([m for group in te.table_3_2_methods(denoisers, settings) for m in group])
claims32 = vd.beats_reference_verdicts(dn_per_image, tables.REGISTERED_INPUT, untestable=dn_untestable,
                                       methods=list(denoisers))
claims32[f"{tables.REGISTERED_INPUT} > {tables.UNREGISTERED_INPUT}"] = vd.paired_verdict(
    tables.REGISTERED_INPUT, tables.UNREGISTERED_INPUT, dn_per_image)
for better, worse, claim in (
        ("DnResNet (aligned)", "DnResNet", "DnResNet on registered pairs > DnResNet on misaligned pairs"),
        ("DnCNN (aligned)", "DnCNN", "DnCNN on registered pairs > DnCNN on misaligned pairs"),
        ("DnResNet (aligned)", "DnCNN (aligned)", "DnResNet > DnCNN (registered pairs)"),
        ("DnResNet", "DnCNN", "DnResNet > DnCNN (misaligned pairs)"),
        ("DnCNN (aligned)", "DnCNN (unregistered input)", "DnCNN registered in training and evaluation > not at all"),
        ("DnResNet (aligned)", "DnResNet (unregistered input)",
         "DnResNet registered in training and evaluation > not at all")):
    claims32[claim] = vd.paired_verdict(better, worse, dn_per_image, untestable=dn_untestable)
shifts = findings.input_shifts(degraded_eval, data.evaluation, rounding=settings.rounding)
gains = tables.registration_gain_table(dn_per_image)
registration_note = findings.registration_note(gains, shifts, kind=degraded_eval.kind, shift_factor=shift_factor)
dn_protocol = {**te.DENOISER_PROTOCOL.as_dict(), "track": "mild", "inputs": degraded_eval.kind,
               "shift_factor": shift_factor, "dn_draws_used": 1 + len(extra_draws), "dn_grey": dn_grey, **judged, **recorded}
run.write_table(table32, "table_3_2_denoisers", thesis_ref="Table 3.2", sources=["sr_train", "sr_eval"],
                caption=f"Mean PSNR (dB) in the x4 domain against the x4 bicubic downscale of HR, on the registered "
                        f"{degraded_eval.kind} track-2 (mild) inputs of the evaluation images (the unregistered input "
                        "row: the inputs as given), beside the thesis's Table 3.2 (real NTIRE 2018 track 2, DIV2K "
                        "validation).", protocol=dn_protocol, verdicts=vd.with_rule(claims32))
run.write_table(dn_per_image, "table_3_2_per_image", sources=["sr_train", "sr_eval"],
                caption="Table 3.2 per evaluation image (the paired differences of the verdicts).", protocol=dn_protocol)
run.write_table(gains, "registration_gain", thesis_ref="Table 3.2", sources=["sr_train", "sr_eval"],
                caption="What registration gains in Table 3.2: mean paired difference over our evaluation images "
                        "(standard error beside) and the thesis's difference of its means.",
                protocol={**dn_protocol, "note": registration_note})
degradations = pd.concat([tables.degradation_table(degraded_train).assign(side="train"),
                          tables.degradation_table(degraded_eval).assign(side="evaluation")], ignore_index=True)
run.write_table(degradations, "track2_degradations", sources=["sr_train", "sr_eval"],
                caption="Track-2 (mild) inputs of Table 3.2: the synthetic generator's parameters per image "
                        "(or the real input files).", protocol={"seed": seed, "shift_factor": shift_factor})
run.write_table(shifts, "track2_shifts", sources=["sr_eval"],
                caption="Misalignment of the track-2 evaluation inputs in x4 LR pixels: drawn by the synthetic "
                        "generator (NaN for real inputs) and estimated by the registration (opposite sign).",
                protocol={"seed": seed, "shift_factor": shift_factor})
for claim, verdict in vd.with_rule(claims32).items():
    print(f"{claim}: {verdict}")
display(Markdown(registration_note))
table32

# %% [markdown]
# ## x4 crops: bicubic, EDSR+, EMBSR (as Fig 3.5, on the evaluation images)
#
# The value under each output is the PSNR of the crop shown (RGB, against the same HR crop); the caption
# gives the whole-image PSNR of the table.

# %%
pairs4 = ev.bicubic_eval_pairs(data, 4, rounding=settings.rounding, degradation=ev.DIV2K_LR_DEGRADATION[4])
shown = ["Bicubic", "EDSR+" if settings.self_ensemble else "EDSR", "EMBSR"]
rows = srfig.figure_rows(pairs4, outputs, shown, figure_images, input_label="x4 input", crop_px=figure_crop_px)
fig = srfig.comparison_figure(rows, crop_px=figure_crop_px)
caption = ("x4 super-resolution of evaluation images (centred HR crops; under each output the PSNR of the crop "
           "shown). Whole-image PSNR: " + srfig.psnr_summary(per_image[per_image["scale"] == 4], shown, figure_images))
run.write_figure(fig, "fig_x4_crops", sources=["sr_train", "sr_eval"], caption=caption,
                 protocol={**ev.DIV2K_CONVENTION.as_dict(), "crop_px": figure_crop_px,
                           "panel_values": srfig.CROP_PSNR_PROTOCOL})

# %% [markdown]
# ## Modules, learning curves and the chains for `graspsr upscale`
#
# Every trained module with its fingerprint, whether this run trained it or found it in the cache, and
# whether its validation PSNR (on images held apart from the training side, never the evaluation images
# or Set5) had converged: `val_gain_last_quarter_db` is its gain over the last quarter of the training.
# The learning curves draw that validation PSNR against the iterations. The EMBSR chains are registered
# for `graspsr upscale IMAGE --scale N`; when their weights are small they are also written beside these
# results (`embsr_weights/`).

# %%
roles = {**{n: track1_role(n, m) for n, m in models.track1.items()},
         **{f"edsr_x{s}": f"baseline x{s}" for s in models.edsr}, **{f"srcnn_x{s}": f"baseline x{s}" for s in models.srcnn},
         **{f"vdsr_x{s}": f"baseline x{s}" for s in models.vdsr}, **{n: "Table 3.2 (x4 domain)" for n in denoisers}}
named = {**models.track1, **{f"edsr_x{s}": m for s, m in models.edsr.items()},
         **{f"srcnn_x{s}": m for s, m in models.srcnn.items()}, **{f"vdsr_x{s}": m for s, m in models.vdsr.items()},
         **denoisers}
modules = tables.module_table(named, cached_before, roles)
run.write_table(modules, "modules", sources=["sr_train"],
                caption="Trained modules: size, training, convergence of the validation PSNR, fingerprint, origin.",
                protocol={"convergence_rule": CONVERGENCE_RULE, **recorded})
curves = srfig.curve_panels(named, roles)
if any(points for panel in curves.values() for _, points in panel):
    run.write_figure(srfig.learning_curves_figure(curves), "fig_learning_curves", sources=["sr_train"],
                     caption="Validation PSNR (dB, held-apart training-side images) against training iterations, "
                             "one line per module, one panel per role and scale.", protocol=recorded)
else:
    run.record_not_run("fig_learning_curves", kind="figure", caption="Learning curves of the trained modules.",
                       reason="no module recorded a validation curve")
weights_mb = sum((m.path / "weights.pt").stat().st_size for c in chains.values() for _, m in c.modules
                 if m.path is not None) / 2**20
exported = []
if not dry_run:
    register_chains(chains, profile=profile, tile=settings.tile, overlap=settings.overlap)
    if weights_mb < export_weights_mb:
        exported = export_chains(chains, run.output_dir / "embsr_weights", profile=profile, tile=settings.tile,
                                 overlap=settings.overlap)
weights = pd.DataFrame([{"file": str(f.relative_to(run.output_dir)), "bytes": f.stat().st_size} for f in exported])
run.write_table(weights if not weights.empty else pd.DataFrame([{"file": "not exported", "bytes": 0}]),
                "embsr_weights", sources=["sr_train"],
                caption=f"EMBSR chain weights ({weights_mb:.1f} MB) exported for graspsr upscale "
                        f"(limit {export_weights_mb} MB; never in dry runs).", protocol=recorded)
modules

# %%
run.finish()
