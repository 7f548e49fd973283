"""Accuracy change from int8: the transfer Ours(360) detector, ONNX Runtime fp32 against its int8 copy, on >= 500
held-out images.

int8 is post-training static quantisation (:func:`graspsr_lib.grasp.quantise.quantise_detector`: ONNX Runtime
``quantize_static``, QDQ, per-channel int8 weights) of the detector notebook 03 trains on the whole rendered
dataset, calibrated on ``--calibration-images`` images of that dataset (the images it trained on). The detector
is, with ``--from-cache``, the transfer Ours(360) of the current code read (never trained) from the model cache
``--model-cache`` under the key 03 computes with the profile's parameters
(:meth:`~graspsr_lib.grasp.detector_setup.DetectorSetup.transfer_key`); else ``--checkpoint`` or the profile's
committed ``results/<profile>/03_cornell_grasp_detection/ours360.pt``.

The quantisation recipe is chosen on training images only: every :data:`CANDIDATES` recipe is calibrated on the
same seeded draw of training images and compared with fp32 on ``--selection-images`` other training images
(seed 1, none of them calibration images); the chosen one (:func:`choose`: the highest top-1 agreement with
fp32, then the smallest accuracy loss at Jaccard 25%, then the earlier candidate) is the one measured on the
held-out images, and the record keeps every candidate's numbers (``selection``). ``--config NAME`` skips the
selection and uses that candidate.

The evaluation images are ones no model was trained on:

* ``rendered_heldout``: a second rendered dataset (:data:`HELDOUT`: another seed, so other objects, scenes,
  poses, cameras and textures) with every image of an object the training dataset also holds removed (whole
  held-out objects; an object is identified by its geometry, :func:`object_geometry`, since the procedural
  families' names repeat across seeds);
* ``real``: the Cornell reference subset, when present (the detector never saw a real image).

``--heldout real`` skips the rendered held-out set (rendering about 630 views takes about 20 CPU minutes on
an idle machine, far longer on a loaded one): then fewer than :data:`MIN_IMAGES` images are held out and the
record says so. ``--training-images N`` adds a separate, clearly labelled numerical comparison on ``N``
images the detector trained on (the same model and inputs in two precisions, as the bf16 benchmark does);
it never counts towards the held-out target (the selection images are reported the same way).

Each image goes through the label-free evaluation crop; the top-1 grasp is scored by the rectangle metric at
Jaccard 25/30/35/40%, once with the fp32 graph and once with the int8 graph, both in ONNX Runtime on
``--threads`` threads. Target: int8 loses at most 1 point at Jaccard 25% over all images.

int8 is *offered* only on a CPU with VNNI (``avx512_vnni`` / ``avx_vnni`` / AMX-INT8); elsewhere
(``int8_refusal``) it is quantised here with ``allow_slow`` for this measurement only, its timings show the
emulated kernels, and the record says that the speed claim cannot be checked on this CPU.

Writes ``results/benchmarks/grasp_int8_accuracy.json``.
Run: ``.venv/bin/python benchmarks/bench_grasp_int8_accuracy.py [--profile default] [--from-cache]
[--model-cache DIR] [--checkpoint PATH] [--calibration-images 128] [--selection-images 80] [--config NAME]
[--max-images N] [--threads 2] [--no-build] [--heldout rendered|real] [--training-images N]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspsr_lib import paths
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.common.roofline import gemm_limit_gflops, limit_context
from graspsr_lib.grasp.cornell import CornellDataset, find_cornell_root, load_cornell
from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.common.cache import Cache
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.detect import TRAINING_NOTEBOOK, default_checkpoint, load_committed_detector
from graspsr_lib.grasp.detector_setup import DetectorSetup
from graspsr_lib.grasp.export import OnnxDetector, export_detector, int8_refusal
from graspsr_lib.grasp.quantise import HEAD, QuantConfig, float_conv_nodes, input_digest, quantise_detector
from graspsr_lib.grasp.metric import THESIS_JACCARD_THRESHOLDS, rectangle_metric_at_thresholds
from graspsr_lib.grasp.training import accuracy, evaluation_samples, load_images, network_input
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset, is_built
from graspsr_lib.runner.profiles import notebook_parameters

NAME = "grasp_int8_accuracy"
TARGET_LOSS_POINTS = 1.0
"""Largest accuracy loss from int8 allowed at Jaccard 25%, percentage points (issue 16)."""
TARGET_THRESHOLD = 0.25
MIN_IMAGES = 500
HELDOUT = dataclasses.replace(RenderedDatasetParams.default(), seed=1, n_objects=170, n_clutter_images=0)
"""The held-out rendered dataset: the default one's settings with seed 1 and 170 objects (about 630 views,
no clutter scenes), so that >= 500 views remain once the objects shared with the training dataset are removed."""
BATCH = 8
FUSE = ("/features/fuse/conv/Conv", "/features/fuse/act/LeakyRelu")
"""The last trunk convolution and its activation (their output is the detection head's input)."""
CANDIDATES: tuple[QuantConfig, ...] = (
    QuantConfig("minmax_all"),
    QuantConfig("minmax_head_float", exclude=(HEAD,)),
    QuantConfig("minmax_head_float_reduce_range", exclude=(HEAD,), reduce_range=True),
    QuantConfig("minmax_head_fuse_float", exclude=(HEAD, *FUSE)),
    QuantConfig("percentile_head_float", calibration="percentile", percentile=99.999, exclude=(HEAD,)),
    QuantConfig("percentile_head_float_reduce_range", calibration="percentile", percentile=99.999, exclude=(HEAD,),
                reduce_range=True),
)
"""The recipes compared on training images (``minmax_all`` is the recipe of ``export.quantize_detector_int8``)."""


def mesh_source(object_name: str) -> str:
    """The source mesh of a rendered object name from a mesh pool (``blob474_broad`` -> ``blob474``); the
    identity of an object in a dataset without ``scenes.jsonl``."""
    return object_name.split("_", 1)[0]


def object_geometry(scene_object: dict) -> str:
    """Identity of a procedural rendered object: a digest of its parts (shapes, sizes in m, poses), as
    ``scenes.jsonl`` records them. Names such as ``bottle_bottle_0011`` repeat across datasets of different
    seeds for different objects, so they cannot say whether two datasets share an object."""
    return hashlib.sha256(json.dumps(scene_object["parts"], sort_keys=True).encode()).hexdigest()[:16]


def scene_objects(root: Path) -> dict[int, set[str]] | None:
    """Image id -> identities (:func:`object_geometry`) of the objects a rendered dataset's image shows,
    from its ``scenes.jsonl``; ``None`` when the dataset has none."""
    path = root / "scenes.jsonl"
    if not path.is_file():
        return None
    out: dict[int, set[str]] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        scene = json.loads(line)
        objects = scene.get("objects") or [scene.get("object")]
        if any(not isinstance(o, dict) or "parts" not in o for o in objects):
            raise ValueError(f"{path}:{number}: expected an object with its parts ('object' or 'objects')")
        out[int(scene["image_id"])] = {object_geometry(o) for o in objects}
    return out


def _identities(dataset: CornellDataset) -> dict[int, set[str]]:
    """Image id -> object identities: geometry digests from ``scenes.jsonl``, else source-mesh names."""
    scenes = scene_objects(dataset.root)
    if scenes is not None:
        return scenes
    return {sample.image_id: {mesh_source(sample.object_name)} for sample in dataset}


def training_sources(dataset: CornellDataset) -> set[str]:
    """Identities of every object of the training dataset (:func:`_identities`)."""
    return set().union(*_identities(dataset).values()) if len(dataset) else set()


def heldout_indices(heldout: CornellDataset, seen: set[str]) -> list[int]:
    """Indices of the held-out images none of whose objects the training dataset holds (whole objects out)."""
    identities = _identities(heldout)
    return [i for i, sample in enumerate(heldout)
            if sample.image_id in identities and not identities[sample.image_id] & seen]


def top1(detector: OnnxDetector, samples: list[CroppedSample], channels: str) -> tuple[np.ndarray, float]:
    """Top-1 grasps ``(N, 5)`` (crop pixels) of ``samples`` and the seconds per image (batches of :data:`BATCH`)."""
    grasps, _, seconds = top1_indexed(detector, samples, channels)
    return grasps, seconds


def top1_indexed(detector: OnnxDetector, samples: list[CroppedSample],
                 channels: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Top-1 grasps ``(N, 5)`` (crop pixels), their flat prediction indices ``(N,)`` (cell and anchor) and
    the seconds per image (batches of :data:`BATCH`)."""
    out, index, seconds = [], [], 0.0
    for start in range(0, len(samples), BATCH):
        x = torch.from_numpy(np.stack([network_input(s, channels) for s in samples[start:start + BATCH]]))
        tic = time.perf_counter()
        raw = detector(x)
        seconds += time.perf_counter() - tic
        decoded = detector.decode(raw.float())
        best = decoded.probability.argmax(dim=1)
        out.append(decoded.grasps[torch.arange(len(best)), best].double().numpy())
        index.append(best.numpy())
    return ((np.concatenate(out) if out else np.zeros((0, 5))), (np.concatenate(index) if index else np.zeros(0, int)),
            seconds / max(len(samples), 1))


def compare(fp32: np.ndarray, int8: np.ndarray, samples: list[CroppedSample]) -> dict[str, Any]:
    """Accuracies, change (int8 - fp32, points) and flipped images per threshold for one image set."""
    acc_fp32, unscorable = accuracy(fp32, samples)
    acc_int8, _ = accuracy(int8, samples)
    scorable = [i for i, s in enumerate(samples) if s.scorable]
    positives = [samples[i].positives for i in scorable]
    ok_fp32 = rectangle_metric_at_thresholds(fp32[scorable], positives) if scorable else {}
    ok_int8 = rectangle_metric_at_thresholds(int8[scorable], positives) if scorable else {}
    by_threshold = {}
    for t in THESIS_JACCARD_THRESHOLDS:
        a, b = ok_fp32.get(t, np.zeros(0, bool)), ok_int8.get(t, np.zeros(0, bool))
        by_threshold[f"{int(round(100 * t))}"] = {
            "fp32_accuracy": acc_fp32[t], "int8_accuracy": acc_int8[t], "change_points": acc_int8[t] - acc_fp32[t],
            "images_lost": int((a & ~b).sum()), "images_gained": int((~a & b).sum())}
    shift = np.linalg.norm(int8[:, :2] - fp32[:, :2], axis=1) if len(fp32) else np.zeros(0)
    return {"n_images": len(samples), "unscorable": unscorable, "by_threshold": by_threshold,
            "centre_shift_px_median": float(np.median(shift)) if len(shift) else float("nan"),
            "centre_shift_px_max": float(shift.max()) if len(shift) else float("nan")}


def choose(selection: dict[str, dict[str, Any]]) -> str:
    """The chosen candidate of ``selection`` (name -> its training-image comparison with ``top1_agreement``
    and ``by_threshold``): the highest top-1 agreement with fp32, then the smallest loss at Jaccard 25%, then
    the earliest (the dict's order). ``ValueError`` for an empty ``selection``."""
    if not selection:
        raise ValueError("selection: expected at least one candidate's results")
    key = f"{int(round(100 * TARGET_THRESHOLD))}"
    order = list(selection)
    return min(order, key=lambda n: (-selection[n]["top1_agreement"],
                                     -selection[n]["by_threshold"][key]["change_points"], order.index(n)))


@dataclasses.dataclass(frozen=True)
class Loaded:
    """The detector measured: model, where it came from (for the record) and the warnings about it."""

    model: Any
    source: dict[str, Any]
    warnings: list[str]
    checkpoint: Path
    extra: dict[str, Any] | None


def load_detector(args: argparse.Namespace, training: Any) -> Loaded:
    """The transfer Ours(360) from the model cache by the key of the current code (``--from-cache``), else the
    checkpoint file. ``LookupError`` naming the key and the cache when it is absent (never trained here)."""
    if args.from_cache:
        setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, args.profile))
        key = setup.transfer_key(ex.OURS_360, training)
        cache = Cache(args.model_cache) if args.model_cache is not None else Cache()
        entry = cache.lookup(key)
        if entry is None:
            raise LookupError(f"Ours(360): no transfer detector in the model cache {cache.root} under key {key.short} "
                              f"(the key {TRAINING_NOTEBOOK} gives it with profile {args.profile!r}); run `graspsr run "
                              f"{TRAINING_NOTEBOOK} --profile {args.profile}` first, or pass --model-cache")
        checkpoint = entry / "model.pt"
        loaded = load_committed_detector(checkpoint)
        return Loaded(loaded.model, {"from": "model cache", "cache_key": key.short, "cache_kind": key.kind,
                                     "row": ex.OURS_360.label(), "profile": args.profile,
                                     "training_notebook": TRAINING_NOTEBOOK},
                      loaded.warnings, checkpoint, loaded.extra)
    checkpoint = args.checkpoint or default_checkpoint(args.profile)
    if not checkpoint.is_file():
        raise FileNotFoundError(f"no detector checkpoint at {checkpoint}: run `graspsr run {TRAINING_NOTEBOOK} "
                                f"--profile {args.profile}` first, or pass --checkpoint or --from-cache")
    loaded = load_committed_detector(checkpoint)
    return Loaded(loaded.model, {"from": "checkpoint file", "checkpoint": paths.display_path(checkpoint)},
                  loaded.warnings, checkpoint, loaded.extra)


def ranges_key(config: QuantConfig) -> str:
    """Which calibration ranges ``config`` shares with the others (method, percentile, symmetry)."""
    return f"{config.calibration}_{config.percentile if config.calibration == 'percentile' else ''}_" \
           f"{int(config.activation_symmetric)}"


def parse_args() -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="default", help="profile whose notebook-03 detector is read")
    parser.add_argument("--from-cache", action="store_true",
                        help="read 03's transfer Ours(360) from the model cache by the current code's key")
    parser.add_argument("--model-cache", type=Path, default=None,
                        help="model cache root for --from-cache (default: the cache folder); only read")
    parser.add_argument("--checkpoint", type=Path, default=None, help="detector checkpoint (default: the profile's)")
    parser.add_argument("--calibration-images", type=int, default=128, help="training images for calibration")
    parser.add_argument("--selection-images", type=int, default=80,
                        help="other training images on which the recipe is chosen")
    parser.add_argument("--config", choices=[c.name for c in CANDIDATES], default=None,
                        help="use this recipe without the selection")
    parser.add_argument("--max-images", type=int, default=None, help="at most this many images per set (quick check)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-build", action="store_true", help="fail instead of rendering the held-out dataset")
    parser.add_argument("--heldout", choices=("rendered", "real"), default="rendered",
                        help="rendered: the held-out rendered dataset and the real subset; real: the real subset only")
    parser.add_argument("--training-images", type=int, default=0,
                        help="also compare on this many training images (numerical check, not held out)")
    args = parser.parse_args()
    if args.threads < 1 or args.calibration_images < 1 or args.selection_images < 1 or \
            (args.max_images is not None and args.max_images < 1):
        parser.error("--threads, --calibration-images, --selection-images and --max-images must be at least 1")
    if args.from_cache and args.checkpoint is not None:
        parser.error("--from-cache and --checkpoint: give one of them")
    return args


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    cpu_start = time.process_time()
    training_params = RenderedDatasetParams.default()
    if not is_built(training_params):
        raise SystemExit("the default rendered dataset (the detector's training images, for calibration) is not in "
                         "the cache: build it with `graspsr data build --size default`")
    use_rendered = args.heldout == "rendered"
    if use_rendered and args.no_build and not is_built(HELDOUT):
        raise SystemExit("the held-out rendered dataset is not in the cache (run without --no-build to render it, "
                         "or pass --heldout real)")
    training = load_cornell(build_rendered_dataset(training_params, progress=False))
    try:
        loaded = load_detector(args, training)
    except (LookupError, FileNotFoundError) as error:
        raise SystemExit(f"bench_grasp_int8_accuracy: {error}") from None
    config = loaded.model.config
    if config.channels != "rgb":
        raise SystemExit(f"{loaded.checkpoint}: the exported graph takes RGB; this detector is {config.channels.upper()}")
    size = config.input_size[0]
    heldout = load_cornell(build_rendered_dataset(HELDOUT, progress=True)) if use_rendered else None

    # Calibration: a seeded draw of the training images, through the same label-free evaluation crop.
    rng = np.random.default_rng(0)
    picked = sorted(rng.choice(len(training), size=min(args.calibration_images, len(training)), replace=False))
    calibration = [network_input(s, "rgb") for s in evaluation_samples(
        load_images(training, picked, depth=False, progress=False), size)]
    # Selection: other training images (seed 1), never calibration images and never held-out ones.
    unpicked = [i for i in range(len(training)) if i not in set(picked)]
    chosen_ids = sorted(np.random.default_rng(1).choice(unpicked, min(args.selection_images, len(unpicked)),
                                                        replace=False))
    selection_samples = evaluation_samples(load_images(training, chosen_ids, depth=False, progress=False), size)

    seen = training_sources(training)
    kept = heldout_indices(heldout, seen) if heldout is not None else []
    sets = {"rendered_heldout": (heldout.root, heldout, kept)} if heldout is not None else {}
    real_root = find_cornell_root(paths.reference_dir()) if paths.reference_dir() is not None else None
    if real_root is not None:
        real = load_cornell(real_root)
        sets["real"] = (real_root, real, list(range(len(real))))
    heldout_samples = {}
    for name, (root, dataset, indices) in sets.items():
        indices = indices if args.max_images is None else indices[:args.max_images]
        heldout_samples[name] = evaluation_samples(load_images(dataset, indices, depth=False, progress=False), size)
    heldout_digests = {input_digest(network_input(s, "rgb")) for samples in heldout_samples.values() for s in samples}
    caps = cpu_capabilities()
    refusal = int8_refusal(allow_slow=False, caps=caps)
    load_before = os.getloadavg()
    candidates = [c for c in CANDIDATES if args.config is None or c.name == args.config]
    with tempfile.TemporaryDirectory(prefix="graspsr_int8_") as folder:
        fp32_path = export_detector(loaded.model, Path(folder) / "detector.onnx", checkpoint=loaded.checkpoint,
                                    extra=loaded.extra).onnx
        fp32_detector = OnnxDetector(fp32_path, "onnxruntime", threads=args.threads)
        sel_fp32, sel_fp32_index, sel_fp32_s = top1_indexed(fp32_detector, selection_samples, "rgb")
        selection, int8_paths, quantise_seconds = {}, {}, {}
        for candidate in candidates:
            tic = time.process_time()
            int8_paths[candidate.name] = quantise_detector(
                fp32_path, calibration, Path(folder) / f"{candidate.name}.onnx", candidate,
                heldout_digests=heldout_digests, allow_slow=True, caps=caps,
                ranges_cache=Path(folder) / f"ranges_{ranges_key(candidate)}.json")
            quantise_seconds[candidate.name] = time.process_time() - tic
            detector = OnnxDetector(int8_paths[candidate.name], "onnxruntime", threads=args.threads)
            grasps, index, seconds = top1_indexed(detector, selection_samples, "rgb")
            selection[candidate.name] = {
                "config": candidate.as_dict(), "describe": candidate.describe(),
                "float_convolutions": float_conv_nodes(int8_paths[candidate.name]),
                "top1_agreement": float(np.mean(index == sel_fp32_index)) if len(index) else float("nan"),
                "seconds_per_image_int8": seconds, "quantise_cpu_seconds": quantise_seconds[candidate.name],
                **compare(sel_fp32, grasps, selection_samples)}
            print(f"  candidate {candidate.name}: top-1 agreement {selection[candidate.name]['top1_agreement']:.3f}, "
                  f"change at 25% {selection[candidate.name]['by_threshold']['25']['change_points']:+.2f} points",
                  flush=True)
        chosen = choose(selection) if args.config is None else args.config
        chosen_config = next(c for c in candidates if c.name == chosen)
        int8_detector = OnnxDetector(int8_paths[chosen], "onnxruntime", threads=args.threads)
        per_set, all_fp32, all_int8, all_samples, timing = {}, [], [], [], {"fp32": [], "int8": []}
        seen_set = None
        if args.training_images:
            rest = [i for i in unpicked if i not in set(chosen_ids)]
            extra_ids = sorted(np.random.default_rng(2).choice(rest, min(args.training_images, len(rest)),
                                                               replace=False))
            samples = evaluation_samples(load_images(training, extra_ids, depth=False, progress=False), size)
            fp32, fp32_s = top1(fp32_detector, samples, "rgb")
            int8, int8_s = top1(int8_detector, samples, "rgb")
            seen_set = {"what": "training images of the detector (neither calibration nor selection ones): a "
                                "numerical comparison, NOT held out, not counted in the target",
                        "root": paths.display_path(training.root), "seconds_per_image_fp32": fp32_s,
                        "seconds_per_image_int8": int8_s, **compare(fp32, int8, samples)}
        for name, (root, dataset, _) in sets.items():
            samples = heldout_samples[name]
            fp32, fp32_s = top1(fp32_detector, samples, "rgb")
            int8, int8_s = top1(int8_detector, samples, "rgb")
            per_set[name] = {"root": paths.display_path(root), "images_in_dataset": len(dataset),
                             "seconds_per_image_fp32": fp32_s, "seconds_per_image_int8": int8_s,
                             **compare(fp32, int8, samples)}
            timing["fp32"].append((fp32_s, len(samples)))
            timing["int8"].append((int8_s, len(samples)))
            all_fp32.append(fp32), all_int8.append(int8)
            all_samples += samples
    load_after = os.getloadavg()
    if not all_samples:
        raise SystemExit("no held-out images: the real Cornell subset is absent and --heldout real was given")
    overall = compare(np.concatenate(all_fp32), np.concatenate(all_int8), all_samples)
    loss = -overall["by_threshold"][f"{int(round(100 * TARGET_THRESHOLD))}"]["change_points"]
    mean_s = {k: sum(s * n for s, n in v) / max(sum(n for _, n in v), 1) for k, v in timing.items()}
    record = {
        "description": __doc__.splitlines()[0] + " " + __doc__.splitlines()[1],
        "detector_source": loaded.source,
        "checkpoint": paths.display_path(loaded.checkpoint), "detector": config.describe(),
        "weights_warnings": loaded.warnings,
        "quantisation": chosen_config.describe(),
        "quantisation_config": chosen_config.as_dict(),
        "calibration": {"dataset": "default rendered dataset (the detector's training images)",
                        "images": len(calibration), "seed": 0,
                        "heldout_overlap_checked": "no calibration input's sha256 is a held-out input's "
                                                   f"({len(heldout_digests)} held-out inputs)"},
        "selection": {"rule": "highest top-1 agreement (same cell and anchor) with fp32 on the selection images, "
                              "then smallest loss at Jaccard 25%, then the earlier candidate; training images only",
                      "images": len(selection_samples), "seed": 1,
                      "root": paths.display_path(training.root),
                      "what": "training images of the detector, not calibration images, not held out",
                      "fp32_seconds_per_image": sel_fp32_s,
                      "chosen": chosen, "chosen_by": "selection" if args.config is None else "--config",
                      "candidates": selection},
        "heldout_choice": args.heldout,
        "heldout_dataset": ({"params": dataclasses.asdict(HELDOUT),
                             "rule": "views of objects whose source mesh is in the training dataset removed",
                             "views_rendered": len(heldout), "views_kept": len(kept),
                             "training_sources": len(seen)} if heldout is not None else
                            "not used (--heldout real): only the real Cornell subset is held out"),
        "training_images_check": seen_set,
        "protocol": "label-free 360 evaluation crop, top-1 grasp, rectangle metric (Jaccard > t, angle < 30 deg), "
                    "images without a positive in the crop not scored; fp32 and int8 graphs both in ONNX Runtime",
        "n_images": overall["n_images"], "min_images": MIN_IMAGES, "enough_images": overall["n_images"] >= MIN_IMAGES,
        "target": f"int8 loses at most {TARGET_LOSS_POINTS} point at Jaccard {TARGET_THRESHOLD:.0%} (all images)",
        "loss_points_at_25": loss, "target_met": bool(loss <= TARGET_LOSS_POINTS and overall["n_images"] >= MIN_IMAGES),
        "loss_within_target_on_these_images": bool(loss <= TARGET_LOSS_POINTS),
        "all": overall, "sets": per_set,
        "seconds_per_image": mean_s, "int8_speedup_over_fp32": mean_s["fp32"] / mean_s["int8"],
        "quantise_cpu_seconds": quantise_seconds, "process_cpu_seconds": time.process_time() - cpu_start,
        "onnxruntime_threads": args.threads,
        "cpu": caps.as_record() if hasattr(caps, "as_record") else str(caps),
        "int8_offered_here": refusal is None, "int8_refusal": refusal,
        "speed_claim_checkable_here": refusal is None,
        "speed_note": ("this CPU has VNNI: the int8 timings are the real kernels" if refusal is None else
                       "this CPU has no VNNI (nor AMX-INT8): int8 kernels are emulated, so the timings here "
                       "do not test the issue's int8 speed claim (>= 1.5x the best fp32); only the accuracy "
                       "change is measured"),
        "load_average_before_after": [load_before, load_after],
        "roofline": {**limit_context("fp32", threads=args.threads),
                     "limit_int8": gemm_limit_gflops("int8", args.threads)},
    }
    out = write_benchmark(NAME, record)
    counts = ", ".join(f"{name}: {entry['n_images']}" for name, entry in per_set.items())
    print(f"chosen recipe {chosen}: {chosen_config.describe()}")
    print(f"{overall['n_images']} held-out images ({counts}), {overall['unscorable']} unscorable")
    for t, v in overall["by_threshold"].items():
        print(f"  Jaccard {t}%: fp32 {v['fp32_accuracy']:.2f}  int8 {v['int8_accuracy']:.2f}  "
              f"change {v['change_points']:+.2f} points  (lost {v['images_lost']}, gained {v['images_gained']})")
    print(f"per image: fp32 {1e3 * mean_s['fp32']:.1f} ms, int8 {1e3 * mean_s['int8']:.1f} ms "
          f"({record['int8_speedup_over_fp32']:.2f}x); {record['speed_note']}")
    print(f"target (loss <= {TARGET_LOSS_POINTS} point at 25% on >= {MIN_IMAGES} images): "
          f"{'met' if record['target_met'] else 'NOT met'}; {overall['n_images']} images")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
