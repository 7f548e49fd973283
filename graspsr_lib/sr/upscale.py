"""``graspsr upscale IMAGE --scale N``: upscale a user's own image with a trained EMBSR chain.

``04_div2k_sr`` trains the chains and records them with :func:`register_chains` in
``paths.cache_dir()/sr_chains/<profile>.json`` (module fingerprints in chain order); it may also
export them with their weights (:func:`export_chains`) into ``results/<profile>/04_div2k_sr/embsr_weights``,
which is committed when small. :func:`load_trained_chain` looks in the cache first, then in the export.

Input rules: the image is read by :func:`graspsr_lib.sr.datasets.read_image` (8-bit only; grey is
replicated to RGB; an alpha channel must be fully opaque; 16-bit is refused). Any size works: the
output is exactly ``scale`` times the input (no cropping), written as an 8-bit RGB PNG.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.sr.datasets import read_image
from graspsr_lib.sr.embsr import Chain, run_chain
from graspsr_lib.sr.training import MODULE_FILE, load_module

CHAIN_SCALES: tuple[int, ...] = (2, 4, 8)
MANIFEST_NAME = "chains.json"
EXPORT_FOLDER = "embsr_weights"
TRAINING_NOTEBOOK = "04_div2k_sr"
DEFAULT_TILE = 256
DEFAULT_OVERLAP = 16


def chains_manifest_path(profile: str) -> Path:
    """``paths.cache_dir()/sr_chains/<profile>.json``."""
    return paths.cache_dir() / "sr_chains" / f"{profile}.json"


def export_dir(profile: str) -> Path:
    """``results/<profile>/04_div2k_sr/embsr_weights``: where committed chains live."""
    return paths.results_dir(profile) / TRAINING_NOTEBOOK / EXPORT_FOLDER


def chains_record(chains: Mapping[int, Chain], *, profile: str, tile: int, overlap: int) -> dict[str, Any]:
    """JSON-ready description of ``chains`` (scale -> chain): module names and fingerprints in order."""
    return {
        "profile": profile,
        "tile": tile,
        "overlap": overlap,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "chains": {str(scale): {"name": chain.name, "self_ensemble": chain.self_ensemble,
                                "modules": [{"name": n, "fingerprint": m.fingerprint} for n, m in chain.modules]}
                   for scale, chain in chains.items()},
    }


def register_chains(chains: Mapping[int, Chain], *, profile: str, tile: int, overlap: int) -> Path:
    """Record ``chains`` (whose modules are in the module cache) as the trained chains of ``profile``."""
    path = chains_manifest_path(profile)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(chains_record(chains, profile=profile, tile=tile, overlap=overlap),
                                       indent=2, sort_keys=True) + "\n")
    return path


def export_chains(chains: Mapping[int, Chain], folder: Path, *, profile: str, tile: int, overlap: int) -> list[Path]:
    """Copy every module of ``chains`` (weights, config, history, metadata) and ``chains.json`` to ``folder``.

    Each module must have been saved (``module.path``). Returns the files written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for chain in chains.values():
        for _, module in chain.modules:
            if module.path is None:
                raise ValueError(f"module {module.fingerprint[:12]} of {chain.name} was never saved")
            target = folder / module.fingerprint
            if not target.is_dir():
                shutil.copytree(module.path, target)
            written += sorted(p for p in target.iterdir() if p.is_file())
    manifest = folder / MANIFEST_NAME
    atomic_write_text(manifest, json.dumps(chains_record(chains, profile=profile, tile=tile, overlap=overlap),
                                           indent=2, sort_keys=True) + "\n")
    return sorted(set(written)) + [manifest]


def load_trained_chain(scale: int, *, profile: str = "default", self_ensemble: bool = True,
                       device: str | torch.device = "cpu") -> tuple[Chain, dict[str, Any]]:
    """The EMBSR chain at ``scale`` trained by ``04_div2k_sr`` under ``profile``, and its record.

    Looks in the cache manifest, then in the committed export; raises ``FileNotFoundError`` telling the
    user to run the notebook when neither holds a complete chain.
    """
    if scale not in CHAIN_SCALES:
        raise ValueError(f"--scale must be one of {list(CHAIN_SCALES)}, got {scale!r}")
    looked = []
    for manifest, modules_dir in ((chains_manifest_path(profile), paths.cache_dir() / "sr_modules"),
                                  (export_dir(profile) / MANIFEST_NAME, export_dir(profile))):
        looked.append(paths.display_path(manifest))
        if not manifest.is_file():
            continue
        record = json.loads(manifest.read_text())
        entry = record.get("chains", {}).get(str(scale))
        if entry is None:
            continue
        folders = [modules_dir / m["fingerprint"] for m in entry["modules"]]
        if not all((f / MODULE_FILE).is_file() for f in folders):
            looked[-1] += " (modules missing)"
            continue
        modules = tuple((m["name"], load_module(f, device=device)) for m, f in zip(entry["modules"], folders))
        return Chain(entry["name"], modules, self_ensemble), record
    raise FileNotFoundError(
        f"no trained EMBSR x{scale} chain for profile {profile!r} (looked in {', '.join(looked)}): "
        f"run `graspsr run {TRAINING_NOTEBOOK} --profile {profile}` first"
    )


def upscale_file(
    input_path: str | Path,
    output_path: str | Path | None = None,
    *,
    scale: int,
    self_ensemble: bool = True,
    tile: int | None = None,
    overlap: int | None = None,
    profile: str = "default",
) -> Path:
    """Upscale the image file ``input_path`` by ``scale`` (2, 4 or 8) with the trained EMBSR chain.

    Writes an 8-bit RGB PNG of ``scale`` times the input size to ``output_path`` (default:
    ``<input stem>_embsr_x<scale>.png`` beside the input) and returns its path. ``tile`` and ``overlap``
    (LR pixels) default to those the chain was evaluated with.
    """
    source = Path(input_path)
    target = Path(output_path) if output_path is not None else source.with_name(f"{source.stem}_embsr_x{scale}.png")
    if target.resolve() == source.resolve():
        raise ValueError(f"output {target} would overwrite the input image")
    if target.suffix.lower() != ".png":
        raise ValueError(f"output {target}: expected a .png file name (the output is written losslessly)")
    image = read_image(source)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    chain, record = load_trained_chain(scale, profile=profile, self_ensemble=self_ensemble, device=device)
    out = run_chain(chain, image, tile=tile or int(record.get("tile", DEFAULT_TILE)),
                    overlap=overlap if overlap is not None else int(record.get("overlap", DEFAULT_OVERLAP)),
                    device=device)
    target.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(out), mode="RGB").save(target)
    return target


def add_upscale_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``upscale IMAGE --scale N [--no-self-ensemble] [--out PATH]`` to the ``graspsr`` subcommands."""
    parser = subparsers.add_parser("upscale", help="upscale your own image with a trained EMBSR chain")
    parser.add_argument("image", type=Path, help="8-bit image file (PNG, JPEG, ...)")
    parser.add_argument("--scale", type=int, required=True, choices=CHAIN_SCALES, help="upscaling factor")
    parser.add_argument("--out", type=Path, default=None,
                        help="output PNG (default <image stem>_embsr_x<scale>.png beside the image)")
    parser.add_argument("--no-self-ensemble", action="store_true",
                        help="one pass per module instead of the 8-variant geometric self-ensemble (8x faster)")
    parser.add_argument("--profile", default="default", help="profile whose trained chain to use")
    parser.add_argument("--tile", type=int, default=None, help="tile side in LR pixels (default: the chain's)")
    parser.add_argument("--overlap", type=int, default=None, help="tile overlap in LR pixels (default: the chain's)")
    return parser


def run_upscale(args: argparse.Namespace) -> int:
    """Run the ``upscale`` subcommand; print the output path. Returns 0, or 2 with the error on stderr."""
    try:
        written = upscale_file(args.image, args.out, scale=args.scale, self_ensemble=not args.no_self_ensemble,
                               tile=args.tile, overlap=args.overlap, profile=args.profile)
    except (FileNotFoundError, ValueError, TypeError) as error:
        print(f"graspsr upscale: error: {error}", file=sys.stderr)
        return 2
    print(written)
    return 0
