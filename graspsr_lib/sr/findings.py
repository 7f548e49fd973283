"""Chapter III findings in words, every number computed from the tables it explains.

* :func:`input_shifts`: the misalignment of the degraded x4 inputs, drawn (synthetic) and estimated by
  the registration, in LR pixels.
* :func:`registration_note`: why registration gains less on our tracks than the thesis's 8.4 dB.
* :func:`misalignment_note`: why EMBSR scored without registration falls below bicubic on tracks 2/3.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.sr.degradations import MAX_SHIFT_HR_PX, SCALE
from graspsr_lib.sr.embsr import DegradedSet, ImageSet, register_track_inputs
from graspsr_lib.sr.protocol import Rounding

NTIRE_SHIFTS_KNOWN = (
    "The thesis says only that the track 2/3 inputs 'are not well aligned' with the x4 bicubic downscale of HR "
    "and that registering them by a translation was critical; it gives no size of the misalignment, and "
    "the challenge's degradation operators were not published (the challenge report describes them as unknown "
    "operators simulating a camera pipeline, learnable from the training pairs)"
)
"""What is known of NTIRE 2018's misalignment (no number: none is stated in our sources)."""


def input_shifts(degraded: DegradedSet, hr_set: ImageSet, *, rounding: Rounding = "per_pass") -> pd.DataFrame:
    """One row per image: ``drawn_dy_lr_px`` / ``drawn_dx_lr_px`` (the synthetic generator's shift, NaN for
    real inputs) and ``estimated_dy_lr_px`` / ``estimated_dx_lr_px`` (the registration's, of the input to
    the x4 bicubic downscale of HR; opposite in sign to the content's shift), in x4 LR pixels."""
    rows = []
    for name, (_, (dy, dx)) in register_track_inputs(degraded, hr_set, rounding=rounding).items():
        params = degraded.params.get(name)
        drawn = (params.shift_y_px / SCALE, params.shift_x_px / SCALE) if params is not None else (math.nan, math.nan)
        rows.append({"image": name, "drawn_dy_lr_px": drawn[0], "drawn_dx_lr_px": drawn[1],
                     "estimated_dy_lr_px": float(dy), "estimated_dx_lr_px": float(dx)})
    return pd.DataFrame(rows)


def registration_note(gains: pd.DataFrame, shifts: pd.DataFrame, *, kind: str, shift_factor: float) -> str:
    """Markdown paragraphs: what registration gains here (``gains``:
    :func:`graspsr_lib.sr.tables.registration_gain_table`) beside the thesis's 8.4 dB, why the gain of
    registered training pairs alone is small, and the misalignment of our inputs (``shifts``:
    :func:`input_shifts`) beside what is known of NTIRE's. ``kind``: ``synthetic`` or ``real`` inputs."""
    if gains.empty:
        return "not run: no registration comparison in Table 3.2"
    lines = ["Registration's gain in Table 3.2 (ours: mean paired difference over our images; the thesis: difference "
             "of its means):"]
    for row in gains.itertuples():
        thesis_part = "" if math.isnan(row.gain_db_thesis) else f"; thesis {row.gain_db_thesis:+.2f} dB"
        se = "n/a" if math.isnan(row.se_db_ours) else f"{row.se_db_ours:.2f}"
        lines.append(f"- registering the {row.registered}: {row.comparison}: {row.gain_db_ours:+.2f} dB "
                     f"(SE {se}, {row.images} images){thesis_part}")
    text = ["\n".join(lines)]
    magnitude = np.hypot(shifts["estimated_dy_lr_px"], shifts["estimated_dx_lr_px"]) if not shifts.empty else None
    if magnitude is not None:
        where = (f"Our synthetic inputs are shifted by each component uniform in +-{MAX_SHIFT_HR_PX * shift_factor:g} "
                 f"HR px (+-{MAX_SHIFT_HR_PX * shift_factor / SCALE:g} x4 LR px; shift_factor = {shift_factor:g})"
                 if kind == "synthetic" else "Our inputs are the real NTIRE 2018 files")
        text.append(f"{where}; the registration estimated shifts of {magnitude.mean():.2f} LR px on average (largest "
                    f"{magnitude.max():.2f}) on the evaluation images.")
    training_only = [r for r in gains.itertuples() if r.registered == "training pairs"]
    if training_only:
        text.append(
            "Scored on registered inputs, the denoisers trained on registered pairs gain only "
            + ", ".join(f"{r.gain_db_ours:+.2f} dB ({r.comparison.split(' - ')[1]})" for r in training_only)
            + " over those trained on misaligned pairs: consistent with a network that, trained on shifts that are random and centred on zero, cannot "
            "learn to undo a shift and keeps the content in place; what costs PSNR is the misalignment of the input "
            "it is given, as the rows that register the evaluation input show. The thesis does not say on which inputs its misaligned "
            "networks were scored, so its gain stands beside both of our comparisons.")
    text.append(NTIRE_SHIFTS_KNOWN + ". A harder synthetic setting: the notebook parameter shift_factor (> 1 widens "
                "the shift range; the registration searches up to 8 LR px).")
    return "\n\n".join(text)


def misalignment_note(means: pd.DataFrame, *, registered_input: str, reference: str = "Bicubic",
                      method: str = "EMBSR") -> str:
    """Markdown paragraph: why ``method`` scored without registration falls below ``reference`` on a
    degraded track while it is above after registration, from ``means`` (``method``, ``psnr_db``,
    ``psnr_unregistered_db``), with ``registered_input`` the row of ``method`` run on the input
    registered to the x4 bicubic of HR first."""
    rows = means.set_index("method")
    needed = [m for m in (method, reference, registered_input) if m not in rows.index]
    if needed:
        return f"not run: {', '.join(needed)} missing"
    a, b, r = rows.loc[method], rows.loc[reference], rows.loc[registered_input]
    cost_a, cost_b = a.psnr_db - a.psnr_unregistered_db, b.psnr_db - b.psnr_unregistered_db
    why = ("a sharp output at the wrong place has larger errors than a blurred one, so the shift costs "
           f"{method} more ({cost_a:.2f} dB) than {reference} ({cost_b:.2f} dB)" if cost_a > cost_b else
           f"here the shift costs {method} {cost_a:.2f} dB and {reference} {cost_b:.2f} dB")
    residual = abs(r.psnr_db - r.psnr_unregistered_db)
    after = (f"once the input is aligned, the two scores agree within {residual:.2f} dB: the unregistered column "
             "measures the misalignment, not the restoration" if residual < 0.1 else
             f"the two scores still differ by {residual:.2f} dB")
    return (
        f"Scored as output, without registering it to HR, {method} is {a.psnr_unregistered_db - b.psnr_unregistered_db:+.2f} dB "
        f"against {reference} ({a.psnr_unregistered_db:.2f} vs {b.psnr_unregistered_db:.2f} dB); after registering each "
        f"output to HR it is {a.psnr_db - b.psnr_db:+.2f} dB ({a.psnr_db:.2f} vs {b.psnr_db:.2f} dB). The raw inputs are "
        f"shifted against HR and every output keeps that shift; {why}. Run on the input registered to the x4 bicubic "
        f"of HR first (an oracle: it uses the ground truth), {method} scores {r.psnr_unregistered_db:.2f} dB unregistered "
        f"and {r.psnr_db:.2f} dB registered: {after}.")
