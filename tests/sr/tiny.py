"""A tiny EMBSR configuration shared by the SR tests."""
from __future__ import annotations

from graspsr_lib.sr.embsr import EMBSRConfig
from graspsr_lib.sr.training import TrainConfig


def tiny_embsr_config() -> EMBSRConfig:
    """EMBSR modules of one residual block and 4 features, trained for 2 iterations (seconds on a CPU)."""
    common = dict(batch_size=2, patch=4, iterations=2, lr=1e-3, lr_milestones=(), threads=1, checkpoint_every=2)
    return EMBSRConfig(
        sr_module=TrainConfig(network="edsr_pp", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=2, **common),
        denoiser=TrainConfig(network="dnresnet", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=1, **common),
        fine_tune_iterations=1, fine_tune_lr=1e-3, tile=64, overlap=4)
