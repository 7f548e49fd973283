"""Exported EMBSR chains (read by ``graspsr upscale``): key records, staleness warnings, safe loading."""
from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import pytest
import torch
from PIL import Image

from graspsr_lib import paths
from graspsr_lib.common.checkpoints import CheckpointError
from graspsr_lib.sr import upscale
from graspsr_lib.sr.embedded import load_embedded
from graspsr_lib.sr.embsr import EMBSRConfig, ImageSet, embsr_chain, train_track1
from tests.sr.tiny import tiny_embsr_config

PROFILE = "unit-test-export"
REPO_RESULTS = paths.RESULTS_DIR


@pytest.fixture()
def exported(isolated: Path) -> Path:
    """Tiny chains trained into the temporary cache and exported for ``PROFILE``; returns the export folder."""
    hr = load_embedded("astronaut")[100:196, 150:246].copy()
    modules = train_track1(ImageSet.from_images({"a": hr}), tiny_embsr_config(),
                           cache_root=paths.cache_dir() / "sr_modules", progress=False)
    chains = {s: embsr_chain(modules, s) for s in (2, 4, 8)}
    upscale.export_chains(chains, upscale.export_dir(PROFILE), profile=PROFILE, tile=64, overlap=4)
    return upscale.export_dir(PROFILE)


class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_exported_modules_carry_their_key_and_load_without_warning(exported: Path) -> None:
    folders = [p for p in exported.iterdir() if p.is_dir()]
    assert len(folders) == 5
    for folder in folders:
        record = json.loads((folder / "key.json").read_text())
        assert record["kind"] == "sr_module" and record["digest"] == folder.name
    with warnings.catch_warnings():
        warnings.simplefilter("error", upscale.StaleChainWarning)
        chain, record = upscale.load_trained_chain(8, profile=PROFILE)
    assert record["warnings"] == [] and chain.module_names[0] == "sr8to4"
    assert record["source"] == paths.display_path(exported / "chains.json")


def test_a_stale_or_keyless_exported_module_loads_with_a_warning_naming_the_command(exported: Path) -> None:
    chain_record = json.loads((exported / "chains.json").read_text())["chains"]["4"]["modules"]
    stale, keyless = (exported / m["fingerprint"] for m in chain_record)
    key = json.loads((stale / "key.json").read_text())
    key["inputs"]["code"]["graspsr_lib.sr.training"] = "0" * 64
    (stale / "key.json").write_text(json.dumps(key))
    (keyless / "key.json").unlink()
    with pytest.warns(upscale.StaleChainWarning) as caught:
        chain, record = upscale.load_trained_chain(4, profile=PROFILE)
    assert chain.module_names == ["sr4to2", "sr2to1"]
    command = f"graspsr run 04_div2k_sr --profile {PROFILE}"
    assert len(record["warnings"]) == 2 and all(command in text for text in record["warnings"])
    assert "sr4to2" in record["warnings"][0] and "code of graspsr_lib.sr.training changed" in record["warnings"][0]
    assert "sr2to1" in record["warnings"][1] and "records no cache key" in record["warnings"][1]
    assert [str(w.message) for w in caught] == record["warnings"]


def test_an_exported_module_with_a_pickled_payload_is_refused_naming_the_file(exported: Path) -> None:
    module = json.loads((exported / "chains.json").read_text())["chains"]["2"]["modules"][0]["fingerprint"]
    weights = exported / module / "weights.pt"
    marker = exported.parent / "payload-ran"
    buffer = io.BytesIO()
    torch.save({"head.weight": _Payload(marker)}, buffer)
    weights.write_bytes(buffer.getvalue())
    with pytest.raises(CheckpointError, match=rf"{weights}: refused"):
        upscale.load_trained_chain(2, profile=PROFILE)
    assert not marker.exists()


@pytest.mark.skipif(not (REPO_RESULTS / "default" / "04_div2k_sr" / "embsr_weights" / "chains.json").is_file(),
                    reason="no committed EMBSR export")
def test_the_committed_exports_load_and_warn_exactly_when_stale(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The exported chains committed with results/default load from an empty cache; they warn (naming the
    command that regenerates them) exactly when their keys are not today's code's (the stale path itself is
    forced in test_an_upscaled_png_records_the_staleness_warnings)."""
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "empty-cache"))
    monkeypatch.setattr(paths, "RESULTS_DIR", REPO_RESULTS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain, record = upscale.load_trained_chain(8, profile="default")
    assert len(chain.modules) == 3 and record["source"].endswith("embsr_weights/chains.json")
    stale = [w for w in caught if issubclass(w.category, upscale.StaleChainWarning)]
    assert bool(stale) == bool(record["warnings"])
    assert all("graspsr run 04_div2k_sr --profile default" in w for w in record["warnings"])


def test_an_upscaled_png_records_the_staleness_warnings(exported: Path, tmp_path: Path) -> None:
    chain_record = json.loads((exported / "chains.json").read_text())["chains"]["2"]["modules"]
    (exported / chain_record[0]["fingerprint"] / "key.json").unlink()
    source = tmp_path / "small.png"
    Image.fromarray(load_embedded("astronaut")[:24, :24].copy()).save(source)
    with pytest.warns(upscale.StaleChainWarning):
        written = upscale.upscale_file(source, tmp_path / "big.png", scale=2, self_ensemble=False, profile=PROFILE)
    recorded = json.loads(Image.open(written).text[upscale.PROVENANCE_PNG_KEY])
    assert recorded["scale"] == 2 and recorded["self_ensemble"] is False
    assert len(recorded["warnings"]) == 1 and "records no cache key" in recorded["warnings"][0]
    assert "graspsr run 04_div2k_sr" in recorded["warnings"][0]
