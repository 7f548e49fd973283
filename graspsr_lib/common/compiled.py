"""numba for the project's compiled kernels (:mod:`graspsr_lib.grasp.overlap_kernel`,
:mod:`graspsr_lib.sr.resize_kernel`): its import, with the pins named when it is missing, and the compile
options the kernels share.

``from graspsr_lib.common.compiled import EXACT, EXACT_PARALLEL, numba``.
"""
from __future__ import annotations

try:
    import numba
except ImportError as error:  # pragma: no cover - exercised only without numba installed
    raise ImportError(
        "graspsr_lib's compiled kernels (grasp.overlap_kernel, sr.resize_kernel) need numba (pinned in "
        "environment.txt: numba==0.68.1 with llvmlite==0.50.0); install it with "
        "`pip install numba==0.68.1 llvmlite==0.50.0`"
    ) from error

__all__ = ["EXACT", "EXACT_PARALLEL", "numba"]

EXACT = {"cache": True, "nogil": True, "error_model": "numpy"}
"""``numba.njit`` options of a kernel that must give numpy's bits: compiled once and cached beside its
module; ``error_model="numpy"`` (``x / 0`` is ``inf`` or ``nan`` as in numpy, not an exception); no
``fastmath``, so every operation rounds as numpy's does and no product and sum are fused or reordered."""

EXACT_PARALLEL = {**EXACT, "parallel": True}
""":data:`EXACT` with the kernel's ``numba.prange`` loops spread over numba's threads
(``numba.get_num_threads()``, by default one per CPU; ``numba.set_num_threads`` or ``NUMBA_NUM_THREADS``
change it). Each iteration is computed by the same scalar code whichever thread takes it, so the values do
not depend on the thread count."""
