"""06 takes 03's detectors by cache key: one setup from 03's parameters, the key 03 trains under, a clear miss."""
from __future__ import annotations

from pathlib import Path

import pytest

from graspsr_lib.common import precision
from graspsr_lib.common.cpu import default_precision
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.detector_setup import (
    DRY_RUN,
    SETUP_PARAMETERS,
    TRAINING_NOTEBOOK,
    DetectorSetup,
    cached_transfer_detector,
)
from graspsr_lib.grasp.training import load_images
from graspsr_lib.runner.profiles import available_profiles, notebook_parameters
from tests.grasp.test_training import write_tiny_cornell

TINY = {"seed": 0, "rendered_dataset": "smoke", "epochs": 1, "transfer_epochs": 1, "batch_size": 4,
        "learning_rate": 0.002, "width_darknet19": 0.125, "width_resnet50": 0.125, "width_alexnet": 0.125,
        "bf16": "false", "val_fraction": 0.3, "min_val_images": 0, "pretrained_dir": "", "device": "cpu"}


@pytest.mark.parametrize("profile", available_profiles())
def test_every_profile_gives_03_a_setup_that_06_rebuilds(profile: str) -> None:
    parameters = notebook_parameters(TRAINING_NOTEBOOK, profile)
    setup = DetectorSetup.from_parameters(parameters)
    assert setup.transfer_config.epochs == parameters["transfer_epochs"]
    assert setup.config.epochs == parameters["epochs"] and setup.widths["darknet19"] == parameters["width_darknet19"]
    assert setup.min_val_images == parameters["min_val_images"]
    if parameters["bf16"] == "auto":  # resolved by this CPU
        assert setup.config.bf16 == (default_precision() == "bf16") == setup.precision["bf16"]
    else:
        assert setup.config.bf16 == (parameters["bf16"] == "true")
    dry = DetectorSetup.from_parameters(parameters, dry_run=True)
    assert dry.rendered_dataset == DRY_RUN["rendered_dataset"] and dry.transfer_config.epochs == DRY_RUN["transfer_epochs"]
    assert dry.widths == {"darknet19": 0.125, "resnet50": 0.125, "alexnet": 0.125}


def test_missing_parameters_and_bad_devices_are_named() -> None:
    with pytest.raises(KeyError, match=r"missing \['min_val_images'\]"):
        DetectorSetup.from_parameters({k: v for k, v in TINY.items() if k != "min_val_images"})
    with pytest.raises(ValueError, match=r"device = 'gpu': expected 'auto', 'cpu' or 'cuda'"):
        DetectorSetup.from_parameters({**TINY, "device": "gpu"})
    assert set(TINY) == set(SETUP_PARAMETERS)


def test_the_resolved_precision_enters_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    dataset = CornellDataset.from_root(write_tiny_cornell(tmp_path / "cornell"))
    auto = {**TINY, "bf16": "auto"}
    monkeypatch.setattr(precision, "default_precision", lambda caps=None: "fp32")
    fp32 = DetectorSetup.from_parameters(auto)
    monkeypatch.setattr(precision, "default_precision", lambda caps=None: "bf16")
    bf16 = DetectorSetup.from_parameters(auto)
    assert (fp32.precision["precision"], bf16.precision["precision"]) == ("fp32", "bf16")
    assert fp32.transfer_key(ex.OURS_224, dataset) == DetectorSetup.from_parameters(TINY).transfer_key(ex.OURS_224, dataset)
    assert bf16.transfer_key(ex.OURS_224, dataset) != fp32.transfer_key(ex.OURS_224, dataset)


def test_06_finds_03s_detector_by_its_key_or_fails_naming_it(tmp_path: Path) -> None:
    dataset = CornellDataset.from_root(write_tiny_cornell(tmp_path / "cornell"))
    images = dict(enumerate(load_images(dataset, progress=False)))
    cache = tmp_path / "cache"
    setup = DetectorSetup.from_parameters(TINY)
    key = setup.transfer_key(ex.OURS_224, dataset)
    with pytest.raises(LookupError, match=rf"Darknet-19 224 offset RGB: no detector in the model cache .* under key "
                                          rf"{key.short} .*profile 'tiny'.*graspsr run 03_cornell_grasp_detection "
                                          rf"--profile tiny"):
        cached_transfer_detector(setup, ex.OURS_224, dataset, images, cache, profile="tiny", train_if_absent=False)
    # what 03 does (the same call), then 06's look-up by key finds it without training
    trained = setup.transfer_detector(ex.OURS_224, dataset, images, cache, progress=False)
    assert trained.record["from_cache"] is False and trained.key == key
    found = cached_transfer_detector(setup, ex.OURS_224, dataset, images, cache, profile="tiny", train_if_absent=False)
    assert found.record["from_cache"] is True and found.key == key
    # a drifted parameter is another key: a miss, never another model served
    drifted = DetectorSetup.from_parameters({**TINY, "learning_rate": 0.001})
    assert drifted.transfer_key(ex.OURS_224, dataset) != key
    with pytest.raises(LookupError, match="no detector in the model cache"):
        cached_transfer_detector(drifted, ex.OURS_224, dataset, images, cache, profile="tiny", train_if_absent=False)
