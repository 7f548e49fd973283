"""The NCCL path: the 2-process data-parallel trainings of ``tests/common/test_distributed.py`` on CUDA.

Runs a tiny SR module training and a tiny detector training once in one process and once under
``torch.distributed.run --standalone --nproc_per_node 2`` with ``--device cuda`` (backend nccl, one GPU per
rank), and compares the per-step losses (relative tolerance ``--rtol``, default 1e-3: cuDNN's convolution
algorithms are not bit-reproducible, and SR training on CUDA runs with ``warn_only`` determinism). With
fewer than 2 CUDA devices it writes the reason and exits 0 (skipped). Writes
``results/benchmarks/nccl_training_check.json``. Not yet run on a GPU (none was lent to this work).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from graspsr_lib.common.benchmarks import write_benchmark

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _train(args: list[str], nproc: int) -> None:
    launcher = [] if nproc == 1 else ["-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, *launcher, "-m", "graspsr_lib", "train", *args, "--device", "cuda"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    if done.returncode:
        raise RuntimeError(f"{' '.join(args[:1])} on {nproc} process(es) failed:\n{done.stderr[-4000:]}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rtol", type=float, default=1e-3)
    options = parser.parse_args()
    gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if gpus < 2:
        reason = f"skipped: {gpus} CUDA device(s) here; the NCCL check needs 2"
        print(reason)
        write_benchmark("nccl_training_check", {"skipped": reason})
        return 0
    import cv2

    from tests.common.test_distributed import DETECTOR_CONFIG, SR_CONFIG
    from tests.grasp.test_training import write_tiny_cornell

    record: dict[str, object] = {"gpus": gpus, "rtol": options.rtol}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        cornell = write_tiny_cornell(tmp_path / "cornell")
        photos = tmp_path / "photos"
        photos.mkdir()
        for i in range(3):
            image = (np.random.default_rng(i).random((36, 44, 3)) * 255).astype(np.uint8)
            cv2.imwrite(str(photos / f"p{i}.png"), cv2.GaussianBlur(image, (5, 5), 1.5))
        (tmp_path / "det.json").write_text(json.dumps(DETECTOR_CONFIG))
        (tmp_path / "sr.json").write_text(json.dumps(SR_CONFIG))
        ok = True
        for target, data, result, key in (
                ("sr", ["--photos", str(photos)], "result.json", "history"),
                ("detector", ["--cornell", str(cornell), "--val-images", "1"], "training.json", "step_losses")):
            losses = []
            for nproc in (1, 2):
                run_dir = tmp_path / f"{target}{nproc}"
                config = tmp_path / ("sr.json" if target == "sr" else "det.json")
                _train([target, "--config", str(config), *data, "--run-dir", str(run_dir)], nproc)
                stored = json.loads((run_dir / result).read_text())
                losses.append(np.asarray(stored[key] if target == "sr" else stored["record"][key]))
            relative = float(np.max(np.abs(losses[0] - losses[1]) / np.abs(losses[0])))
            record[target] = {"max_relative_loss_difference": relative, "steps": len(losses[0])}
            ok &= relative <= options.rtol
    record["passed"] = ok
    print(write_benchmark("nccl_training_check", record))
    print(json.dumps(record, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
