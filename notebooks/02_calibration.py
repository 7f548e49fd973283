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
# # 02 Learning-based vision-robot calibration
#
# The thesis's automatic calibration (Section 2.2.5, Figs 2.4 and 2.5), run on the simulated robot:
# a Dobot Magician with its 27.5 mm gripper (`graspsr_lib.robot.arm`) and a RealSense D435 looking
# down at the workspace (`graspsr_lib.robot.workspace`). The robot puts a small red puck at random
# reachable places, moves out of view, and the vision side finds the puck in the camera image (colour
# and depth only); an affine vision-to-robot map with six coefficients is fitted with LASSO.
#
# * **Fig 2.5**: held-out error (mm) in x and y against the number of samples, with the 1.5 mm line
#   and the floor implied by the stated error sources (lens distortion of the D435 colour camera,
#   camera tilt and roll, arm repeatability).
# * **Beyond the thesis**: least squares, a homography, a quadratic map and a small MLP; and how the
#   curve moves when the detections are noisier (the thesis detected the object with its grasp detector).
# * **The scene** from the robot camera with the detected calibration points, and the pixel scale.

# %% tags=["parameters"]
profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder of this run (set by the runner; empty for interactive use)
data_dir: str = ""  # folder of real datasets (set by the runner; empty for data/)
reference_dir: str = ""  # folder of real reference subsets (set by the runner; empty when absent)
dry_run: bool = False  # a few placements only (set by the runner)
seed: int = 0  # seed of the experiment (each run derives its scene and placements from it) [>= 0]
n_runs: int = 2  # independent runs of the procedure (new scene, placements and noise each) [>= 1]
n_train: int = 100  # learning placements per run (the curve spans 1 to n_train samples) [>= 1]
n_test: int = 30  # held-out placements per run [>= 1]
n_orderings: int = 10  # orders of each run's learning placements (the first is the order placed) [>= 1]
mlp_sample_counts: list = [10, 20, 40, 70, 100]  # sample counts at which the MLP is fitted [each >= 1]
mlp_orderings: int = 3  # orders of the learning placements for the MLP [>= 1]
camera_tilt_deg: float = 2.0  # tilt of the camera from looking straight down, degrees [-45, 45]
camera_roll_deg: float = 1.0  # roll of the camera about its optical axis, degrees [-180, 180]
distortion_px_at_corner: float = 1.0  # lens distortion, displacement at the image corner, pixels [>= 0]

# %%

import pandas as pd

from graspsr_lib.report.compare import beside_thesis
from graspsr_lib.report.run import open_run
from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot.workspace import WorkspaceConfig

run = open_run("02_calibration", output_dir, profile)
run.set_seed(seed)
if dry_run:
    n_runs, n_train, n_test, n_orderings, mlp_orderings = 1, 8, 4, 1, 1
experiment = cal.CalibrationExperiment(
    n_runs=n_runs, n_train=n_train, n_test=n_test, n_orderings=n_orderings, seed=seed,
    mlp_sample_counts=tuple(int(n) for n in mlp_sample_counts), mlp_orderings=mlp_orderings,
    workspace=WorkspaceConfig(camera_tilt_deg=camera_tilt_deg, camera_roll_deg=camera_roll_deg,
                              distortion_px_at_corner=distortion_px_at_corner))
run.record_source("robot_simulation", role="source", kind="embedded", root=None,
                  note="PyBullet scene: Dobot Magician model, RealSense D435 camera model, red calibration puck")
thesis = thesis_table("calibration_claim")
thesis_samples = float(thesis.set_index("quantity").loc["min_samples", "value"])
protocol = {"map": f"affine, 6 coefficients, sklearn Lasso(alpha={cal.LASSO_ALPHA}) per robot axis",
            "error": "mean absolute error per robot axis on held-out placements, against the commanded positions",
            "crossing": "fewest samples from which the larger of the x and y mean errors stays at or below 1.5 mm",
            "detector": "redness blob, depth-validated, redness-weighted centroid in the 360x360 crop",
            "runs": n_runs, "learning_placements": n_train, "held_out_placements": n_test,
            "orderings": n_orderings}

# %% [markdown]
# ## The procedure
#
# Every run builds a new scene and repeats pick, place, park, look `n_train + n_test` times; the first
# `n_train` placements are the learning samples, the rest are held out. This is the slow part
# (about half a second of simulation and rendering per placement).

# %%
result = cal.run_experiment(experiment)
placements = result.placements
print(f"{len(placements)} placements in {n_runs} run(s); object found in {placements['found'].mean():.1%}")

# %% [markdown]
# ## Calibration error against the number of samples (Fig 2.5)
#
# Thesis: "the error is below 1.5 mm which is close to one pixel in vision if there are more than 40
# samples". The thesis does not say which error it bounds; here it is the mean absolute error per axis,
# and the crossing is where the larger of the two stays below 1.5 mm.

# %%
run.write_figure(cal.calibration_error_figure(result.summary, thesis_samples=thesis_samples),
                 "fig_2_5_calibration_error", thesis_ref="Fig 2.5", sources=["robot_simulation"],
                 caption="Held-out calibration error (mm) of the LASSO affine map in robot x and y against the number "
                         "of learning samples: mean over runs and orderings, 10-90 percentile band; dashed: the error "
                         "the stated sources alone imply (ideal detector); red: 1.5 mm.",
                 protocol=protocol)

# %%
claims = cal.claim_values(result)
table = beside_thesis(claims, thesis, keys=["quantity"], value_columns=["value"])
table = table.merge(claims[["quantity", "unit", "note"]], on="quantity", how="left")
crossing = claims.set_index("quantity").loc["min_samples", "value"]
floor = claims.set_index("quantity").loc["floor_at_max_mm", "value"]
at_max = claims.set_index("quantity").loc["max_error_mm", "value"]
crossing_text = (f"from {crossing:.0f} samples (thesis: more than {thesis_samples:.0f})" if pd.notna(crossing)
                 else f"never within {n_train} samples; error {at_max:.2f} mm at {n_train}, floor {floor:.2f} mm")
run.write_table(table, "calibration_claim", thesis_ref="Section 2.2.5",
                caption="Calibration claims of the thesis beside ours: error and sample count, pixel scale, workspace "
                        "and vision ranges; then our values the thesis does not state.",
                protocol=protocol, sources=["robot_simulation"],
                verdicts={"calibration error below 1.5 mm": crossing_text,
                          "error at the largest sample count": f"{at_max:.2f} mm against a floor of {floor:.2f} mm "
                                                               "from the stated sources"},
                float_digits=3)
table

# %% [markdown]
# The floor comes from the error sources the simulation was given, with values from the sensor and arm
# specifications: the D435 colour camera's uncorrected lens distortion (about 1 pixel at the image
# extremes, librealsense issue #1430), the arm's position repeatability of 0.2 mm (ISO 9283 style), and a
# camera tilt and roll of a careful hand mounting (an assumption; no specification states it). What is
# left above the floor is the detector's error and the physical placement error of the simulated gripper
# (the puck shifts when it is released: `placement_error_mm`).

# %%
counts = [1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100]
run.write_table(cal.curve_table(result.summary, counts), "calibration_curve", thesis_ref="Fig 2.5",
                caption="Held-out error (mm) of every map against the number of samples: mean and standard deviation "
                        "per axis, mean Euclidean error with its 10-90 percentiles, number of curves averaged.",
                protocol=protocol, sources=["robot_simulation"], float_digits=3)

# %% [markdown]
# ## Other maps (beyond the thesis)

# %%
run.write_figure(cal.method_comparison_figure(result.summary), "calibration_methods", sources=["robot_simulation"],
                 caption="Mean Euclidean held-out error (mm) of the LASSO and least-squares affine maps, a homography, "
                         "a quadratic map and a small MLP against the number of samples; dashed: stated sources only.",
                 protocol=protocol)

# %% [markdown]
# ## A noisier detector
#
# The thesis found the object with its grasp detector (step 5 of Fig 2.4), whose centre is less precise
# than a colour centroid. Gaussian noise added to every detection shows how the curve and its crossing
# move with the detector's precision.

# %%
sensitivity = cal.detection_noise_sensitivity(result, seed=seed)
run.write_figure(cal.noise_sensitivity_figure(sensitivity, thesis_samples=thesis_samples), "calibration_noise_curves",
                 sources=["robot_simulation"],
                 caption="LASSO held-out error (larger of x and y, mm) with Gaussian noise added to the detections.",
                 protocol={**protocol, "noise_px": list(cal.DETECTION_NOISE_PX)})
crossings = cal.noise_crossings(sensitivity)
run.write_table(crossings, "calibration_noise_crossings",
                caption="Samples from which the LASSO error stays below 1.5 mm (NaN: never within the samples), "
                        "per added detection noise (pixels per axis).",
                protocol=protocol, sources=["robot_simulation"], float_digits=2)
crossings

# %% [markdown]
# ## The scene from the robot camera, and the pixel scale
#
# Thesis: one pixel is about 1.35 x 1.13 mm^2. A square-pixel camera looking down gives the same scale
# along both axes; ours is the D435's 617 px focal length at 0.765 m from the table.

# %%
run_0 = placements[placements["run"] == 0]
run.write_figure(cal.scene_figure(result.scene_frame.rgb, result.crop_origin_px, run_0, result.lasso_map),
                 "calibration_scene", sources=["robot_simulation"],
                 caption="The robot camera's frame after the last placement of run 0 (arm parked), the 360x360 "
                         "workspace crop, and run 0's detected calibration points coloured by the fitted map's error.",
                 protocol=protocol)
pd.DataFrame([result.pixel_scale | {"fitted_mm_per_px_u": result.lasso_map.mm_per_pixel()[0],
                                    "fitted_mm_per_px_v": result.lasso_map.mm_per_pixel()[1]}])

# %% [markdown]
# ## Mapping a 5D grasp to the robot
#
# A grasp `(x, y, theta, w, h)` in crop pixels becomes the gripper's centre, yaw, opening and plate length
# in the robot frame through run 0's fitted map.

# %%
example = placements.loc[placements["run"] == 0, ["u_px", "v_px"]].head(3).to_numpy()
grasps = [[u, v, theta, 20.0, 10.0] for (u, v), theta in zip(example, (0.0, 0.5, 1.2))]
cal.map_grasps(result.lasso_map, grasps)

# %%
run.finish()
