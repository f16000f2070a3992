"""The CPU thread policy of every ``vnla`` command: one number for torch and the BLAS/OpenMP pools.

Why one thread by default: the toolkit's CPU work is small batches (a 256-d model at batch 32-100,
numpy on a few hundred rows). On a shared 2-core machine two intra-op threads wait on each other as
soon as anything else holds a core (measured: the same 10 training iterations took 24 s with one
thread and 196-346 s with two, same results), while on a quiet machine the gain is at most
1.4-1.8x and only for the full-size model. So every command runs one thread per process unless told
otherwise; parallel work is done with processes (``gen-tasks --workers``, side-by-side trainings).

Resolution, first match wins: the command's ``--threads``; ``$VNLA_THREADS``; ``$OMP_NUM_THREADS``;
1. The number is applied to torch's intra-op pool, to torch's inter-op pool (while torch has not
started it; the toolkit never uses it), to every BLAS/OpenMP pool already loaded
(through threadpoolctl), and to the environment variables that libraries loaded later and child
processes read (``VNLA_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``, ...), so a child
process that applies the policy again (:func:`apply_inherited_policy`) gets the same number.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

from vnla_tools.errors import DataError

DEFAULT_THREADS = 1
ENV_OVERRIDE = "VNLA_THREADS"
POOL_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


def resolve_threads(requested: int | None, environ: Mapping[str, str] = os.environ) -> int:
    """The thread count for a command: ``requested``, else ``$VNLA_THREADS``, else ``$OMP_NUM_THREADS``, else 1."""
    if requested is not None:
        return _positive(requested, "--threads")
    for var in (ENV_OVERRIDE, "OMP_NUM_THREADS"):
        value = environ.get(var, "").strip()
        if value:
            try:
                return _positive(int(value), f"${var}")
            except ValueError:
                raise DataError(f"${var} must be a positive integer, got {value!r}", field=var) from None
    return DEFAULT_THREADS


def _positive(value: int, what: str) -> int:
    if value < 1:
        raise DataError(f"{what} must be at least 1, got {value}", field=what)
    return value


def apply_thread_policy(threads: int) -> None:
    """Limit torch, the loaded BLAS/OpenMP pools, later-loaded libraries and child processes to ``threads``."""
    threads = _positive(threads, "threads")
    for var in (ENV_OVERRIDE, *POOL_ENV_VARS):
        os.environ[var] = str(threads)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=threads)
    if "torch" in sys.modules:
        limit_torch(threads)


def apply_inherited_policy() -> None:
    """In a worker process: apply the policy its parent set (torch included)."""
    threads = resolve_threads(None)
    apply_thread_policy(threads)
    limit_torch(threads)


def limit_torch(threads: int) -> None:
    """Set torch's intra-op pool to ``threads`` and, while torch has not started it, its inter-op pool."""
    import torch

    torch.set_num_threads(threads)
    if torch.get_num_interop_threads() != threads:
        try:
            torch.set_num_interop_threads(threads)
        except RuntimeError:  # the inter-op pool already started; the toolkit never uses it
            pass


def current_threads() -> dict[str, int]:
    """The largest thread count of each kind of pool now loaded (``torch``, ``torch_interop``, ``blas``, ``openmp``)."""
    from threadpoolctl import threadpool_info

    counts: dict[str, int] = {}
    for pool in threadpool_info():
        api = str(pool.get("user_api"))
        counts[api] = max(counts.get(api, 0), int(pool.get("num_threads", 0)))
    if "torch" in sys.modules:
        import torch

        counts["torch"] = torch.get_num_threads()
        counts["torch_interop"] = torch.get_num_interop_threads()
    return counts
