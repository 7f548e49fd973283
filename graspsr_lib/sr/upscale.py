"""``graspsr upscale IMAGE --scale N``: upscale a user's own image with a trained EMBSR chain.

``04_div2k_sr`` trains the chains and records them with :func:`register_chains` in
``paths.cache_dir()/sr_chains/<profile>.json`` (module fingerprints in chain order); it may also
export them with their weights (:func:`export_chains`) into ``results/<profile>/04_div2k_sr/embsr_weights``,
which is committed when small. :func:`load_trained_chain` looks in the cache first, then in the export.

Each exported module folder carries its cache key (``key.json``, :mod:`graspsr_lib.common.cache`). When a
chain is loaded, :func:`graspsr_lib.common.cache.staleness` compares each module's recorded code
fingerprint and package versions with the current ones: a module whose key no longer matches (or that
records no key, as exports made before keys existed) still loads, with a :class:`StaleChainWarning` that
names the command regenerating it; the warnings are also returned in the chain's record (``"warnings"``).

Input rules: the image is read by :func:`graspsr_lib.sr.datasets.read_image` (8-bit only; grey is
replicated to RGB; an alpha channel must be fully opaque; 16-bit is refused). Any size works: the
output is exactly ``scale`` times the input (no cropping), written as an 8-bit RGB PNG.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from PIL.PngImagePlugin import PngInfo

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text, atomic_write_with, fsync_folder
from graspsr_lib.common.cache import KEY_FILE, staleness
from graspsr_lib.sr.datasets import read_image
from graspsr_lib.sr.embsr import Chain, run_chain
from graspsr_lib.sr.ensemble import DIHEDRAL_GROUP
from graspsr_lib.sr.tiling import tile_spans
from graspsr_lib.sr.training import DEFAULT_CACHE_FOLDER, MODULE_FILE, TrainedModule, load_module, module_folder

CHAIN_SCALES: tuple[int, ...] = (2, 4, 8)
MANIFEST_NAME = "chains.json"
EXPORT_FOLDER = "embsr_weights"
TRAINING_NOTEBOOK = "04_div2k_sr"
DEFAULT_TILE = 256
DEFAULT_OVERLAP = 16
#: Text chunk of an upscaled PNG holding its provenance (JSON: scale, tiling, chain, staleness warnings).
PROVENANCE_PNG_KEY = "graspsr-provenance"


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


class StaleChainWarning(UserWarning):
    """A chain module whose recorded cache key no longer matches the current code (or records none)."""


def regenerate_command(profile: str) -> str:
    """The command that retrains the chains of ``profile``: ``graspsr run 04_div2k_sr --profile <profile>``."""
    return f"graspsr run {TRAINING_NOTEBOOK} --profile {profile}"


def export_chains(chains: Mapping[int, Chain], folder: Path, *, profile: str, tile: int, overlap: int) -> list[Path]:
    """Copy every module of ``chains`` (weights, config, history, metadata, cache key) and ``chains.json``
    to ``folder`` (one sub-folder per module fingerprint, each appearing complete by one rename).

    Each module must have been saved (``module.path``). Returns the files written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for chain in chains.values():
        for _, module in chain.modules:
            target = folder / module.fingerprint
            if not (target / MODULE_FILE).is_file():
                _export_module(module, target, chain.name)
            written += sorted(p for p in target.iterdir() if p.is_file())
    manifest = folder / MANIFEST_NAME
    atomic_write_text(manifest, json.dumps(chains_record(chains, profile=profile, tile=tile, overlap=overlap),
                                           indent=2, sort_keys=True) + "\n")
    return sorted(set(written)) + [manifest]


def _export_module(module: TrainedModule, target: Path, chain_name: str) -> None:
    """Copy the saved folder of ``module`` to ``target`` (staged beside it, then renamed)."""
    if module.path is None:
        raise ValueError(f"module {module.fingerprint[:12]} of {chain_name} was never saved")
    staged = target.with_name(f".{target.name}.staging")
    shutil.rmtree(staged, ignore_errors=True)
    shutil.copytree(module.path, staged)
    if not (staged / KEY_FILE).is_file() and module.key_record is not None:
        atomic_write_text(staged / KEY_FILE, json.dumps(module.key_record, indent=1, sort_keys=True) + "\n")
    shutil.rmtree(target, ignore_errors=True)
    staged.rename(target)
    fsync_folder(target.parent)


def module_warnings(name: str, folder: Path, *, profile: str) -> list[str]:
    """Why the module ``name`` saved in ``folder`` may not be what the current code trains, as one warning
    naming the regenerating command (empty when its ``key.json`` matches the current code and packages)."""
    key_file = Path(folder) / KEY_FILE
    if not key_file.is_file():
        reasons = ["it records no cache key (exported before keys were recorded)"]
    else:
        try:
            reasons = staleness(json.loads(key_file.read_text()))
        except (OSError, json.JSONDecodeError, AttributeError) as error:
            reasons = [f"its {KEY_FILE} is unreadable ({error})"]
    if not reasons:
        return []
    return [f"EMBSR module {name} ({paths.display_path(Path(folder))}) may not be what the current code "
            f"trains: {'; '.join(reasons)}; regenerate it with `{regenerate_command(profile)}`"]


def load_trained_chain(scale: int, *, profile: str = "default", self_ensemble: bool = True,
                       device: str | torch.device = "cpu") -> tuple[Chain, dict[str, Any]]:
    """The EMBSR chain at ``scale`` trained by ``04_div2k_sr`` under ``profile``, and its record.

    Looks in the cache manifest, then in the committed export; raises ``FileNotFoundError`` telling the
    user to run the notebook when neither holds a complete chain. The record is the manifest's, plus
    ``"source"`` (the manifest read, repository-relative or ``cache:``) and ``"warnings"`` (one per module
    whose key is stale or absent, see :func:`module_warnings`; each also issued as a :class:`StaleChainWarning`).
    Weights are read with ``weights_only=True`` (a refused file raises
    :class:`~graspsr_lib.common.checkpoints.CheckpointError` naming it).
    """
    if scale not in CHAIN_SCALES:
        raise ValueError(f"--scale must be one of {list(CHAIN_SCALES)}, got {scale!r}")
    looked = []
    cache_modules = paths.cache_dir() / DEFAULT_CACHE_FOLDER
    sources = ((chains_manifest_path(profile), lambda fp: module_folder(cache_modules, fp)),
               (export_dir(profile) / MANIFEST_NAME, lambda fp: export_dir(profile) / fp))
    for manifest, folder_of in sources:
        looked.append(paths.display_path(manifest))
        if not manifest.is_file():
            continue
        record = json.loads(manifest.read_text())
        entry = record.get("chains", {}).get(str(scale))
        if entry is None:
            continue
        folders = [folder_of(m["fingerprint"]) for m in entry["modules"]]
        if not all((f / MODULE_FILE).is_file() for f in folders):
            looked[-1] += " (modules missing)"
            continue
        modules = tuple((m["name"], load_module(f, device=device)) for m, f in zip(entry["modules"], folders))
        wrong = [m["name"] for m, (_, module) in zip(entry["modules"], modules) if module.fingerprint != m["fingerprint"]]
        if wrong:
            looked[-1] += f" (modules {wrong} hold other fingerprints)"
            continue
        found = [text for m, f in zip(entry["modules"], folders) for text in module_warnings(m["name"], f, profile=profile)]
        for text in found:
            warnings.warn(text, StaleChainWarning, stacklevel=2)
        return Chain(entry["name"], modules, self_ensemble), {**record, "source": paths.display_path(manifest),
                                                               "warnings": found}
    raise FileNotFoundError(
        f"no trained EMBSR x{scale} chain for profile {profile!r} (looked in {', '.join(looked)}): "
        f"run `{regenerate_command(profile)}` first"
    )


PROGRESS_DELAY_S = 1.0
"""Seconds before the progress bar appears (a small image finishes without one)."""
PROGRESS_INTERVAL_S = 2.0
"""Most seconds between two progress updates on stderr."""


def check_tile_options(tile: int | None, overlap: int | None) -> None:
    """Refuse a ``--tile`` below 1 or an ``--overlap`` below 0 (``None``: the chain's own value), and a tile
    not larger than twice the overlap when both are known. Messages name the option and the accepted values."""
    for option, value, least in (("--tile", tile, 1), ("--overlap", overlap, 0)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{option} {value!r}: expected a whole number of LR pixels >= {least}"
                             + (" and larger than 2 x --overlap" if option == "--tile" else "")
                             + f"; omit {option} to use the chain's own value")
    if tile is not None and overlap is not None and tile <= 2 * overlap:
        raise ValueError(f"--tile {tile} must be larger than 2 x --overlap = {2 * overlap} LR pixels, so that "
                         "each tile keeps a core; raise --tile or lower --overlap")


def chain_passes(chain: Chain, image_shape: tuple[int, int], *, tile: int, overlap: int) -> int:
    """Network forward passes :func:`run_chain` makes on an image of ``image_shape = (h, w)`` LR pixels: per
    module, its tiles (:func:`graspsr_lib.sr.tiling.tile_spans` of its input size) times 8 with the
    self-ensemble (:data:`graspsr_lib.sr.ensemble.DIHEDRAL_GROUP`), else 1."""
    height, width = int(image_shape[0]), int(image_shape[1])
    per_tile = len(DIHEDRAL_GROUP) if chain.self_ensemble else 1
    total = 0
    for _, module in chain.modules:
        tiles = len(tile_spans(height, tile=tile, overlap=overlap)) * len(tile_spans(width, tile=tile, overlap=overlap))
        total += tiles * per_tile
        height, width = height * module.config.scale, width * module.config.scale
    return total


@contextmanager
def chain_progress(chain: Chain, total: int, *, enabled: bool = True) -> Iterator[None]:
    """Show the forward passes of ``chain``'s networks during the block as a progress bar on stderr (tqdm:
    ``total`` = :func:`chain_passes`; one step per pass, counted by a forward hook on each network)."""
    if not enabled:
        yield
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=f"graspsr upscale: {chain.name}", unit="pass", file=sys.stderr,
               mininterval=PROGRESS_INTERVAL_S, delay=PROGRESS_DELAY_S, dynamic_ncols=True)
    def count(*_: object) -> None:  # a forward hook must return None, or it replaces the output
        bar.update(1)

    models = {id(module.model): module.model for _, module in chain.modules}
    handles = [model.register_forward_hook(count) for model in models.values()]
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()
        bar.close()


def upscale_file(
    input_path: str | Path,
    output_path: str | Path | None = None,
    *,
    scale: int,
    self_ensemble: bool = True,
    tile: int | None = None,
    overlap: int | None = None,
    profile: str = "default",
    progress: bool = False,
    backend: str = "torch",
) -> Path:
    """Upscale the image file ``input_path`` by ``scale`` (2, 4 or 8) with the trained EMBSR chain.

    Writes an 8-bit RGB PNG of ``scale`` times the input size to ``output_path`` (default:
    ``<input stem>_embsr_x<scale>.png`` beside the input, written atomically) and returns its path. The
    PNG's text chunk :data:`PROVENANCE_PNG_KEY` records the scale, tiling, the chain read and its staleness
    warnings (JSON).
    ``tile`` (>= 1) and ``overlap`` (>= 0), in LR pixels, default (``None``) to those the chain was
    evaluated with. ``progress``: a progress bar of the network passes on stderr (:func:`chain_progress`).

    Raises:
        ValueError: bad options (:func:`check_tile_options`), an output name that is not ``.png`` or is
            the input, an unreadable, truncated or unsupported input image (the file named).
        FileNotFoundError: no input file, or no trained chain (the command that trains one named).
    """
    check_tile_options(tile, overlap)
    source = Path(input_path)
    target = Path(output_path) if output_path is not None else source.with_name(f"{source.stem}_embsr_x{scale}.png")
    if target.resolve() == source.resolve():
        raise ValueError(f"output {target} would overwrite the input image")
    if target.suffix.lower() != ".png":
        raise ValueError(f"output {target}: expected a .png file name (the output is written losslessly)")
    image = read_image(source)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    chain, record = load_trained_chain(scale, profile=profile, self_ensemble=self_ensemble, device=device)
    tile = tile if tile is not None else int(record.get("tile", DEFAULT_TILE))
    overlap = overlap if overlap is not None else int(record.get("overlap", DEFAULT_OVERLAP))
    check_tile_options(tile, overlap)
    if backend != "torch":
        from graspsr_lib.sr.export import upscale_chain

        chain, choice = upscale_chain(chain, backend, tile=tile)
        if choice.backend != "torch":
            device = "cpu"
    else:
        from graspsr_lib.common.onnx_runtime import BackendChoice

        choice = BackendChoice("torch", "torch", "torch as requested")
    with chain_progress(chain, chain_passes(chain, image.shape[:2], tile=tile, overlap=overlap), enabled=progress):
        out = run_chain(chain, image, tile=tile, overlap=overlap, device=device)
    png = Image.fromarray(np.ascontiguousarray(out), mode="RGB")
    metadata = PngInfo()
    metadata.add_text(PROVENANCE_PNG_KEY, json.dumps({
        "scale": scale, "self_ensemble": self_ensemble, "tile": tile, "overlap": overlap,
        "chain": record.get("source"), "warnings": record.get("warnings", []),
        "backend": choice.as_record()}, sort_keys=True))
    atomic_write_with(target, lambda handle: png.save(handle, format="PNG", pnginfo=metadata))
    return target


def run_upscale(args: argparse.Namespace) -> int:
    """Run the ``upscale`` subcommand (arguments of :func:`graspsr_lib.runner.commands.add_upscale_command`);
    print the output path. Returns 0, or 2 with a one-line error on stderr (no traceback) for a user
    error: bad ``--tile`` / ``--overlap``, a missing, truncated or unsupported image, no trained chain, an
    output that cannot be written, a bad ``GRASPSR_CACHE_DIR``. Progress goes to stderr."""
    try:
        check_tile_options(args.tile, args.overlap)
        written = upscale_file(args.image, args.out, scale=args.scale, self_ensemble=not args.no_self_ensemble,
                               tile=args.tile, overlap=args.overlap, profile=args.profile, progress=True,
                               backend=getattr(args, "backend", "torch"))
    except (OSError, ValueError, TypeError) as error:
        print(f"graspsr upscale: error: {error}", file=sys.stderr)
        return 2
    print(written)
    return 0
