"""Evaluation on the degraded x4 inputs of NTIRE 2018 tracks 2 and 3: Table 3.2 and the EMBSR oracle row.

* Table 3.2 (x4 domain, :data:`DENOISER_PROTOCOL`): :func:`denoiser_eval_pairs` (the degraded input
  registered to its x4 bicubic target, or as given), :func:`table_3_2_methods` (the denoisers, and the
  inputs with no restoration as the reference a restorer has to beat), :func:`evaluate_denoisers`.
* Tracks 2 and 3 (:func:`track_eval_pairs`): the raw input, or the input registered to the x4 bicubic
  of HR first (an oracle that uses the ground truth: :data:`REGISTERED_INPUT_EMBSR`).
"""
from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from graspsr_lib.sr.embsr import (
    DEGRADED_SCALE,
    DegradedSet,
    crop_border,
    register_track_inputs,
    registration_margin,
    x4_target,
)
from graspsr_lib.sr.evaluation import EvalPair, Protocol, SRMethod, check_pair, evaluate, module_method
from graspsr_lib.sr.experiments import DENOISER_METHODS, SRData, SRSettings
from graspsr_lib.sr.protocol import Rounding
from graspsr_lib.sr.tables import REGISTERED_INPUT, UNREGISTERED_INPUT
from graspsr_lib.sr.training import TrainedModule

DENOISER_SHAVE_PX = 6
"""Table 3.2 (x4 domain): border pixels left out after the registration margin is cropped."""


def denoiser_eval_pairs(degraded: DegradedSet, data: SRData, *, registered: bool = True,
                        rounding: Rounding = "per_pass", max_shift_px: float = 8.0) -> list[EvalPair]:
    """Table 3.2's evaluation pairs (x4 domain): each degraded input, registered to its x4 bicubic target
    (``registered``) or as given, and that target, both cropped by the registration margin (the same
    border either way, so that the two variants differ only in the alignment)."""
    pairs = []
    for name, (aligned, shift) in register_track_inputs(degraded, data.evaluation, rounding=rounding,
                                                        max_shift_px=max_shift_px).items():
        margin = registration_margin(shift)
        target = x4_target(degraded, data.evaluation, name, rounding)
        source = str(degraded.files.get(name, f"synthetic {degraded.track} input of {name}"))
        lr = aligned if registered else degraded.inputs[name]
        pairs.append(EvalPair(name, crop_border(target, margin), crop_border(lr, margin), 1,
                              f"x4 bicubic of {data.eval_files[name]}",
                              f"{source}, {'registered' if registered else 'as given'}"))
    return pairs


DENOISER_PROTOCOL = Protocol("x4 domain: RGB, shave 6 after the registration margin", "rgb", DENOISER_SHAVE_PX - 1)
"""Table 3.2: RGB PSNR against the x4 bicubic downscale of HR; shave = 1 + 5 = 6 LR pixels (scale 1)."""


def identity_method(name: str) -> SRMethod:
    """The input scored as is (scale 1): "doing nothing", the reference a restorer has to beat."""
    return SRMethod(name, 1, lambda lr: lr)


def denoiser_methods(denoisers: Mapping[str, TrainedModule], settings: SRSettings, *, device: str = "cpu"
                     ) -> list[SRMethod]:
    """Table 3.2's methods (single pass) and the unrestored registered input as a reference row."""
    return [identity_method(REGISTERED_INPUT)] + [module_method(n, m, settings, device=device)
                                                  for n, m in denoisers.items()]


def unregistered_input_name(method: str) -> str:
    """Table 3.2 row of a denoiser run on the evaluation input as given (not registered)."""
    return f"{method} (unregistered input)"


def table_3_2_methods(denoisers: Mapping[str, TrainedModule], settings: SRSettings, *, device: str = "cpu"
                      ) -> tuple[list[SRMethod], list[SRMethod]]:
    """Table 3.2's methods: ``(on registered inputs, on inputs as given)``.

    On registered inputs: the registered input (no restoration) and the four denoisers. On the inputs as
    given: the unregistered input (no restoration) and the denoisers trained on misaligned pairs (rows
    ``"<name> (unregistered input)"``), i.e. no registration anywhere.
    """
    misaligned = [module_method(unregistered_input_name(n), m, settings, device=device)
                  for n, m in denoisers.items() if not DENOISER_METHODS[n][1]]
    return denoiser_methods(denoisers, settings, device=device), [identity_method(UNREGISTERED_INPUT), *misaligned]


def evaluate_denoisers(denoisers: Mapping[str, TrainedModule], degraded: DegradedSet, data: SRData,
                       settings: SRSettings, *, device: str = "cpu") -> pd.DataFrame:
    """Table 3.2 per image (:func:`table_3_2_methods`), all by :data:`DENOISER_PROTOCOL` against the x4
    bicubic target, on the registered evaluation inputs and on the inputs as given (the same border cropped).

    No bicubic row: the x4 domain has no change of size, so bicubic interpolation would be the identity
    (the input rows); the registration itself resamples the input with a sub-pixel (bicubic) shift.
    """
    on_registered, on_given = table_3_2_methods(denoisers, settings, device=device)
    registered = denoiser_eval_pairs(degraded, data, registered=True, rounding=settings.rounding)
    as_given = denoiser_eval_pairs(degraded, data, registered=False, rounding=settings.rounding)
    return pd.concat([evaluate(on_registered, registered, DENOISER_PROTOCOL),
                      evaluate(on_given, as_given, DENOISER_PROTOCOL)], ignore_index=True)


REGISTERED_INPUT_EMBSR = "EMBSR (registered input, oracle)"
"""Tracks 2/3: EMBSR run on the input registered to the x4 bicubic of HR first (uses the ground truth)."""


def track_eval_pairs(degraded: DegradedSet, data: SRData, *, registered_input: bool = False,
                     rounding: Rounding = "per_pass", max_shift_px: float = 8.0) -> list[EvalPair]:
    """Tracks 2/3 evaluation: each degraded input and its HR image cropped to a multiple of 4.

    ``registered_input``: the input is first registered to the x4 bicubic downscale of HR (an oracle: it
    uses the ground truth, as Table 3.2's evaluation does; its border is padding up to the shift); else
    the raw input, as submitted to the challenge.
    """
    aligned = (register_track_inputs(degraded, data.evaluation, rounding=rounding, max_shift_px=max_shift_px)
               if registered_input else {})
    pairs = []
    for name, lr in degraded.inputs.items():
        hr_name = str(data.eval_files[name])
        lr_name = str(degraded.files.get(name, f"synthetic {degraded.track} input of {name}"))
        hr = check_pair(data.evaluation.images[name], lr, DEGRADED_SCALE, hr_name=hr_name, lr_name=lr_name)
        if registered_input:
            lr, lr_name = aligned[name][0], f"{lr_name}, registered to the x4 bicubic of HR"
        pairs.append(EvalPair(name, hr, lr, DEGRADED_SCALE, hr_name, lr_name))
    return pairs
