"""The ways back from a low-resolution camera to the detector's 360x360 input, and what each costs.

A :class:`FrontEnd` maps a uint8 low-resolution image ``(360 / s, 360 / s, 3)`` to uint8 ``(360, 360, 3)``:
MATLAB bicubic (the reference every row is judged against), or a trained SR network or chain of Chapter III
(EDSR, EDSR-PP, EMBSR with or without the 8-variant self-ensemble), either as 04 trained it on the photographs
or trained on rendered Cornell-format scenes (:mod:`.rendered_sr`). Its cost is measured here
(:func:`cost_ms_per_frame`: median wall time per frame on this CPU).
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from graspsr_lib.sr.embsr import Chain
from graspsr_lib.sr.evaluation import SRMethod, bicubic_method, chain_method, module_method
from graspsr_lib.sr.experiments import SRSettings
from graspsr_lib.sr.training import TrainedModule
from graspsr_lib.sr.verdicts import convergence_problem

BICUBIC = "Bicubic"
"""The name of the reference front end."""
PHOTOGRAPHS, RENDERED, NONE = "photographs (04)", "rendered scenes", "-"
"""Where a front end's networks were trained (``NONE``: no network)."""


@dataclass(frozen=True)
class FrontEnd:
    """An SR ``method`` of Chapter III's evaluation (:class:`graspsr_lib.sr.evaluation.SRMethod`: its name, e.g.
    ``EMBSR+``, scale, uint8 ``(h, w, 3)`` -> uint8 ``(s h, s w, 3)`` upscale function, the modules it runs and
    whether it self-ensembles) and where its networks were ``trained_on`` (:data:`PHOTOGRAPHS`,
    :data:`RENDERED` or :data:`NONE`)."""

    method: SRMethod
    trained_on: str

    @property
    def name(self) -> str:
        return self.method.name

    @property
    def scale(self) -> int:
        return self.method.scale

    @property
    def upscale(self) -> Callable[[np.ndarray], np.ndarray]:
        return self.method.upscale

    @property
    def modules(self) -> tuple[TrainedModule, ...]:
        return self.method.modules

    @property
    def self_ensemble(self) -> bool:
        return self.method.self_ensemble

    @property
    def label(self) -> str:
        """``name`` with where it was trained, e.g. ``EDSR (rendered scenes)``; ``Bicubic`` alone."""
        return self.name if self.trained_on == NONE else f"{self.name} ({self.trained_on})"

    def restore(self, lr: np.ndarray) -> np.ndarray:
        """The front end on one uint8 image; ``ValueError`` naming it when the output is not ``s`` times larger."""
        out = self.upscale(lr)
        expected = (lr.shape[0] * self.scale, lr.shape[1] * self.scale, 3)
        if out.shape != expected or out.dtype != np.uint8:
            raise ValueError(f"{self.label} made {out.shape} {out.dtype} from {lr.shape}; expected uint8 {expected}")
        return out

    def convergence_problems(self) -> list[str]:
        """Why a verdict on this front end is not testable (modules whose validation PSNR had not converged)."""
        return list(dict.fromkeys(p for m in self.modules if (p := convergence_problem(m))))


def bicubic_front_end(scale: int) -> FrontEnd:
    """MATLAB bicubic x ``scale``, rounded to 8 bit (:func:`graspsr_lib.sr.evaluation.bicubic_method`)."""
    return FrontEnd(bicubic_method(scale), NONE)


def sr_front_ends(modules: Mapping[str, TrainedModule], trained_on: str, scale: int, settings: SRSettings
                  ) -> list[FrontEnd]:
    """The SR rows at ``scale`` (2 or 4) from ``modules`` = ``{"edsr_x2", "edsr_x4", "sr2to1", "sr4to2"}``:
    EDSR and EDSR+ (self-ensembled); EDSR-PP (the x2 module, one pass; at x4 the chain of two EDSR-PP modules
    is EMBSR); EMBSR without and with the self-ensemble (EMBSR+). At x2 EMBSR is the EDSR-PP module itself and
    shares its ``upscale`` function (:func:`graspsr_lib.sr_grasp.resolution.evaluate_dataset` scores it once).
    Each is Chapter III's own method (:func:`graspsr_lib.sr.evaluation.module_method` / ``chain_method``, tiled
    as ``settings`` says, on the CPU). ``KeyError`` naming a missing module."""
    missing = [n for n in (f"edsr_x{scale}", "sr2to1", "sr4to2") if n not in modules]
    if missing:
        raise KeyError(f"front ends at x{scale} ({trained_on}): missing modules {missing}; have {sorted(modules)}")
    edsr = modules[f"edsr_x{scale}"]
    ends = [FrontEnd(module_method("EDSR", edsr, settings), trained_on),
            FrontEnd(module_method("EDSR+", edsr, settings, self_ensemble=True), trained_on)]
    if scale == 2:  # EMBSR x2 is one EDSR-PP module: the same front end (one function, scored once)
        edsr_pp = module_method("EDSR-PP", modules["sr2to1"], settings)
        ensembled = Chain("EMBSR x2", (("sr2to1", modules["sr2to1"]),), True)
        return ends + [FrontEnd(edsr_pp, trained_on), FrontEnd(dataclasses.replace(edsr_pp, name="EMBSR"), trained_on),
                       FrontEnd(chain_method("EMBSR+", ensembled, settings), trained_on)]
    steps = (("sr4to2", modules["sr4to2"]), ("sr2to1", modules["sr2to1"]))
    return ends + [FrontEnd(chain_method(name, Chain(f"EMBSR x{scale}", steps, ensemble), settings), trained_on)
                   for name, ensemble in (("EMBSR", False), ("EMBSR+", True))]


def front_end_named(ends: Sequence[FrontEnd], label: str) -> FrontEnd:
    """The front end of ``ends`` whose :attr:`FrontEnd.label` is ``label`` (e.g. ``EMBSR (rendered scenes)``);
    ``ValueError`` listing the labels when none is."""
    for end in ends:
        if end.label == label:
            return end
    raise ValueError(f"front end {label!r}: expected one of {[e.label for e in ends]}")


def cost_ms_per_frame(front_end: FrontEnd, lr_side_px: int, *, repeats: int = 3, seed: int = 0) -> float:
    """Median wall time (ms) of ``front_end`` on one random uint8 ``(lr_side_px, lr_side_px, 3)`` frame over
    ``repeats`` timed runs after one warm-up (this CPU, the torch threads set by the caller)."""
    if repeats < 1:
        raise ValueError(f"cost_ms_per_frame: repeats = {repeats}; expected >= 1")
    frame = np.random.default_rng(seed).integers(0, 256, size=(lr_side_px, lr_side_px, 3), dtype=np.uint8)
    front_end.restore(frame)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        front_end.restore(frame)
        times.append(1000.0 * (time.perf_counter() - start))
    return float(np.median(times))
