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
# # 01 Datasets
#
# What every later notebook trains and evaluates on, shown the way the thesis shows it:
#
# * **Fig 2.6**: Cornell-format images with their positive (green) and negative (red) grasp rectangles,
#   plates in blue. Drawn from the Cornell-format *source*: the real Cornell dataset under `data/` when
#   present, else the embedded dataset rendered by the PyBullet scene (built on first use, cached by a hash
#   of its parameters): then one labelled example per object family, with a few thin positives so that
#   the object stays visible. The reference subset in `../shared/data` is never drawn.
# * **Rectangle sizes**: the opening widths of the source beside the real reference subset's.
# * **Fig 1.3 style**: high-resolution photographs beside their MATLAB-bicubic x8 and x4 inputs, from the
#   embedded photographs (or DIV2K when present).
# * **Dataset statistics**: images, objects, rectangles and the NaN rectangles dropped, for every dataset
#   this run can see, with its role (source or reference) and kind (real or embedded).

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # one image per panel (set by the runner)
seed: int = 0  # seed of the choice of images shown [>= 0]
n_grasp_panels: int = 6  # Cornell-format images drawn in Fig 2.6 [>= 1]
n_sr_panels: int = 3  # photographs in the Fig 1.3-style panels [>= 1]
sr_crop_px: int = 192  # side of the HR crop shown in the SR panels, pixels [>= 1]
rendered_dataset: str = "default"  # size of the rendered embedded dataset used without real Cornell [one of: smoke, default, paper]

# %%
from pathlib import Path

import pandas as pd

from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.grasp.figures import cornell_examples_figure
from graspsr_lib.grasp.sources import cornell_source, dataset_files, statistics_row
from graspsr_lib.report.run import open_run
from graspsr_lib.robot.label_quality import opening_width_table
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset
from graspsr_lib.robot.rendered_figures import family_examples_figure
from graspsr_lib.sr.figures import lr_inputs_figure
from graspsr_lib.sr.sources import (photo_source, photo_statistics_row, reference_sr_sets,
                                    reference_statistics_row)

run = open_run("01_datasets", output_dir, profile)
rng = run.set_seed(seed)
sources_dir = Path(data_dir) if data_dir else None
reference = Path(reference_dir) if reference_dir else None
if dry_run:
    n_grasp_panels, n_sr_panels, rendered_dataset = 1, 1, "smoke"
rendered_params = RenderedDatasetParams.named(rendered_dataset) if rendered_dataset else None
rows = []

# %% [markdown]
# ## Cornell-format grasp data (Fig 2.6)

# %%
source = cornell_source(sources_dir)
if source.kind == "absent" and rendered_dataset:
    rendered_root = build_rendered_dataset(rendered_params)
    source = cornell_source(sources_dir, embedded_root=rendered_root)
print(source.description)
if source.root is not None:
    cornell = load_cornell(source.root)
    run.record_source("cornell", role="source", kind=source.kind, root=source.root, files=dataset_files(cornell))
    rows.append(statistics_row(cornell, f"Cornell-format source: {source.name}", "source", source.kind))
    if source.kind == "embedded" and rendered_params.generator == "families":
        # one labelled example per object family, a few thin positives each (the object stays visible)
        figure = family_examples_figure(source.root, rectangles=3)
        caption = (f"One image per object family of the rendered Cornell-format source ({source.name}), "
                   "cropped around its positives, with 3 of them drawn thin (openings green, plates blue).")
    else:
        shown = [cornell[int(i)] for i in sorted(rng.choice(len(cornell), min(n_grasp_panels, len(cornell)),
                                                            replace=False))]
        figure = cornell_examples_figure(shown)
        caption = (f"Images of the Cornell-format source ({source.kind}: {source.name}) with "
                   "positive (green) and negative (red) rectangles; plate edges in blue.")
    run.write_figure(figure, "fig_2_6_cornell_examples", thesis_ref="Fig 2.6", sources=["cornell"],
                     caption=caption, protocol={"corner_semantics": "p0->p1 is the gripper opening"})
else:
    run.record_source("cornell", role="source", kind="absent", root=None, note=source.description)
    rows.append({"dataset": "Cornell-format source", "role": "source", "kind": "absent",
                 "note": "not run: " + source.description})
    run.record_not_run("fig_2_6_cornell_examples", kind="figure", thesis_ref="Fig 2.6",
                       caption="Images of the Cornell-format source with their rectangles.",
                       reason=source.description)

# %% [markdown]
# The reference subset (`../shared/data/cornell`) is counted but never drawn: committed figures do not
# show reference images.

# %%
if reference is not None and (reference / "cornell").is_dir():
    cornell_ref = load_cornell(reference / "cornell")
    run.record_source("cornell_reference", role="reference", kind="real", root=reference / "cornell",
                      files=dataset_files(cornell_ref))
    rows.append(statistics_row(cornell_ref, "Cornell reference subset", "reference", "real"))
    if source.root is not None:
        widths = opening_width_table({f"source ({source.kind})": source.root,
                                      "reference subset (real)": reference / "cornell"})
        run.write_table(widths, "rectangle_sizes", sources=["cornell", "cornell_reference"],
                        caption="Opening widths w (pixels) of the positive and negative rectangles of the "
                                "Cornell-format source beside the real reference subset's.",
                        protocol={"opening_width": "mean length of edges p0p1 and p3p2, pixels"},
                        float_digits=1)
else:
    run.record_source("cornell_reference", role="reference", kind="absent", root=None)
    rows.append({"dataset": "Cornell reference subset", "role": "reference", "kind": "absent",
                 "note": "not run: no reference subsets"})

# %% [markdown]
# ## Super-resolution inputs (Fig 1.3 style)

# %%
photos = photo_source(sources_dir)
run.record_source("sr_photographs", role="source", kind=photos.kind, root=photos.root, files=photos.files(),
                  note=photos.name)
rows.append(photo_statistics_row(photos))
names = sorted(n for n in photos.images if photos.lossless[n])
shown_names = [names[int(i)] for i in sorted(rng.choice(len(names), min(n_sr_panels, len(names)), replace=False))]
fig = lr_inputs_figure([(n, photos.load(n)) for n in shown_names], scales=(8, 4), crop_px=sr_crop_px)
run.write_figure(fig, "fig_1_3_sr_inputs", thesis_ref="Fig 1.3", sources=["sr_photographs"],
                 caption=f"HR crops of {photos.name} (losslessly stored ones) beside their MATLAB-bicubic x8 and x4 inputs "
                         "(LR pixels enlarged nearest-neighbour for display).",
                 protocol={"downscaling": "MATLAB imresize bicubic, antialiased, of the modcropped image",
                           "crop_px": sr_crop_px})

reference_sets = reference_sr_sets(reference)
for name, root, files in reference_sets:
    run.record_source(f"sr_reference_{name}", role="reference", kind="real", root=root, files=files)
    rows.append(reference_statistics_row(name, files))
if not reference_sets:
    rows.append({"dataset": "SR reference sets", "role": "reference", "kind": "absent",
                 "note": "not run: no reference subsets"})

# %% [markdown]
# ## Dataset statistics
#
# The thesis (Section 2.3.1) describes the Cornell dataset as 855 images of 240 objects; the original
# release holds 885 images (ids 0100-0949 and 1000-1034). Rectangles with NaN corners are dropped whole
# (never the image) and counted here.

# %%
stats = pd.DataFrame(rows).convert_dtypes()
stats = stats[[c for c in stats.columns if c != "note"] + ["note"]]
run.write_table(stats, "dataset_statistics", caption="Datasets seen by this run: role, kind and counts.",
                protocol={"nan_rule": "drop the whole 4-line rectangle, count it",
                          "opening_width": "mean length of edges p0p1 and p3p2, pixels"},
                float_digits=1)
stats

# %%
run.finish()
