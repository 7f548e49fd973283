"""``graspsr upscale``: a clear error without a trained chain; cached and exported chains; input rules."""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from graspsr_lib import paths
from graspsr_lib.runner.commands import add_upscale_command
from graspsr_lib.sr import upscale
from graspsr_lib.sr.embedded import load_embedded
from graspsr_lib.sr.embsr import EMBSRConfig, ImageSet, embsr_chain, run_chain, train_track1
from tests.sr.tiny import tiny_embsr_config

PROFILE = "unit-test-profile"


@pytest.fixture()
def chains(isolated: Path) -> dict:
    hr = load_embedded("astronaut")[100:196, 150:246].copy()
    config = tiny_embsr_config()
    modules = train_track1(ImageSet.from_images({"a": hr}), config, cache_root=paths.cache_dir() / "sr_modules",
                           progress=False)
    return {s: embsr_chain(modules, s) for s in (2, 4, 8)}


def parser() -> argparse.ArgumentParser:
    root = argparse.ArgumentParser(prog="graspsr")
    add_upscale_command(root.add_subparsers(dest="command", required=True))
    return root


def save(path: Path, array: np.ndarray) -> Path:
    Image.fromarray(array).save(path)
    return path


def test_without_a_trained_chain_the_user_is_told_to_run_the_notebook(isolated: Path, capsys) -> None:
    image = save(isolated / "photo.png", np.zeros((10, 12, 3), np.uint8))
    with pytest.raises(FileNotFoundError, match=rf"no trained EMBSR x4 chain for profile '{PROFILE}'.*"
                                                rf"graspsr run 04_div2k_sr --profile {PROFILE}"):
        upscale.upscale_file(image, scale=4, profile=PROFILE)
    args = parser().parse_args(["upscale", str(image), "--scale", "4", "--profile", PROFILE])
    assert upscale.run_upscale(args) == 2
    assert "graspsr run 04_div2k_sr" in capsys.readouterr().err


def test_a_registered_chain_upscales_a_file_by_its_scale(isolated: Path, chains: dict, capsys) -> None:
    upscale.register_chains(chains, profile=PROFILE, tile=64, overlap=4)
    photo = load_embedded("chelsea")[:13, :11].copy()
    image = save(isolated / "cat.png", photo)
    args = parser().parse_args(["upscale", str(image), "--scale", "8", "--profile", PROFILE])
    assert upscale.run_upscale(args) == 0
    written = isolated / "cat_embsr_x8.png"
    assert capsys.readouterr().out.strip() == str(written)
    out = np.asarray(Image.open(written))
    assert out.shape == (104, 88, 3)
    assert np.array_equal(out, run_chain(chains[8], photo, tile=64, overlap=4))
    single = upscale.upscale_file(image, isolated / "single.png", scale=2, self_ensemble=False, profile=PROFILE)
    ensemble = upscale.upscale_file(image, isolated / "ensemble.png", scale=2, profile=PROFILE)
    assert np.asarray(Image.open(single)).shape == (26, 22, 3)
    assert not np.array_equal(np.asarray(Image.open(single)), np.asarray(Image.open(ensemble)))


def test_an_exported_chain_is_used_when_the_cache_has_none(isolated: Path, chains: dict) -> None:
    files = upscale.export_chains(chains, upscale.export_dir(PROFILE), profile=PROFILE, tile=64, overlap=4)
    assert upscale.export_dir(PROFILE) / "chains.json" in files
    assert len([p for p in files if p.name == "weights.pt"]) == 5
    assert not upscale.chains_manifest_path(PROFILE).exists()
    chain, record = upscale.load_trained_chain(4, profile=PROFILE)
    assert chain.module_names == ["sr4to2", "sr2to1"] and record["tile"] == 64
    image = save(isolated / "grey.png", np.full((9, 7), 128, np.uint8))
    out = np.asarray(Image.open(upscale.upscale_file(image, scale=4, profile=PROFILE)))
    assert out.shape == (36, 28, 3)


def test_bad_inputs_are_refused_with_the_file_named(isolated: Path, chains: dict, capsys) -> None:
    upscale.register_chains(chains, profile=PROFILE, tile=64, overlap=4)
    deep = isolated / "deep.png"
    Image.fromarray(np.full((8, 8), 40000, np.uint16)).save(deep)
    args = parser().parse_args(["upscale", str(deep), "--scale", "2", "--profile", PROFILE])
    assert upscale.run_upscale(args) == 2
    assert "deep.png" in capsys.readouterr().err
    rgba = np.zeros((8, 8, 4), np.uint8)
    rgba[..., 3] = 100
    with pytest.raises(ValueError, match="alpha channel is not fully opaque"):
        upscale.upscale_file(save(isolated / "rgba.png", rgba), scale=2, profile=PROFILE)
    image = save(isolated / "ok.png", np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="overwrite the input"):
        upscale.upscale_file(image, image, scale=2, profile=PROFILE)
    with pytest.raises(ValueError, match="--scale must be one of"):
        upscale.upscale_file(image, scale=3, profile=PROFILE)


# --- CLI behaviour (issue 10, items 7 and 9): --tile, progress, broken inputs, a bad cache folder ------------


def namespace(image: Path, **options: object) -> argparse.Namespace:
    """The arguments ``run_upscale`` receives, built directly (argparse's own checks bypassed)."""
    values = dict(image=image, out=None, scale=2, no_self_ensemble=False, profile=PROFILE, tile=None, overlap=None)
    return argparse.Namespace(**{**values, **options})


@pytest.mark.parametrize(("options", "message"), [
    ({"tile": 0}, r"--tile 0: expected a whole number of LR pixels >= 1 and larger than 2 x --overlap; omit --tile"),
    ({"tile": -5}, r"--tile -5: expected a whole number of LR pixels >= 1"),
    ({"overlap": -1}, r"--overlap -1: expected a whole number of LR pixels >= 0; omit --overlap"),
    ({"tile": 8, "overlap": 4}, r"--tile 8 must be larger than 2 x --overlap = 8 LR pixels"),
])
def test_bad_tile_options_are_refused_naming_the_option(isolated: Path, capsys, options: dict, message: str) -> None:
    image = save(isolated / "photo.png", np.zeros((10, 12, 3), np.uint8))
    assert upscale.run_upscale(namespace(image, **options)) == 2
    err = capsys.readouterr().err
    assert err.startswith("graspsr upscale: error: ") and "Traceback" not in err
    assert re.search(message, err), err
    with pytest.raises(ValueError, match=message):
        upscale.upscale_file(image, scale=2, profile=PROFILE, **options)
    assert not (isolated / "photo_embsr_x2.png").exists()


def test_tile_zero_is_not_the_default_even_with_a_chain(isolated: Path, chains: dict, capsys) -> None:
    upscale.register_chains(chains, profile=PROFILE, tile=64, overlap=4)
    image = save(isolated / "photo.png", load_embedded("chelsea")[:12, :10].copy())
    assert upscale.run_upscale(namespace(image, tile=0)) == 2
    assert "--tile 0" in capsys.readouterr().err
    assert not (isolated / "photo_embsr_x2.png").exists()


def test_a_truncated_png_gives_a_clean_error_and_exit_status_2(isolated: Path, capsys) -> None:
    good = save(isolated / "good.png", np.random.default_rng(1).integers(0, 256, (24, 24, 3), dtype=np.uint8))
    broken = isolated / "broken.png"
    broken.write_bytes(good.read_bytes()[:-40])
    assert upscale.run_upscale(namespace(broken)) == 2
    err = capsys.readouterr().err
    assert "broken.png" in err and "truncated" in err and "Traceback" not in err


def test_the_cli_reports_a_truncated_png_without_a_traceback(isolated: Path) -> None:
    good = save(isolated / "good.png", np.random.default_rng(2).integers(0, 256, (24, 24, 3), dtype=np.uint8))
    broken = isolated / "broken.png"
    broken.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    env = {**os.environ, paths.CACHE_DIR_ENV: str(isolated / "cache")}
    done = subprocess.run([sys.executable, "-m", "graspsr_lib", "upscale", str(broken), "--scale", "2"],
                          capture_output=True, text=True, env=env, cwd=paths.REPO_ROOT, timeout=300)
    assert done.returncode == 2, done.stderr
    assert "broken.png" in done.stderr and "Traceback" not in done.stderr


def test_a_cache_dir_that_is_a_file_gives_a_clean_error(isolated: Path, monkeypatch, capsys) -> None:
    not_a_folder = isolated / "cache-file"
    not_a_folder.write_text("")
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(not_a_folder))
    image = save(isolated / "photo.png", np.zeros((10, 12, 3), np.uint8))
    assert upscale.run_upscale(namespace(image)) == 2
    err = capsys.readouterr().err
    assert f"$GRASPSR_CACHE_DIR {not_a_folder} is a file, not a folder" in err and "Traceback" not in err


def test_progress_counts_every_network_pass_on_stderr(isolated: Path, chains: dict, monkeypatch, capsys) -> None:
    upscale.register_chains(chains, profile=PROFILE, tile=64, overlap=4)
    monkeypatch.setattr(upscale, "PROGRESS_DELAY_S", 0.0)
    image = save(isolated / "photo.png", load_embedded("chelsea")[:20, :18].copy())
    assert upscale.run_upscale(namespace(image, scale=4, tile=12, overlap=2)) == 0
    captured = capsys.readouterr()
    chain, _ = upscale.load_trained_chain(4, profile=PROFILE)
    # x4 = two x2 modules, tiles of 12 starting every 8 (the last flush with the border): 20x18 LR gives
    # 2x2 tiles, its 40x36 output 5x4 tiles; 8 ensemble passes per tile.
    total = upscale.chain_passes(chain, (20, 18), tile=12, overlap=2)
    assert total == (2 * 2 + 5 * 4) * 8
    assert f"{total}/{total}" in captured.err and chain.name in captured.err
    assert captured.out.strip() == str(isolated / "photo_embsr_x4.png")
    upscale.run_upscale(namespace(image, scale=4, tile=12, overlap=2, no_self_ensemble=True,
                                  out=isolated / "single.png"))
    assert f"{total // 8}/{total // 8}" in capsys.readouterr().err
