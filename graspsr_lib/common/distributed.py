"""Training under ``torchrun``: one data-parallel job over N processes, or independent jobs (folds) per rank.

PyTorch's own stack does the work: ``torchrun`` starts the processes and sets ``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK``, ``MASTER_ADDR``/``MASTER_PORT``; :func:`init_from_env` joins the process group (``gloo`` on
CPU, ``nccl`` on CUDA: the same code with the backend switched) with a timeout, so that a rank waiting
for one that died fails instead of hanging. The training functions (:func:`graspsr_lib.grasp.training.train_detector`,
:func:`graspsr_lib.sr.training.train_module`) ask :func:`context` whether they run in such a job:

* **data parallel** (the default under ``torchrun``): every rank builds the same model from the same seed,
  draws the same seeded global batch and takes its slice (:func:`shard`); DistributedDataParallel
  all-reduces (averages) the gradients; BatchNorm layers become :class:`GlobalBatchNorm2d` (a
  SyncBatchNorm that also runs on CPU/gloo, :func:`wrap_model`), so the statistics are those of the
  global batch; the *global* batch size is the stated parameter; rank 0
  alone writes checkpoints, cache entries and results, and every rank waits (:func:`barrier`) for them;
* **independent** (inside :func:`local_only`, used by the fold scheduler :func:`run_scheduled`): the
  process group is ignored and each rank trains alone, as a one-process run would.

Nothing here imports the model code; ``torch.distributed`` is imported lazily.
"""
from __future__ import annotations

import contextlib
import datetime
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import torch

T = TypeVar("T")
R = TypeVar("R")

#: Seconds a collective waits for the other ranks before the job fails (``GRASPSR_DIST_TIMEOUT_S``).
DEFAULT_TIMEOUT_S = 600.0
TIMEOUT_ENV = "GRASPSR_DIST_TIMEOUT_S"

_LOCAL_ONLY = {"depth": 0}


@dataclass(frozen=True)
class DistContext:
    """Where this process stands: ``rank`` of ``world_size`` (1 when not distributed), the ``backend``
    (``None`` when not distributed) and whether collectives are used (``active``)."""

    rank: int = 0
    world_size: int = 1
    backend: str | None = None

    @property
    def active(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the one process that writes files."""
        return self.rank == 0

    def record(self) -> dict[str, Any]:
        """``{"world_size", "backend"}`` for provenance (backend ``None`` in a one-process run)."""
        return {"world_size": self.world_size, "backend": self.backend}


def backend_for(device: str | torch.device) -> str:
    """``"nccl"`` for a CUDA device, ``"gloo"`` otherwise."""
    return "nccl" if torch.device(device).type == "cuda" else "gloo"


def launched() -> bool:
    """Whether this process was started by ``torchrun`` (or alike) as one of several: env ``WORLD_SIZE`` > 1."""
    try:
        return int(os.environ.get("WORLD_SIZE", "1")) > 1
    except ValueError:
        raise ValueError(f"environment WORLD_SIZE={os.environ['WORLD_SIZE']!r}: expected an integer") from None


def timeout_s() -> float:
    """The collective timeout in seconds (env ``GRASPSR_DIST_TIMEOUT_S``, default :data:`DEFAULT_TIMEOUT_S`)."""
    text = os.environ.get(TIMEOUT_ENV)
    if text is None:
        return DEFAULT_TIMEOUT_S
    value = float(text)
    if not value > 0:
        raise ValueError(f"environment {TIMEOUT_ENV}={text!r}: expected a positive number of seconds")
    return value


def init_from_env(device: str | torch.device = "cpu") -> DistContext:
    """Join the process group of a ``torchrun`` launch (once; later calls return the context).

    Not launched (``WORLD_SIZE`` unset or 1): nothing is initialised and the one-process context is
    returned. On CUDA each rank takes the GPU ``LOCAL_RANK``.
    """
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return context()
    if not launched():
        return DistContext()
    backend = backend_for(device)
    if backend == "nccl":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend=backend, timeout=datetime.timedelta(seconds=timeout_s()))
    return context()


def context() -> DistContext:
    """The current context: the initialised process group's rank, size and backend, or one process
    (also inside :func:`local_only`)."""
    import torch.distributed as dist

    if _LOCAL_ONLY["depth"] or not (dist.is_available() and dist.is_initialized()):
        return DistContext()
    return DistContext(dist.get_rank(), dist.get_world_size(), str(dist.get_backend()))


@contextlib.contextmanager
def local_only() -> Iterator[None]:
    """Within: :func:`context` reports one process, so training runs alone on this rank (fold parallelism)."""
    _LOCAL_ONLY["depth"] += 1
    try:
        yield
    finally:
        _LOCAL_ONLY["depth"] -= 1


def barrier(ctx: DistContext) -> None:
    """Wait for every rank (no-op in one process)."""
    if ctx.active:
        import torch.distributed as dist

        dist.barrier()


def broadcast_object(value: T, ctx: DistContext) -> T:
    """Rank 0's ``value`` on every rank (a small picklable-by-torch object: bools, numbers, strings)."""
    if not ctx.active:
        return value
    import torch.distributed as dist

    holder = [value]
    dist.broadcast_object_list(holder, src=0)
    return holder[0]


def all_reduce_sum(value: float, ctx: DistContext, device: str | torch.device = "cpu") -> float:
    """The sum of ``value`` over the ranks (float64 on ``device``; the value itself in one process)."""
    if not ctx.active:
        return float(value)
    import torch.distributed as dist

    tensor = torch.tensor([float(value)], dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return float(tensor.item())


def per_rank_batch(global_batch: int, ctx: DistContext, *, what: str = "batch_size") -> int:
    """``global_batch / world_size``; ``ValueError`` naming ``what`` when it does not divide."""
    if global_batch % ctx.world_size:
        raise ValueError(f"{what}={global_batch} is the global batch: it must be divisible by the world size "
                         f"{ctx.world_size} (per-rank batch = global / world size)")
    return global_batch // ctx.world_size


def shard(n: int, rank: int, world_size: int) -> slice:
    """Rank ``rank``'s contiguous part of ``n`` items (sizes differ by at most one, lower ranks larger;
    concatenated in rank order they are ``range(n)``): the DistributedSampler-style slice of a global batch."""
    if not 0 <= rank < world_size:
        raise ValueError(f"rank {rank}: expected 0 <= rank < world_size={world_size}")
    base, extra = divmod(int(n), world_size)
    start = rank * base + min(rank, extra)
    return slice(start, start + base + (1 if rank < extra else 0))


class GlobalBatchNorm2d(torch.nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are those of the global batch over every rank.

    Torch's ``SyncBatchNorm`` runs on CUDA only; this one works on any device and backend (gloo, nccl):
    the per-channel sum and count, then the sum of squared deviations from the global mean, are summed
    over the ranks by the autograd-aware ``torch.distributed.nn.functional.all_reduce`` (two passes, as a
    one-process BatchNorm computes the variance). Input ``(N, C, H, W)``, any ``N >= 0`` per rank (a rank
    with an empty slice contributes nothing); the running statistics use the unbiased global variance.
    Outside training, or in one process, it is a plain BatchNorm2d. Same parameters and buffers as
    BatchNorm2d, so state dicts are interchangeable.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        ctx = context()
        if not (self.training and ctx.active):
            return super().forward(x)
        if x.dim() != 4:
            raise ValueError(f"GlobalBatchNorm2d: expected input (N, C, H, W), got {tuple(x.shape)}")
        c = x.shape[1]
        xf = x.float()
        local_count = torch.tensor([float(x.shape[0] * x.shape[2] * x.shape[3])], device=x.device)
        first = _differentiable_sum(torch.cat([xf.sum(dim=(0, 2, 3)), local_count]))
        count = first[c].detach()
        if count < 2:
            raise ValueError(f"GlobalBatchNorm2d: {int(count)} values per channel over all ranks; expected >= 2")
        mean = first[:c] / count
        centred = xf - mean.view(1, c, 1, 1)
        var = _differentiable_sum((centred * centred).sum(dim=(0, 2, 3))) / count
        if self.track_running_stats and self.running_mean is not None:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)
                factor = (1.0 / float(self.num_batches_tracked)) if self.momentum is None else self.momentum
                self.running_mean.mul_(1 - factor).add_(mean.detach() * factor)
                self.running_var.mul_(1 - factor).add_(var.detach() * (count / (count - 1)) * factor)
        out = centred * torch.rsqrt(var + self.eps).view(1, c, 1, 1)
        if self.affine:
            out = out * self.weight.view(1, c, 1, 1) + self.bias.view(1, c, 1, 1)
        return out.to(x.dtype)


def _differentiable_sum(tensor: torch.Tensor) -> torch.Tensor:
    """Sum of ``tensor`` over the ranks, with the gradient flowing back to every rank's part."""
    import warnings

    from torch.distributed.nn.functional import all_reduce

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # its suggested replacement is a private module
        return all_reduce(tensor)


def _swap_batchnorm(model: torch.nn.Module, to_global: bool) -> torch.nn.Module:
    """Replace BatchNorm2d children by :class:`GlobalBatchNorm2d` (or back), in place, same tensors."""
    for name, child in list(model.named_children()):
        source = torch.nn.BatchNorm2d if to_global else GlobalBatchNorm2d
        wrong = isinstance(child, GlobalBatchNorm2d) if to_global else not isinstance(child, GlobalBatchNorm2d)
        if isinstance(child, source) and not wrong:
            target = GlobalBatchNorm2d if to_global else torch.nn.BatchNorm2d
            swapped = target(child.num_features, child.eps, child.momentum, child.affine, child.track_running_stats)
            if child.affine:
                swapped.weight, swapped.bias = child.weight, child.bias
            if child.track_running_stats:
                swapped.running_mean, swapped.running_var = child.running_mean, child.running_var
                swapped.num_batches_tracked = child.num_batches_tracked
            swapped.train(child.training)
            setattr(model, name, swapped)
        else:
            _swap_batchnorm(child, to_global)
    return model


def wrap_model(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """``model`` for training in ``ctx``: unchanged in one process; else BatchNorm2d -> GlobalBatchNorm2d
    (in place, same parameters and buffers) inside DistributedDataParallel (``broadcast_buffers=False``:
    the buffers are equal already, every rank having the same seed and checkpoint, and the global
    statistics keep them equal). Undo with :func:`unwrap`."""
    if not ctx.active:
        return model
    from torch.nn.parallel import DistributedDataParallel

    _swap_batchnorm(model, to_global=True)
    device = next(model.parameters()).device
    ids = [device.index if device.index is not None else torch.cuda.current_device()] if device.type == "cuda" else None
    import warnings

    with warnings.catch_warnings():  # its suggested replacement still syncs at init, the same here
        warnings.simplefilter("ignore", FutureWarning)
        return DistributedDataParallel(model, device_ids=ids, broadcast_buffers=False)


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    """The plain module: out of DistributedDataParallel, GlobalBatchNorm2d back to BatchNorm2d (in place)."""
    inner = model.module if type(model).__name__ == "DistributedDataParallel" else model
    return _swap_batchnorm(inner, to_global=False)


def scheduled(items: Sequence[T], rank: int, world_size: int) -> list[int]:
    """Positions of ``items`` that rank ``rank`` runs: round robin (``rank, rank + W, ...``), so every item
    is run by exactly one rank."""
    if not 0 <= rank < world_size:
        raise ValueError(f"rank {rank}: expected 0 <= rank < world_size={world_size}")
    return list(range(rank, len(items), world_size))


def run_scheduled(items: Sequence[T], job: Callable[[T], R], ctx: DistContext | None = None) -> list[R] | None:
    """Fold-level parallelism: run ``job(item)`` for this rank's items (:func:`scheduled`), each rank alone
    (:func:`local_only`: no collectives inside, each job writes its own cache entry), then gather.

    Returns every item's result in item order on rank 0 (and in one process), ``None`` on other ranks.
    Results travel by ``gather_object`` (pickled between the job's own processes, never read from files):
    keep them small (scores, keys), not models. A job that raises ends this rank with its error; the
    others then fail at the gather (timeout) and ``torchrun`` stops the job.
    """
    ctx = context() if ctx is None else ctx
    if not ctx.active:
        return [job(item) for item in items]
    import torch.distributed as dist

    mine = scheduled(items, ctx.rank, ctx.world_size)
    with local_only():
        results = {i: job(items[i]) for i in mine}
    gathered: list[dict[int, R] | None] = [None] * ctx.world_size if ctx.is_main else None  # type: ignore[assignment]
    dist.gather_object(results, gathered, dst=0)
    if not ctx.is_main:
        return None
    merged: dict[int, R] = {}
    for part in gathered:
        merged.update(part or {})
    missing = sorted(set(range(len(items))) - set(merged))
    if missing:
        raise RuntimeError(f"run_scheduled: no result for items {missing} (expected every item once)")
    return [merged[i] for i in range(len(items))]


def shutdown(ctx: DistContext) -> None:
    """Leave the process group joined by :func:`init_from_env` (no-op in one process)."""
    import torch.distributed as dist

    if ctx.active and dist.is_initialized():
        dist.destroy_process_group()
