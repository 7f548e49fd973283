"""The bf16 setting: "auto" resolves by the CPU's native bf16, explicit settings are kept, bad ones named."""
from __future__ import annotations

import pytest

from graspsr_lib.common.cpu import capabilities_from_cpuinfo
from graspsr_lib.common.precision import parse_bf16, precision_record, resolve_bf16
from graspsr_lib.grasp.multigrasp import MultiGraspConfig
from graspsr_lib.grasp.training import TrainConfig
from tests.common.test_cpu import CASCADE_FLAGS, SAPPHIRE_FLAGS, SKYLAKE_FLAGS, ZEN4_FLAGS, cpuinfo_text


def _caps(flags: str):
    return capabilities_from_cpuinfo(cpuinfo_text("test cpu", flags))


@pytest.mark.parametrize(("flags", "auto"), [(SKYLAKE_FLAGS, False), (CASCADE_FLAGS, False),
                                             (SAPPHIRE_FLAGS, True), (ZEN4_FLAGS, True)])
def test_auto_is_bf16_only_with_native_bf16(flags: str, auto: bool) -> None:
    caps = _caps(flags)
    assert resolve_bf16("auto", caps=caps) is auto
    for fixed in (True, False):  # an explicit setting wins on every CPU
        assert resolve_bf16(fixed, caps=caps) is fixed
        assert resolve_bf16(str(fixed).lower(), caps=caps) is fixed
    record = precision_record("auto", caps=caps)
    assert record["setting"] == "auto" and record["bf16"] is auto and record["native_bf16"] is auto
    assert record["precision"] == ("bf16" if auto else "fp32") and record["cpu_model"] == "test cpu"
    assert precision_record(True, caps=caps)["precision"] == "bf16"


def test_bad_settings_are_named() -> None:
    assert parse_bf16(" Auto ") == "auto" and parse_bf16("TRUE") is True and parse_bf16(False) is False
    assert parse_bf16("bf16") is True and parse_bf16("FP32") is False
    for bad in ("yes", 1, None, "fp16"):
        with pytest.raises(ValueError, match=r"bf16 = .*: expected one of \['auto', 'true', 'false'\]"):
            parse_bf16(bad)
    with pytest.raises(ValueError, match=r"device = 'tpu': expected 'cpu' or 'cuda"):
        resolve_bf16("auto", device="tpu")
    with pytest.raises(ValueError, match=r"TrainConfig.bf16 = 'maybe'"):
        TrainConfig(bf16="maybe")


def test_configs_hold_the_resolved_precision(monkeypatch: pytest.MonkeyPatch) -> None:
    """The configs resolve "auto" when made, so as_dict() (and the cache key built from it) holds the precision
    used: a bf16 model and an fp32 one never share a key."""
    from graspsr_lib.common import precision

    for native in (False, True):
        monkeypatch.setattr(precision, "default_precision", lambda caps=None, native=native: "bf16" if native else "fp32")
        train = TrainConfig(bf16="auto")
        multi = MultiGraspConfig()  # "auto" by default
        assert train.bf16 is native and train.as_dict()["bf16"] is native
        assert multi.bf16 is native and multi.as_dict()["bf16"] is native
        assert MultiGraspConfig(**multi.as_dict()) == multi  # a stored config reads back as itself
    assert TrainConfig().bf16 is False and TrainConfig(bf16=True).bf16 is True
