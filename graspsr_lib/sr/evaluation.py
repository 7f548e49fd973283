"""Chapter III evaluation: how an SR output is scored, the evaluation pairs, the methods, and scoring.

* Outputs are 8-bit; PSNR/SSIM by a :class:`Protocol`: the DIV2K convention of the EDSR family (RGB,
  shave = scale + 6) or the benchmark convention (Y, shave = scale).
* Pairs: :func:`bicubic_eval_pairs` (Table 3.1, track 1), :func:`benchmark_eval_pairs` (Set5); those of
  Table 3.2 and tracks 2/3 are in :mod:`graspsr_lib.sr.track_evaluation`.
* :func:`evaluate`: one row per (method, image); tracks 2 and 3 are scored after registering each
  output to HR by a translation (their inputs are not aligned with HR), the unregistered PSNR beside.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from graspsr_lib.sr.datasets import benchmark_pairs, div2k_pairs, read_image
from graspsr_lib.sr.embsr import Chain, bicubic_upscale, run_chain, run_module
from graspsr_lib.sr.experiments import SRData, SRModels, SRSettings
from graspsr_lib.sr.figures import centre_crop_box
from graspsr_lib.sr.metrics import Channel, psnr, quantize_8bit, rgb_to_y, ssim
from graspsr_lib.sr.networks import count_parameters
from graspsr_lib.sr.protocol import Rounding, bicubic_baseline, bicubic_downscale, modcrop
from graspsr_lib.sr.registration import register
from graspsr_lib.sr.training import TrainedModule

DIV2K_SHAVE_EXTRA = 6
"""The EDSR family's DIV2K convention: shave = scale + 6 border pixels."""

PUBLISHED_SET5_BICUBIC = {2: (33.66, 0.9299), 3: (30.39, 0.8682), 4: (28.42, 0.8104)}
"""Published Set5 bicubic PSNR (dB) and SSIM, Y channel, shave = scale (docs/protocols.md)."""

DIV2K_LR_DEGRADATION: dict[int, str] = {2: "bicubic_x2", 4: "bicubic_x4", 8: "x8"}
"""DIV2K / NTIRE 2018 LR folders of the bicubic inputs at each scale (``x8``: NTIRE 2018 track 1)."""

@dataclass(frozen=True)
class Protocol:
    """How an SR output is scored: ``channel`` (``rgb`` or ``y``), shave ``scale + shave_extra``.

    With ``channel="y"`` the Y of each 8-bit RGB image is rounded to 8 bit first when ``round_y``
    (MATLAB's ``rgb2ycbcr`` on uint8 images, as the benchmark numbers were made).
    """

    name: str
    channel: Channel
    shave_extra: int
    round_y: bool = True

    def shave(self, scale: int) -> int:
        return scale + self.shave_extra

    def as_dict(self) -> dict[str, Any]:
        return {"convention": self.name, "channel": self.channel, "shave": f"scale + {self.shave_extra}",
                "y_rounded_to_8bit": self.round_y if self.channel == "y" else None,
                "outputs": "clipped and rounded to 8 bit before the metric"}


DIV2K_CONVENTION = Protocol("DIV2K (EDSR family): RGB, shave = scale + 6", "rgb", DIV2K_SHAVE_EXTRA)
BENCHMARK_CONVENTION = Protocol("benchmark: Y (BT.601), shave = scale", "y", 0)


def score(sr: np.ndarray, hr: np.ndarray, *, scale: int, protocol: Protocol) -> tuple[float, float]:
    """``(psnr_db, ssim)`` of uint8 ``sr`` against uint8 ``hr`` (same ``(H, W, 3)``) by ``protocol``."""
    if sr.shape != hr.shape:
        raise ValueError(f"score: SR output {sr.shape} and HR {hr.shape} differ in shape")
    a, b = sr, hr
    if protocol.channel == "y":
        a, b = rgb_to_y(sr), rgb_to_y(hr)
        if protocol.round_y:
            a, b = quantize_8bit(a), quantize_8bit(b)
    shave = protocol.shave(scale)
    return (psnr(a, b, channel=protocol.channel, shave=shave), ssim(a, b, channel=protocol.channel, shave=shave))


@dataclass(frozen=True)
class EvalPair:
    """One evaluation image: HR (cropped to a multiple of the scale) and its LR input, with their origins."""

    name: str
    hr: np.ndarray
    lr: np.ndarray
    scale: int
    hr_source: str
    lr_source: str


def check_pair(hr: np.ndarray, lr: np.ndarray, scale: int, *, hr_name: str, lr_name: str) -> np.ndarray:
    """``modcrop(hr, scale)`` after checking that ``lr`` is exactly ``1 / scale`` of it.

    The stated rule for sizes not divisible by the scale: HR is cropped to the largest multiple of
    ``scale``, keeping the top-left corner (as the benchmarks do). A mismatch names both files.
    """
    cropped = modcrop(hr, scale)
    expected = (cropped.shape[0] // scale, cropped.shape[1] // scale)
    if lr.shape[:2] != expected:
        raise ValueError(
            f"HR image {hr_name} ({hr.shape[1]}x{hr.shape[0]} px, cropped to {cropped.shape[1]}x{cropped.shape[0]}) "
            f"and LR image {lr_name} ({lr.shape[1]}x{lr.shape[0]} px) do not match at x{scale}: expected an LR "
            f"image of {expected[1]}x{expected[0]} px"
        )
    return cropped


def bicubic_eval_pairs(
    data: SRData, scale: int, *, rounding: Rounding = "per_pass", degradation: str | None = None
) -> list[EvalPair]:
    """Evaluation pairs at ``scale``: the DIV2K LR files of ``degradation`` (e.g. ``"bicubic_x4"``,
    ``"x8"``) when present, else MATLAB-bicubic downscales of the HR images."""
    files = _div2k_lr_files(data, degradation) if degradation else None
    pairs = []
    for name, hr in data.evaluation.images.items():
        hr_name = str(data.eval_files[name])
        if files is not None:
            lr = read_image(files[name])
            cropped = check_pair(hr, lr, scale, hr_name=hr_name, lr_name=str(files[name]))
            pairs.append(EvalPair(name, cropped, lr, scale, hr_name, str(files[name])))
        else:
            lr = bicubic_downscale(hr, scale, rounding=rounding)
            pairs.append(EvalPair(name, modcrop(hr, scale), lr, scale, hr_name,
                                  f"MATLAB bicubic x1/{scale} ({rounding} rounding)"))
    return pairs


def benchmark_eval_pairs(set_root: Path, scale: int, *, limit: int = 0, crop_px: int = 0) -> list[EvalPair]:
    """The provided HR/LR pairs of a benchmark set (``Set5/HR``, ``Set5/LR_bicubic/X<s>``), sizes checked.

    ``limit > 0`` keeps the first ``limit`` images; ``crop_px > 0`` keeps a centred crop (dry runs).
    """
    pairs = []
    for pair in benchmark_pairs(set_root, scale)[: limit or None]:
        hr, lr = read_image(pair.hr_path), read_image(pair.lr_paths[0])
        hr = check_pair(hr, lr, scale, hr_name=str(pair.hr_path), lr_name=str(pair.lr_paths[0]))
        if crop_px:
            top, left, side = centre_crop_box(hr.shape, crop_px, scale)
            hr, lr = hr[top:top + side, left:left + side], lr[top // scale:(top + side) // scale,
                                                             left // scale:(left + side) // scale]
        pairs.append(EvalPair(pair.name, hr, lr, scale, str(pair.hr_path), str(pair.lr_paths[0])))
    return pairs


@dataclass(frozen=True)
class SRMethod:
    """A way from an 8-bit LR image to an 8-bit SR image, with the modules it runs."""

    name: str
    scale: int
    upscale: Callable[[np.ndarray], np.ndarray]
    modules: tuple[TrainedModule, ...] = ()
    self_ensemble: bool = False

    @property
    def parameters(self) -> int:
        return sum(count_parameters(m.model) for m in self.modules)


def bicubic_method(scale: int) -> SRMethod:
    return SRMethod("Bicubic", scale, lambda lr: bicubic_upscale(lr, scale))


def module_method(name: str, module: TrainedModule, settings: SRSettings, *, self_ensemble: bool = False,
                  pre_upsample: int = 0, device: str = "cpu") -> SRMethod:
    """One trained network; ``pre_upsample = s`` first upscales by MATLAB bicubic (SRCNN, VDSR)."""
    scale = pre_upsample or module.config.scale

    def upscale(lr: np.ndarray) -> np.ndarray:
        image = bicubic_upscale(lr, pre_upsample) if pre_upsample else lr
        return run_module(module, image, self_ensemble=self_ensemble, tile=settings.tile,
                          overlap=settings.overlap, device=device)

    return SRMethod(name, scale, upscale, (module,), self_ensemble)


def chain_method(name: str, chain: Chain, settings: SRSettings, *, device: str = "cpu") -> SRMethod:
    def upscale(lr: np.ndarray) -> np.ndarray:
        return run_chain(chain, lr, tile=settings.tile, overlap=settings.overlap, device=device)

    return SRMethod(name, chain.scale, upscale, tuple(m for _, m in chain.modules), chain.self_ensemble)


def evaluate(
    methods: Sequence[SRMethod],
    pairs: Sequence[EvalPair],
    protocol: Protocol,
    *,
    register_to_hr: bool = False,
    max_shift_px: float = 32.0,
    outputs: dict[tuple[str, str], np.ndarray] | None = None,
    keep: Sequence[str] = (),
) -> pd.DataFrame:
    """One row per (method, image): ``psnr_db``, ``ssim``, ``runtime_s`` and the protocol.

    ``register_to_hr``: the output is first aligned to HR by a sub-pixel translation
    (:func:`graspsr_lib.sr.registration.register`, at most ``max_shift_px`` HR px); ``psnr_db`` and
    ``ssim`` are then those of the aligned output and ``psnr_unregistered_db`` that of the raw one.
    ``outputs``: filled with the scored output (the aligned one with ``register_to_hr``) of every method
    on the images named in ``keep``, keyed ``(method, image)`` (for figures).
    """
    rows = []
    for method in methods:
        for pair in pairs:
            if pair.scale != method.scale:
                raise ValueError(f"{method.name} is x{method.scale} but pair {pair.name} is x{pair.scale}")
            start = time.perf_counter()
            sr = method.upscale(pair.lr)
            runtime = time.perf_counter() - start
            if sr.shape != pair.hr.shape:
                raise ValueError(f"{method.name} made {sr.shape} from {pair.lr_source}, expected {pair.hr.shape}")
            row: dict[str, Any] = {"method": method.name, "scale": method.scale, "image": pair.name}
            if register_to_hr:
                aligned, (dy, dx) = register(sr, pair.hr, max_shift_px=max_shift_px)
                row["psnr_unregistered_db"] = score(sr, pair.hr, scale=pair.scale, protocol=protocol)[0]
                row["shift_y_px"], row["shift_x_px"] = dy, dx
                sr = aligned
            row["psnr_db"], row["ssim"] = score(sr, pair.hr, scale=pair.scale, protocol=protocol)
            if outputs is not None and pair.name in keep:
                outputs[(method.name, pair.name)] = sr
            row.update(runtime_s=runtime, output_mpx=sr.shape[0] * sr.shape[1] / 1e6,
                       self_ensemble=method.self_ensemble, channel=protocol.channel,
                       shave=protocol.shave(pair.scale))
            rows.append(row)
    return pd.DataFrame(rows)


def summarise(per_image: pd.DataFrame, keys: Sequence[str] = ("scale", "method")) -> pd.DataFrame:
    """Mean PSNR, SSIM and runtime per ``keys`` (in first-appearance order) with the image count."""
    values = [c for c in ("psnr_db", "ssim", "psnr_unregistered_db", "runtime_s") if c in per_image.columns]
    grouped = per_image.groupby(list(keys), sort=False)
    table = grouped[values].mean().reset_index()
    table["images"] = pd.array(grouped.size().to_numpy(), dtype="Int64")
    table["ms_per_output_mpx"] = (grouped["runtime_s"].sum() / grouped["output_mpx"].sum() * 1000).to_numpy()
    return table


def not_run_rows(methods: Sequence[str], scales: Sequence[int], reason: str) -> pd.DataFrame:
    """Rows of a table that could not be computed: NaN values and ``note = "not run: <reason>"``."""
    return pd.DataFrame([{"scale": s, "method": m, "psnr_db": math.nan, "ssim": math.nan, "note": f"not run: {reason}"}
                         for s in scales for m in methods])


def table_3_1_methods(models: SRModels, chains: Mapping[int, Chain], settings: SRSettings, scale: int, *,
                      device: str = "cpu") -> list[SRMethod]:
    """Bicubic, SRCNN, VDSR, EDSR, EDSR+ (self-ensemble, when ``settings.self_ensemble``), EDSR-PP (the
    x2 module, single pass) and EMBSR."""
    methods = [bicubic_method(scale)]
    for name, trained in (("SRCNN", models.srcnn), ("VDSR", models.vdsr)):
        if scale in trained:
            methods.append(module_method(name, trained[scale], settings, pre_upsample=scale, device=device))
    methods.append(module_method("EDSR", models.edsr[scale], settings, device=device))
    if settings.self_ensemble:
        methods.append(module_method("EDSR+", models.edsr[scale], settings, self_ensemble=True, device=device))
    if scale == 2:
        methods.append(module_method("EDSR-PP", models.track1["sr2to1"], settings, device=device))
    methods.append(chain_method("EMBSR", chains[scale], settings, device=device))
    return methods


def benchmark_results(
    set_root: Path | None,
    methods_at: Callable[[int], Sequence[SRMethod]],
    scales: Sequence[int],
    method_names: Sequence[str],
    *,
    limit: int = 0,
    crop_px: int = 0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(means, per_image)`` of ``methods_at(scale)`` on a benchmark set in the benchmark convention.

    When ``set_root`` is None or has no ``HR`` folder, ``means`` holds one "not run" row per
    ``method_names`` x ``scales`` and ``per_image`` is empty. Scales whose ``LR_bicubic/X<s>`` folder
    is missing get "not run" rows too.
    """
    if set_root is None or not (Path(set_root) / "HR").is_dir():
        where = "absent" if set_root is None else f"{set_root} has no HR folder"
        return not_run_rows(method_names, scales, f"benchmark set {where}"), pd.DataFrame()
    frames, missing = [], []
    for scale in scales:
        if not (Path(set_root) / "LR_bicubic" / f"X{scale}").is_dir():
            missing.append(scale)
            continue
        pairs = benchmark_eval_pairs(Path(set_root), scale, limit=limit, crop_px=crop_px)
        frames.append(evaluate(methods_at(scale), pairs, BENCHMARK_CONVENTION))
    per_image = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    means = summarise(per_image) if frames else pd.DataFrame()
    if missing:
        means = pd.concat([means, not_run_rows(method_names, missing, f"no LR_bicubic/X<s> in {set_root}")],
                          ignore_index=True)
    return means, per_image


def bicubic_classic_rows(pairs: Sequence[EvalPair]) -> pd.DataFrame:
    """Set5 bicubic by the classic route (Y, float resize, shave = scale) beside the published values."""
    rows = []
    for pair in pairs:
        result = bicubic_baseline(pair.hr, pair.scale, channel="y", shave=pair.scale)
        rows.append({"scale": pair.scale, "image": pair.name, "psnr_db": result.psnr_db, "ssim": result.ssim})
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    table = frame.groupby("scale", sort=False)[["psnr_db", "ssim"]].mean().reset_index()
    table["published_psnr_db"] = [PUBLISHED_SET5_BICUBIC.get(s, (math.nan,))[0] for s in table["scale"]]
    table["published_ssim"] = [PUBLISHED_SET5_BICUBIC.get(s, (math.nan, math.nan))[1] for s in table["scale"]]
    table.insert(1, "method", "Bicubic (classic route: Y resized in float)")
    return table


def _div2k_lr_files(data: SRData, degradation: str) -> dict[str, Path] | None:
    """LR files of ``degradation`` for the DIV2K evaluation images, or None when that folder is absent."""
    if data.div2k_root is None or data.cropped:
        return None
    try:
        pairs = div2k_pairs(data.div2k_root, "valid", degradation, [int(n) for n in data.evaluation.names])  # type: ignore[arg-type]
    except FileNotFoundError:
        return None
    return {p.name: p.lr_paths[0] for p in pairs}
