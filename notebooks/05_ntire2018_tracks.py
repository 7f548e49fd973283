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
# # 05 NTIRE 2018 tracks 1-3 (Tables 3.3-3.5, Figs 3.5-3.7)
#
# Thesis Section 3.3.4: EMBSR on NTIRE 2018 track 1 (x8 bicubic), track 2 (x4, mild blur and noise) and
# track 3 (x4, difficult blur and noise), against bicubic and EDSR.
#
# * The thesis's numbers are on the DIV2K **test** set, whose ground truth is not public. Here the
#   evaluation images are the DIV2K validation images (with the real track inputs when present) or the
#   embedded photographs with the synthetic tracks of `graspsr_lib/sr/degradations.py`; every table says
#   which. The thesis's rows (the top teams and EMBSR) are shown as reported, not as reproduced.
# * Track 1 reuses the EMBSR x8 chain and EDSR x8 trained by `04_div2k_sr` (the same settings give the
#   same fingerprints, so they come from the module cache); tracks 2 and 3 add one DnResNet per track
#   (trained on registered pairs) and recycle the second and third track-1 modules by short fine-tuning:
#   five long trainings and four recycled modules in all (Fig 3.1); with `recycle_pyramid` (this profile)
#   the x4 -> x2 and x8 -> x4 track-1 modules are recycled too: three long trainings, and the other six of
#   Fig 3.1's nine modules recycled (the sequential re-trainings are recycled modules as well).
# * EDSR on tracks 2 and 3 is the x4 EDSR of `04_div2k_sr`, trained on bicubic inputs, as in Figs 3.6
#   and 3.7. Track 2/3 outputs are scored after registering each to HR by a sub-pixel translation
#   (their inputs are not aligned with HR); the unregistered PSNR is given beside it.
# * Tables 3.3-3.5 put the thesis's values (`thesis_*`, DIV2K test set) and ours (`ours_*`, on the images
#   named in `ours_data`) in separate columns; the thesis's team entry "Ours" is the EMBSR row. EMBSR on
#   tracks 2 and 3 is run twice: on the raw inputs (as submitted to the challenge) and on the inputs
#   registered to the x4 bicubic downscale of HR first (an oracle that uses the ground truth).
# * Verdicts follow the noise rule of `graspsr_lib/sr/verdicts.py` (printed with every verdict table).
# * Runtimes are seconds per image on this machine; the thesis's are the challenge's (GPU) and are not
#   comparable.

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
batch_size: int = 8  # patches per batch (thesis 16) [>= 1]
patch: int = 32  # LR input patch of each module in pixels (thesis 48) [>= 4]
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
tile: int = 256  # tile side of the inference in LR pixels [>= 1]
overlap: int = 16  # tile overlap in LR pixels [>= 0]
threads: int = 0  # torch CPU threads of training and inference (0 keeps torch's default: all cores) [>= 0]
device: str = "auto"  # auto, cpu or cuda
figure_crop_px: int = 128  # side of the HR crops in the figures [>= 1]
shift_factor: float = 1.0  # misalignment range of the synthetic track-2/3 inputs relative to the default (+-1 x4 LR px); > 1 is harder, registration searches up to 8 LR px [> 0]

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
from graspsr_lib.sr.embsr import DEGRADED_TRACKS, embsr_chain, train_track
from graspsr_lib.sr.training import CONVERGENCE_RULE

run = open_run("05_ntire2018_tracks", output_dir, profile)
run.set_seed(seed)
if threads:
    torch.set_num_threads(threads)
device_name = ex.resolve_device(device)
settings = ex.SRSettings(
    sr_blocks=sr_blocks, sr_width=sr_width, sr_res_scale=sr_res_scale, pyramid_variant=pyramid_variant,
    bicubic_residual=bicubic_residual, dn_blocks=dn_blocks, dn_width=dn_width, batch_size=batch_size, patch=patch,
    iterations=iterations, lr=lr, lr_step_fraction=lr_step_fraction, lr_decay=lr_decay,
    fine_tune_iterations=fine_tune_iterations, fine_tune_lr=fine_tune_lr,
    dn_iterations=dn_iterations or None, bf16=ex.training_bf16(precision), channels_last=channels_last,
    validation_images=n_validation_images, validate_every=validate_every, srcnn_lr=srcnn_lr, x8_patch=x8_patch,
    keep_best=keep_best,
    threads=threads or None, seed=seed,
    sequential_retraining=sequential_retraining, recycle_pyramid=recycle_pyramid, self_ensemble=self_ensemble,
    edsr_budget=edsr_budget,
    tile=tile, overlap=overlap)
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
common = {"cache_root": cache_root, "progress": True, "device": device_name}
recorded = {"settings": settings.as_dict(), "data": data.description, "dry_run": dry_run, "device": device_name}
figure_images = data.evaluation.names[:2]
edsr_name = "EDSR+" if settings.self_ensemble else "EDSR"
judged = {vd.NOISE_RULE_KEY: vd.NOISE_RULE}
crop_protocol = {**ev.DIV2K_CONVENTION.as_dict(), "crop_px": figure_crop_px, "panel_values": srfig.CROP_PSNR_PROTOCOL}
print(data.description)

# %% [markdown]
# ## Track-1 modules and EDSR (from `04_div2k_sr` through the cache)

# %%
models = ex.train_sr_models(data, settings, single_networks=False, **common)
known = {m.fingerprint: m for m in [*models.track1.values(), *models.edsr.values()]}

shown = ["Bicubic", edsr_name, "EMBSR"]

# %% [markdown]
# ## Table 3.3 and Fig 3.5: track 1, x8 bicubic

# %%
pairs8 = ev.bicubic_eval_pairs(data, 8, rounding=settings.rounding, degradation=ev.DIV2K_LR_DEGRADATION[8])
embsr8 = embsr_chain(models.track1, 8, self_ensemble=settings.self_ensemble,
                     sequential_retraining=settings.sequential_retraining)
methods8 = [ev.bicubic_method(8), ev.module_method(edsr_name, models.edsr[8], settings,
                                                   self_ensemble=settings.self_ensemble, device=device_name),
            ev.chain_method("EMBSR", embsr8, settings, device=device_name)]
outputs8 = {}
per8 = ev.evaluate(methods8, pairs8, ev.DIV2K_CONVENTION, outputs=outputs8, keep=figure_images)
means8 = ev.summarise(per8, ["method"])
where8 = f"{len(pairs8)} image{'s' if len(pairs8) != 1 else ''}: {data.description}; x8 inputs: {pairs8[0].lr_source}"
table33 = tables.ntire_table("table_3_3", means8, ours_data=where8)
untestable8 = vd.untestable_methods(methods8)
claims33 = {f"EMBSR > {edsr_name} on track 1": vd.paired_verdict("EMBSR", edsr_name, per8, untestable=untestable8),
            "EMBSR > Bicubic on track 1": vd.paired_verdict("EMBSR", "Bicubic", per8, untestable=untestable8)}
run.write_table(table33, "table_3_3_track1", thesis_ref="Table 3.3", sources=["sr_train", "sr_eval"],
                caption="NTIRE 2018 track 1 (x8 bicubic): the thesis's values as reported (thesis_*, DIV2K test set) "
                        f"and ours (ours_*, {where8}), DIV2K convention; our runtime is seconds per image on "
                        f"{device_name}.",
                protocol={**ev.DIV2K_CONVENTION.as_dict(), **judged, **recorded}, verdicts=vd.with_rule(claims33))
run.write_figure(srfig.comparison_figure(srfig.figure_rows(pairs8, outputs8, shown, figure_images, input_label="x8 input",
                                                           crop_px=figure_crop_px), crop_px=figure_crop_px),
                 "fig_3_5_track1", thesis_ref="Fig 3.5", sources=["sr_train", "sr_eval"],
                 caption="Track 1 (x8 bicubic), centred HR crops of the evaluation images; under each output the PSNR "
                         "of the crop shown. Whole-image PSNR: " + srfig.psnr_summary(per8, shown, figure_images),
                 protocol=crop_protocol)
for claim, verdict in vd.with_rule(claims33).items():
    print(f"{claim}: {verdict}")
table33

# %% [markdown]
# ## Tables 3.4, 3.5 and Figs 3.6, 3.7: tracks 2 and 3, x4 with blur and noise
#
# Each track's chain is its denoiser `dn_<track>` (DnResNet, trained on the registered training inputs: the
# colour photographs degraded `dn_draws` times, the grey ones once with `dn_grey`) followed by the x4 -> x2 and
# x2 -> x1 modules of track 1 recycled on the denoiser's outputs (all training photographs).

# %%
track_modules = {}
track_tables = {}
track_eval_inputs = {}
degradation_frames = []
for track, table_name, fig_name, thesis_ref, thesis_fig in (
        ("mild", "table_3_4_track2", "fig_3_6_track2", "Table 3.4", "Fig 3.6"),
        ("difficult", "table_3_5_track3", "fig_3_7_track3", "Table 3.5", "Fig 3.7")):
    degraded_train = ex.track_inputs(data, track, side="train", seed=seed, shift_factor=shift_factor)
    degraded_eval = ex.track_inputs(data, track, side="evaluation", seed=seed, shift_factor=shift_factor)
    track_eval_inputs[track] = degraded_eval
    degradation_frames += [tables.degradation_table(degraded_train).assign(track=track, side="train"),
                           tables.degradation_table(degraded_eval).assign(track=track, side="evaluation")]
    extra_draws = ex.denoiser_draws(data, track, seed=seed, draws=dn_draws, shift_factor=shift_factor,
                                   grey=dn_grey)
    modules = train_track(degraded_train, data.train, models.track1, settings.embsr_config(),
                          denoiser_draws=extra_draws, denoiser_colour_only=ex.grey_left_out(dn_grey), **common)
    track_modules.update(modules)
    known.update({m.fingerprint: m for m in modules.values()})
    chain = embsr_chain(modules, track, self_ensemble=settings.self_ensemble)
    pairs = te.track_eval_pairs(degraded_eval, data)
    registered_pairs = te.track_eval_pairs(degraded_eval, data, registered_input=True, rounding=settings.rounding)
    methods = [ev.bicubic_method(4), ev.module_method(edsr_name, models.edsr[4], settings,
                                                      self_ensemble=settings.self_ensemble, device=device_name),
               ev.chain_method("EMBSR", chain, settings, device=device_name)]
    oracle = ev.chain_method(te.REGISTERED_INPUT_EMBSR, chain, settings, device=device_name)
    outputs = {}
    per_image = pd.concat([
        ev.evaluate(methods, pairs, ev.DIV2K_CONVENTION, register_to_hr=True, outputs=outputs, keep=figure_images),
        ev.evaluate([oracle], registered_pairs, ev.DIV2K_CONVENTION, register_to_hr=True)], ignore_index=True)
    means = ev.summarise(per_image, ["method"])
    where = f"{len(pairs)} image{'s' if len(pairs) != 1 else ''}: {data.description}; {degraded_eval.kind} {track} x4 inputs (shift_factor {shift_factor:g})"
    thesis_key = {"mild": "table_3_4", "difficult": "table_3_5"}[track]
    untestable = vd.untestable_methods([*methods, oracle])
    claims = {f"EMBSR > {edsr_name} on the {track} track": vd.paired_verdict("EMBSR", edsr_name, per_image,
                                                                             untestable=untestable),
              f"EMBSR > Bicubic on the {track} track": vd.paired_verdict("EMBSR", "Bicubic", per_image,
                                                                         untestable=untestable)}
    note = findings.misalignment_note(means, registered_input=te.REGISTERED_INPUT_EMBSR)
    track_tables[track] = run.write_table(
        tables.ntire_table(thesis_key, means, ours_data=where), table_name,
        thesis_ref=thesis_ref, sources=["sr_train", "sr_eval"],
        caption=f"NTIRE 2018 track {2 if track == 'mild' else 3} ({track}, x4): the thesis's values as reported "
                f"(thesis_*, DIV2K test set) and ours (ours_*, {where}); our PSNR and SSIM after registering each "
                "output to HR by a translation (DIV2K convention), the unregistered PSNR beside; EMBSR on the raw "
                "inputs and on the inputs registered to the x4 bicubic of HR first (oracle).",
        protocol={**ev.DIV2K_CONVENTION.as_dict(), "registered_to_hr": "translation, sub-pixel",
                  "unregistered_vs_registered": note, **judged, **recorded},
        verdicts=vd.with_rule(claims))
    for claim, verdict in vd.with_rule(claims).items():
        print(f"{claim}: {verdict}")
    display(Markdown(f"**Track {track}.** {note}"))
    run.write_figure(srfig.comparison_figure(srfig.figure_rows(pairs, outputs, shown, figure_images,
                                                               input_label=f"{track} x4 input", crop_px=figure_crop_px),
                                             crop_px=figure_crop_px),
                     fig_name, thesis_ref=thesis_fig, sources=["sr_train", "sr_eval"],
                     caption=f"Track {track} (x4), centred HR crops of the outputs registered to HR (as scored); under "
                             "each output the PSNR of the crop shown. Whole-image PSNR after registration: "
                             + srfig.psnr_summary(per_image, shown, figure_images),
                     protocol=crop_protocol)
track_tables["mild"]

# %%
track_tables["difficult"]

# %% [markdown]
# ## Fig 1.3: the inputs of the three tracks beside HR
#
# As the thesis's Fig 1.3: an HR crop of an evaluation image beside the same region of its x8 bicubic
# input (track 1), its mild x4 input (track 2) and its difficult x4 input (track 3), each shown with its
# own pixels enlarged.

# %%
fig13_rows = []
for pair in pairs8[:len(figure_images)]:
    inputs = [("x8 bicubic (track 1)", pair.lr)] + [
        (f"{track} x4 (track {2 if track == 'mild' else 3})", track_eval_inputs[track].inputs[pair.name])
        for track in DEGRADED_TRACKS]
    fig13_rows.append((pair.name, data.evaluation.images[pair.name], inputs))
run.write_figure(srfig.input_crops_figure(fig13_rows, crop_px=2 * figure_crop_px), "fig_1_3_inputs",
                 thesis_ref="Fig 1.3", sources=["sr_eval"],
                 caption="HR crops of evaluation images beside the same region of the x8 bicubic input (track 1) and "
                         f"of the {track_eval_inputs['mild'].kind} mild and difficult x4 inputs (tracks 2 and 3).",
                 protocol={"crop_px": 2 * figure_crop_px, "shift_factor": shift_factor})

# %% [markdown]
# ## Inputs, modules and what came from the cache
#
# The synthetic generator's parameters per image, and every module with its origin (`cache` means it
# was trained before, by `04_div2k_sr` for the track-1 modules, EDSR and the track-2 DnResNet, and only
# loaded here) and whether its validation PSNR had converged (`val_gain_last_quarter_db`); the learning
# curves draw that validation PSNR against the iterations.

# %%
run.write_table(pd.concat(degradation_frames, ignore_index=True), "track_degradations", sources=["sr_train", "sr_eval"],
                caption="Track 2 and 3 inputs: the synthetic generator's parameters per image (or the real files).",
                protocol={"seed": seed, "shift_factor": shift_factor, "tracks": list(DEGRADED_TRACKS)})
named = {**models.track1, **{f"edsr_x{s}": models.edsr[s] for s in (4, 8)}, **track_modules}
roles = {n: ("recycled (fine-tuned)" if m.parent_fingerprint else "long training") for n, m in named.items()}
roles.update({"edsr_x4": "baseline", "edsr_x8": "baseline"})
modules_table = tables.module_table(named, cached_before, roles)
track_of = {n: track for track in DEGRADED_TRACKS for n in track_modules if n.endswith(f"_{track}")}
curve_roles = {n: (f"{track_of[n]} track modules" if n in track_of else "track 1, x2 modules" if n in models.track1
                   else f"EDSR baseline x{named[n].config.scale}") for n in named}
curves = srfig.curve_panels(named, curve_roles)
if any(points for panel in curves.values() for _, points in panel):
    run.write_figure(srfig.learning_curves_figure(curves), "fig_learning_curves", sources=["sr_train"],
                     caption="Validation PSNR (dB, held-apart training-side images) against training iterations, "
                             "one line per module, one panel per role and scale.", protocol=recorded)
else:
    run.record_not_run("fig_learning_curves", kind="figure", caption="Learning curves of the modules of Fig 3.1.",
                       reason="no module recorded a validation curve")
from_04 = [n for n in [*models.track1, "edsr_x4", "edsr_x8", "dn_mild"] if n in named]
retrained = modules_table[modules_table["module"].isin(from_04) & (modules_table["origin"] != "cache")]["module"]
reuse = ("all of 04_div2k_sr's modules came from the cache" if retrained.empty else
         f"trained here (not found in the cache): {', '.join(retrained)}")
run.write_table(modules_table, "modules", sources=["sr_train"], protocol={"convergence_rule": CONVERGENCE_RULE, **recorded},
                caption="Modules of Fig 3.1 used here (the thesis: five long trainings, four recycled); convergence of the "
                        "validation PSNR; origin cache or this run.",
                verdicts={"reuses the modules of 04_div2k_sr": reuse,
                          "long trainings and recycled modules of the EMBSR chains (Fig 3.1: 5 and 4)":
                              tables.recycling_count(modules_table)})
print(reuse)
modules_table

# %%
run.finish()
