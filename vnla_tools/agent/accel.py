"""The GPU path of a run: a device-resident feature table, autocast precision, optional ``torch.compile``.

None of it is used by default on CPU (``AccelOptions()``: fp32, no compile), so CPU results for a
given seed are unchanged.

- :class:`DeviceFeatures`: every view of the loaded scans gathered once, in simulator order, into
  one tensor on the device (in the store's dtype: float16 stays float16 there); a step's features
  are one index on the device instead of a host gather plus a copy. Used on CUDA when the table
  fits in ``device_table_fraction`` of the free device memory.
- ``precision`` ``bf16`` / ``fp16``: the rollout runs under :func:`torch.autocast` (fp16 with a
  gradient scaler, CUDA only); losses, softmaxes for sampling and the ask teacher stay float32.
- ``compile``: the decoder step goes through ``torch.compile``; any failure, at compile time or at
  a call, falls back to the eager function with one warning (:class:`CompiledOrEager`).
- :class:`flushed_denormals`: every training and evaluation flushes subnormal floats to zero.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from vnla_tools.errors import DataError
from vnla_tools.nav.sim import NUM_VIEWS, NavTables

if TYPE_CHECKING:
    from vnla_tools.agent.model import VNLAModel

PRECISIONS = ("fp32", "bf16", "fp16")
_AUTOCAST = {"bf16": torch.bfloat16, "fp16": torch.float16}


@dataclass(frozen=True)
class AccelOptions:
    """How a run uses its device (see module docstring)."""

    precision: str = "fp32"
    compile: bool = False
    device_features: bool = True
    device_table_fraction: float = 0.5

    def check(self, device: torch.device) -> None:
        if self.precision not in PRECISIONS:
            raise DataError(
                f"precision must be one of {', '.join(PRECISIONS)}, not '{self.precision}'", field="precision"
            )
        if self.precision == "fp16" and device.type != "cuda":
            raise DataError("fp16 autocast needs a CUDA device (use bf16 on CPU)", field="precision")

    def is_default(self) -> bool:
        return self == AccelOptions()

    def manifest(self) -> dict[str, Any]:
        return asdict(self)


def _flushing() -> bool:
    """Whether this process flushes subnormal floats now (torch has no getter: a subnormal product tells)."""
    return bool((torch.tensor([1e-39], dtype=torch.float32) * 1.0).item() == 0.0)


class flushed_denormals(contextlib.ContextDecorator):  # noqa: N801 - used as a decorator, like contextmanager
    """Flush subnormal floats (|x| < 1.2e-38) to zero inside, as GPUs do; restore the previous mode after.

    On CPU, arithmetic on subnormals is microcoded and tens of times slower. The COM module's
    sigmoid detection scores for objects out of view reach them, which doubled a COM training
    iteration; flushed, results change only in those values (losses move by about 1e-9), and a run
    whose tensors never hold subnormals (the baseline) is unchanged bit for bit.
    """

    def __init__(self) -> None:
        self._before: list[bool] = []  # one entry per active use (a decorated function may re-enter)

    def __enter__(self) -> flushed_denormals:
        self._before.append(_flushing())
        torch.set_flush_denormal(True)
        return self

    def __exit__(self, *exc: object) -> None:
        torch.set_flush_denormal(self._before.pop())


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """``torch.autocast`` for bf16 / fp16, a no-op for fp32."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=_AUTOCAST[precision])


def grad_scaler(device: torch.device, precision: str) -> torch.amp.GradScaler | None:
    """A gradient scaler for fp16 (bf16 and fp32 need none)."""
    return torch.amp.GradScaler(device.type) if precision == "fp16" else None


class DeviceFeatures:
    """One ``[N·36, D]`` feature tensor on ``device`` for every view of ``tables`` (simulator order)."""

    def __init__(self, source: Any, tables: NavTables, device: torch.device) -> None:
        self.store = getattr(source, "store", source)
        self.dim = source.dim
        self.device = device
        dense = getattr(source, "table", None)
        matrix = getattr(self.store, "matrix", None)
        dtype = torch.float16 if matrix is not None and matrix.dtype == np.float16 else torch.float32
        n = len(tables.local_ix)
        self.table = torch.empty((n * NUM_VIEWS, self.dim), dtype=dtype, device=device)
        for s, scan in enumerate(tables.scans):
            lo, hi = int(tables.scan_offset[s]), int(tables.scan_offset[s + 1])
            if dense is not None:
                part = dense[lo * NUM_VIEWS : hi * NUM_VIEWS]
            else:
                vp = np.repeat(np.arange(hi - lo), NUM_VIEWS)
                part = self.store.features([scan] * len(vp), vp, np.tile(np.arange(NUM_VIEWS), hi - lo))
            self.table[lo * NUM_VIEWS : hi * NUM_VIEWS] = torch.from_numpy(np.ascontiguousarray(part)).to(device, dtype)

    @staticmethod
    def nbytes(source: Any, tables: NavTables) -> int:
        matrix = getattr(getattr(source, "store", source), "matrix", None)
        item = 2 if matrix is not None and matrix.dtype == np.float16 else 4
        return len(tables.local_ix) * NUM_VIEWS * source.dim * item

    def tensor_at(self, global_ix: np.ndarray, view_index: np.ndarray) -> torch.Tensor:
        """Features [B, D] float32 on the device by simulator global row and view index."""
        rows = torch.from_numpy(
            np.asarray(global_ix, dtype=np.int64) * NUM_VIEWS + np.asarray(view_index, dtype=np.int64)
        )
        return self.table.index_select(0, rows.to(self.device, non_blocking=True)).float()

    def features_at(self, global_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        return self.tensor_at(global_ix, view_index).cpu().numpy()

    def features(self, scans: Any, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        return self.store.features(scans, viewpoint_ix, view_index)

    def labels_in_view(self, scans: Any, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        return self.store.labels_in_view(scans, viewpoint_ix, view_index)


def device_features(source: Any, tables: NavTables | None, device: torch.device, options: AccelOptions) -> Any:
    """``source`` as a :class:`DeviceFeatures` table on a CUDA ``device`` when it fits, else ``source``."""
    if device.type != "cuda" or not options.device_features or tables is None:
        return source
    free, _ = torch.cuda.mem_get_info(device)
    need = DeviceFeatures.nbytes(source, tables)
    if need > options.device_table_fraction * free:
        print(
            f"vnla: feature table ({need / 2**30:.1f} GiB) kept on the host: it exceeds "
            f"{options.device_table_fraction:.0%} of the free device memory",
            file=sys.stderr,
        )
        return source
    return DeviceFeatures(source, tables, device)


class CompiledOrEager:
    """Calls ``compiled``; on its first failure warns once and calls ``eager`` from then on."""

    def __init__(self, compiled: Callable[..., Any], eager: Callable[..., Any], name: str) -> None:
        self.compiled, self.eager, self.name = compiled, eager, name
        self.failed: str | None = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.failed is None:
            try:
                return self.compiled(*args, **kwargs)
            except Exception as exc:  # any compiler or runtime failure of the compiled path
                self.failed = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                print(
                    f"vnla: torch.compile of {self.name} failed ({self.failed[:200]}); running it eagerly",
                    file=sys.stderr,
                )
        return self.eager(*args, **kwargs)


def compile_decoder(model: VNLAModel, backend: str | Callable[..., Any] = "inductor") -> CompiledOrEager:
    """Route ``model.decode`` through ``torch.compile`` (dynamic shapes) with an eager fallback."""
    eager = model.decode
    try:
        compiled = torch.compile(eager, backend=backend, dynamic=True)
    except Exception as exc:  # torch.compile unavailable on this platform
        compiled = _raiser(exc)
    wrapper = CompiledOrEager(compiled, eager, "the decoder step")
    model.decode = wrapper  # type: ignore[method-assign]
    return wrapper


def _raiser(exc: Exception) -> Callable[..., Any]:
    def fail(*args: Any, **kwargs: Any) -> Any:
        raise exc

    return fail
