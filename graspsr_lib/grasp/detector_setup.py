"""The training setup of notebook 03's detectors, from 03's parameters: one source for 03 and for 06.

``03_cornell_grasp_detection`` trains the Table 2.1 detectors and the transfer detectors Ours(360) and
Ours(224) on the whole rendered dataset; ``06_robot_trials`` uses those transfer detectors. 06 used to copy
03's training parameters and call the training itself, so a drifted copy silently trained another model.
Now both build a :class:`DetectorSetup` from 03's parameter values (06 reads them from the profile, see
:func:`graspsr_lib.runner.profiles.notebook_parameters`), and 06 looks the detector up in the model cache
by the key 03 produces (:meth:`DetectorSetup.transfer_key`), failing with the key and the profile named when it
is absent (:func:`cached_transfer_detector`), or training exactly what 03 would
(:meth:`DetectorSetup.transfer_detector`, the call 03 makes).

The dry run's overrides of these parameters (:data:`DRY_RUN`) live here too, so that a dry-run 06 finds the
dry-run 03's detectors.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspsr_lib.common.cache import Cache, CacheKey
from graspsr_lib.common.precision import precision_record
from graspsr_lib.grasp.augment import AugmentConfig
from graspsr_lib.grasp.backbones import BACKBONES
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.experiments import RowSpec, transfer_detector, whole_dataset_split
from graspsr_lib.grasp.loss import LossConfig
from graspsr_lib.grasp.splits import SplitIndices
from graspsr_lib.grasp.training import DetectorSpec, LoadedImage, TrainConfig, TrainedDetector, as_cache, run_key

TRAINING_NOTEBOOK = "03_cornell_grasp_detection"
"""The notebook whose parameters decide the detectors."""
SETUP_PARAMETERS: tuple[str, ...] = (
    "seed", "rendered_dataset", "epochs", "transfer_epochs", "batch_size", "learning_rate", "width_darknet19",
    "width_resnet50", "width_alexnet", "bf16", "val_fraction", "min_val_images", "pretrained_dir", "device",
)
"""The parameters of :data:`TRAINING_NOTEBOOK` that decide its detectors (all of them must be given)."""
DRY_RUN: dict[str, Any] = {"rendered_dataset": "smoke", "epochs": 1, "transfer_epochs": 1, "width_darknet19": 0.125,
                           "width_resnet50": 0.125, "width_alexnet": 0.125, "min_val_images": 0}
"""The values a dry run of :data:`TRAINING_NOTEBOOK` uses instead of its parameters."""


def resolve_device(device: str) -> str:
    """``"cpu"`` or ``"cuda"``; ``"auto"``: cuda when available. ``ValueError`` naming ``device`` otherwise."""
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"device = {device!r}: expected 'auto', 'cpu' or 'cuda'")
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def pretrained_weights(pretrained_dir: str) -> dict[str, str]:
    """``{backbone: path}`` of the first file ``<backbone>*`` (sorted) in ``pretrained_dir`` per backbone;
    empty for an empty ``pretrained_dir``."""
    found: dict[str, str] = {}
    if pretrained_dir:
        for backbone in BACKBONES:
            files = sorted(Path(pretrained_dir).glob(f"{backbone}*"))
            if files:
                found[backbone] = str(files[0])
    return found


@dataclass(frozen=True)
class DetectorSetup:
    """How 03 trains its detectors: the Table 2.1 ``config``, the ``transfer_config``, the ``widths`` per
    backbone, the validation part (``val_fraction``, ``min_val_images``), ``seed``, ``pretrained`` weights per
    backbone, the resolved ``device`` and ``precision`` (:func:`~graspsr_lib.common.precision.precision_record`
    of the ``bf16`` setting), and the ``rendered_dataset`` the transfer detectors are trained on."""

    seed: int
    rendered_dataset: str
    val_fraction: float
    min_val_images: int
    widths: dict[str, float]
    config: TrainConfig
    transfer_config: TrainConfig
    device: str
    precision: dict[str, Any]
    pretrained: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_parameters(cls, parameters: Mapping[str, Any], *, dry_run: bool = False) -> DetectorSetup:
        """The setup of 03 run with ``parameters`` (its values of :data:`SETUP_PARAMETERS`; others are
        ignored), with :data:`DRY_RUN` applied when ``dry_run``. ``KeyError`` naming the missing ones."""
        missing = [name for name in SETUP_PARAMETERS if name not in parameters]
        if missing:
            raise KeyError(f"{TRAINING_NOTEBOOK} parameters: missing {missing}; expected all of {list(SETUP_PARAMETERS)}")
        p = {**{name: parameters[name] for name in SETUP_PARAMETERS}, **(DRY_RUN if dry_run else {})}
        device = resolve_device(p["device"])
        precision = precision_record(p["bf16"], device=device)

        def config(epochs: int) -> TrainConfig:
            return TrainConfig(epochs=epochs, batch_size=p["batch_size"], learning_rate=p["learning_rate"],
                               seed=p["seed"], augment=AugmentConfig(), loss=LossConfig(), bf16=precision["bf16"],
                               channels_last=True)

        widths = {"darknet19": p["width_darknet19"], "resnet50": p["width_resnet50"], "alexnet": p["width_alexnet"]}
        return cls(seed=p["seed"], rendered_dataset=p["rendered_dataset"], val_fraction=p["val_fraction"],
                   min_val_images=p["min_val_images"], widths=widths, config=config(p["epochs"]),
                   transfer_config=config(p["transfer_epochs"]), device=device, precision=precision,
                   pretrained=pretrained_weights(p["pretrained_dir"]))

    def transfer_split(self, dataset: CornellDataset) -> SplitIndices:
        """The training and validation images of a transfer detector (all of ``dataset``, whole objects held
        out for selection)."""
        return whole_dataset_split(dataset, val_fraction=self.val_fraction, seed=self.seed,
                                   min_val_images=self.min_val_images)

    def transfer_spec(self, row: RowSpec) -> DetectorSpec:
        """The detector of ``row`` at its backbone's width, with its ImageNet weights when given."""
        return row.detector(self.widths[row.backbone], self.pretrained.get(row.backbone))

    def transfer_key(self, row: RowSpec, dataset: CornellDataset) -> CacheKey:
        """The model-cache key of the transfer detector of ``row`` (the key :meth:`transfer_detector`
        trains under)."""
        parts = self.transfer_split(dataset)
        return run_key(self.transfer_spec(row), self.transfer_config, dataset, parts.train, parts.val,
                       device=self.device)

    def transfer_detector(self, row: RowSpec, dataset: CornellDataset, images: dict[int, LoadedImage],
                          cache_root: Cache | Path, *, progress: bool = True) -> TrainedDetector:
        """The transfer detector of ``row``: from the cache, else trained (the call 03 makes)."""
        return transfer_detector(row, dataset, images, self.transfer_config, self.widths[row.backbone], cache_root,
                                 val_fraction=self.val_fraction, seed=self.seed,
                                 pretrained=self.pretrained.get(row.backbone), device=self.device,
                                 progress=progress, min_val_images=self.min_val_images)

    def as_dict(self) -> dict[str, Any]:
        """Plain values for a protocol: both training configs, widths, validation rule, device, precision."""
        return {"training": self.config.as_dict(), "transfer_training": self.transfer_config.as_dict(),
                "widths": dict(self.widths), "val_fraction": self.val_fraction,
                "min_val_images": self.min_val_images, "seed": self.seed, "device": self.device,
                "precision": dict(self.precision), "rendered_dataset": self.rendered_dataset,
                "pretrained": dict(self.pretrained) or "none: random initialisation"}


def cached_transfer_detector(setup: DetectorSetup, row: RowSpec, dataset: CornellDataset,
                             images: dict[int, LoadedImage], cache_root: Cache | Path, *, profile: str,
                             train_if_absent: bool, progress: bool = True) -> TrainedDetector:
    """03's transfer detector of ``row`` looked up in the model cache by :meth:`DetectorSetup.transfer_key`.

    Absent: with ``train_if_absent`` it is trained exactly as 03 would (and cached under the same key, so
    03 reuses it); without, ``LookupError`` naming the row, the key, the cache folder and the command
    (``graspsr run 03_cornell_grasp_detection --profile <profile>``) that makes it.
    """
    cache = as_cache(cache_root)
    key = setup.transfer_key(row, dataset)
    if cache.lookup(key) is None and not train_if_absent:
        raise LookupError(
            f"{row.label()}: no detector in the model cache {cache.root} under key {key.short} (kind {key.kind}), "
            f"the key {TRAINING_NOTEBOOK} gives it with the parameters of profile {profile!r}; run "
            f"`graspsr run {TRAINING_NOTEBOOK} --profile {profile}` first (or let this notebook train it)")
    return setup.transfer_detector(row, dataset, images, cache, progress=progress)
