"""Can a denoiser trained on misaligned pairs beat doing nothing? (issue 14, Table 3.2)

Table 3.2 asks each denoiser to beat the registered degraded input with no restoration. The two networks
trained on misaligned pairs (the thesis's "DnCNN" and "DnResNet" columns) fall below it in notebook 04.
This diagnostic separates under-training from what misaligned targets teach: each network starts as the
identity (``identity_start``: its last conv at zero, so iteration 0 *is* doing nothing) and trains exactly
as notebook 04 trains it (the default profile's sizes, schedule and patches; track-2 "mild" synthetic
inputs of the same seed), but its held-apart validation images (the last ``validation_images`` training-side
images, never an evaluation image) are scored on **registered** pairs, the quantity Table 3.2 measures. If
the curve never rises above its iteration-0 value (the registered input), training on misaligned pairs
moves the network away from doing nothing from the first steps, whatever the schedule: the network learns
the average of the shifted targets (a blur of the shift range), which no longer schedule undoes. The same
run on registered pairs is the control.

Training-side images only: nothing here touches the evaluation images or Set5.

Writes ``results/benchmarks/misaligned_denoisers.json``: per network and training pairs, the validation
curve (iterations, RGB PSNR dB on the registered validation crops), the identity's value, the best point
and its gain over the identity.

Run: ``.venv/bin/python benchmarks/diag_misaligned_denoisers.py [--validate-every 100] [--shift-factor 1]
[--networks dncnn dnresnet] [--name misaligned_denoisers]``
(about 4 trainings x 4-5 min on 2 cores).
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.sr import experiments as ex
from graspsr_lib.sr.embsr import denoiser_pairs
from graspsr_lib.sr.training import train_module

NOTEBOOK_04_DEFAULTS = dict(dn_blocks=4, dn_width=32, dncnn_depth=8, dncnn_width=32, batch_size=8, patch=32,
                            iterations=3000, lr=1e-3, lr_step_fraction=2 / 3, lr_decay=0.1, channels_last=True,
                            validation_images=2, keep_best=False, seed=0)
"""Notebook 04's default-profile settings of the denoisers when the recorded run was made (d564d89: 3000
iterations; notebook 04 now trains its denoisers for ``dn_iterations`` = 6000)."""

GAIN_RESOLVED_DB = 0.05
"""A curve 'beats doing nothing' when its best point exceeds the identity's by more than this
(the noise rule's floor)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--validate-every", type=int, default=100, help="iterations between validation points")
    parser.add_argument("--shift-factor", type=float, default=1.0, help="notebook 04's shift_factor")
    parser.add_argument("--networks", nargs="+", default=["dncnn", "dnresnet"], choices=["dncnn", "dnresnet"])
    parser.add_argument("--name", default="misaligned_denoisers",
                        help="record name: results/benchmarks/<name>.json (e.g. one per shift_factor)")
    args = parser.parse_args()
    settings = ex.SRSettings(**NOTEBOOK_04_DEFAULTS, bf16=ex.training_bf16("auto"),
                             validate_every=args.validate_every)
    held = settings.validation_images
    data = ex.load_sr_data(None, n_train=0, n_eval=5, seed=settings.seed, n_validation=held, grey_training=True)
    degraded = ex.track_inputs(data, "mild", side="train", seed=settings.seed, shift_factor=args.shift_factor)
    registered = denoiser_pairs(degraded, data.train, registered=True)
    misaligned = denoiser_pairs(degraded, data.train, registered=False)
    # training on the first pairs as given (or registered), validating on the registered last ones
    training_sets = {"misaligned": misaligned[:-held] + registered[-held:], "registered": registered}
    rows = {}
    for network in args.networks:
        base = settings.train_config(network)
        config = dataclasses.replace(base, network_kwargs={**base.network_kwargs, "identity_start": True})
        for kind, pairs in training_sets.items():
            start = time.perf_counter()
            module = train_module(config, pairs, workdir=Path(tempfile.mkdtemp(prefix="graspsr-diag-dn-")),
                                  progress=False)
            curve = module.validation
            identity = curve[0][1]
            best_iteration, best = max(curve[1:], key=lambda point: point[1])
            gain = best - identity
            rows[f"{network} on {kind} pairs"] = {
                "network": network, "training_pairs": kind, "identity_psnr_db": identity,
                "best_iteration": best_iteration, "best_psnr_db": best, "best_gain_db": gain,
                "final_psnr_db": curve[-1][1], "beats_doing_nothing": bool(gain > GAIN_RESOLVED_DB),
                "validation": curve, "training_s": time.perf_counter() - start,
            }
            print(f"{network:>9} on {kind:>10} pairs: identity {identity:.2f} dB, best {best:.2f} at {best_iteration} "
                  f"({gain:+.2f}), final {curve[-1][1]:.2f}", flush=True)
    record = {
        "what": "denoisers of Table 3.2 started as the identity, trained as notebook 04 trains them, validated on "
                "registered held-apart training-side pairs (RGB PSNR of centred crops); iteration 0 = doing nothing",
        "data": data.description, "validation_images": data.train.names[-held:], "track": "mild",
        "inputs": degraded.kind, "shift_factor": args.shift_factor, "settings": settings.as_dict(),
        "validate_every": args.validate_every, "gain_resolved_db": GAIN_RESOLVED_DB, "runs": rows,
        "cpu": cpu_capabilities().as_record(),
    }
    print(f"wrote {write_benchmark(args.name, record)}")


if __name__ == "__main__":
    main()
