"""VNLA's ResNet feature TSV (docs/reference/formats.md §6) -> a memory-mapped ``.npy`` store, in one streaming pass.

The TSV is read in large binary blocks into one reused buffer; each row's five small fields are
checked and its base64 field is decoded in place (SIMD ``pybase64``, strict) and appended to the
output file (no ``csv`` module, no copy per line, no dict of every row in memory). The output
row count is not known in advance: a fixed-size ``.npy`` header is written first and rewritten
with the real row count at the end, so no counting pass is needed. Every row is validated (field count, numeric image fields, unique key,
strict base64, 36 x dim floats) and, when a check against the navigation graphs is given, the
keys are matched to them before the store appears (atomically, with its key list and stamp).

Where the store lives (:func:`store_paths`): beside the TSV (``ResNet-152-imagenet.npy``, or
``.float16.npy``) when that folder is writable and no cache folder is given; otherwise in the
cache folder (``--features-cache DIR``, default ``<vnla cache>/features``) under a name keyed by
the TSV's resolved path, size and modification time. A stamp (``.cache.json``) records the TSV's
size, mtime, the dtype and the row count; a store is reused while the stamp matches.
"""

from __future__ import annotations

import binascii
import contextlib
import fcntl
import hashlib
import json
import os
import struct
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybase64

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_outputs, dumps_json
from vnla_tools.io.dataroot import default_cache_dir

VIEWS = 36
REAL_DIM = 2048
TSV_FIELDS = ("scanId", "viewpointId", "image_w", "image_h", "vfov", "features")
STORE_DTYPES = ("float32", "float16")
STAMP_FORMAT = "vnla-feature-store-2"
BLOCK = 64 << 20
HEADER_BYTES = 128
HEAD = 1024  # the five small fields of a row lie in its first HEAD bytes
_MAGIC = b"\x93NUMPY\x01\x00"

KeyCheck = Callable[[list[str], np.ndarray], None]


@dataclass(frozen=True)
class StorePaths:
    """The three files of one converted store."""

    npy: Path
    keys: Path
    stamp: Path


def tsv_signature(tsv: Path, dtype: str) -> dict[str, object]:
    """What a converted store must match to be reused: TSV size and mtime, store dtype, format."""
    stat = tsv.stat()
    return {"format": STAMP_FORMAT, "tsv_size": stat.st_size, "tsv_mtime_ns": stat.st_mtime_ns, "dtype": dtype}


def store_paths(tsv: Path, dtype: str = "float32", cache_dir: Path | None = None) -> StorePaths:
    """Where the store of ``tsv`` lives (see module docstring)."""
    if dtype not in STORE_DTYPES:
        raise DataError(
            f"feature store dtype must be one of {', '.join(STORE_DTYPES)}, not '{dtype}'", field="features_dtype"
        )
    suffix = "" if dtype == "float32" else f".{dtype}"
    if cache_dir is None and os.access(tsv.parent, os.W_OK):
        base = tsv.parent / f"{tsv.stem}{suffix}"
    else:
        folder = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "features"
        stat = tsv.stat()
        key = hashlib.sha256(f"{tsv.resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode()).hexdigest()[:16]
        base = folder / f"{tsv.stem}-{key}{suffix}"
    return StorePaths(Path(f"{base}.npy"), Path(f"{base}.keys.txt"), Path(f"{base}.cache.json"))


def is_fresh(paths: StorePaths, signature: dict[str, object]) -> bool:
    """Whether the store at ``paths`` was converted from the TSV described by ``signature``."""
    if not (paths.npy.exists() and paths.keys.exists() and paths.stamp.exists()):
        return False
    try:
        stamp = json.loads(paths.stamp.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(stamp, dict) and all(stamp.get(k) == v for k, v in signature.items())


@contextlib.contextmanager
def conversion_lock(tsv: Path) -> Iterator[None]:
    """An exclusive advisory lock on the TSV, so concurrent processes (DDP ranks) convert it only once."""
    with open(tsv, "rb") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def npy_header(rows: int, dim: int, dtype: str, length: int = HEADER_BYTES) -> bytes:
    """A .npy 1.0 header for a C-order ``[rows, dim]`` array, padded to exactly ``length`` bytes."""
    text = repr(
        {
            "descr": np.lib.format.dtype_to_descr(np.dtype(dtype).newbyteorder("<")),
            "fortran_order": False,
            "shape": (rows, dim),
        }
    ).encode("latin1")
    pad = length - len(_MAGIC) - 2 - len(text) - 1
    if pad < 0:
        raise ValueError("npy header does not fit")
    return _MAGIC + struct.pack("<H", length - len(_MAGIC) - 2) + text + b" " * pad + b"\n"


def tsv_lines(path: Path, block: int = BLOCK) -> Iterator[tuple[int, memoryview]]:
    """(1-based line number, line without its line break) of every non-blank line, read in blocks.

    Lines are views into a reused buffer (no copy per line): each is valid until the next one.
    """
    buf = bytearray(block)
    keep = number = 0
    with open(path, "rb", buffering=0) as handle:
        while True:
            if keep == len(buf):  # a line longer than the buffer: a larger buffer
                buf = buf + bytearray(len(buf))
            with memoryview(buf) as view:
                got = handle.readinto(view[keep:])
                end = keep + got
                pos = 0
                while pos < end:
                    nl = buf.find(b"\n", pos, end)
                    if nl < 0:
                        if got:
                            break
                        nl = end  # the last line has no line break
                    number += 1
                    stop = nl - 1 if nl > pos and buf[nl - 1] == 13 else nl
                    if stop - pos > 64 or buf[pos:stop].strip():
                        yield number, view[pos:stop]
                    pos = nl + 1
            if not got:
                return
            buf[: end - pos] = buf[pos:end]
            keep = end - pos


def _fields(line: memoryview, tsv: Path, number: int) -> tuple[str, memoryview]:
    """The row's key ``scan_viewpoint`` (its five small fields checked) and a view of its features field."""
    parts = line[:HEAD].tobytes().split(b"\t", 5)
    if len(parts) < len(TSV_FIELDS):
        count = line.tobytes().count(b"\t") + 1
        raise DataError(f"expected {len(TSV_FIELDS)} tab-separated fields, got {count}", path=tsv, line=number)
    for k in (0, 1):
        if not parts[k] or not parts[k].isascii():
            raise DataError("empty or non-ASCII identifier", path=tsv, line=number, field=TSV_FIELDS[k])
    for k in (2, 3, 4):
        try:
            float(parts[k])
        except ValueError:
            raise DataError(f"not a number: {parts[k][:20]!r}", path=tsv, line=number, field=TSV_FIELDS[k]) from None
    return f"{parts[0].decode()}_{parts[1].decode()}", line[sum(len(p) for p in parts[:5]) + 5 :]


def _decode(field: memoryview, tsv: Path, number: int) -> bytes:
    try:
        return pybase64.b64decode(field, validate=True)
    except (binascii.Error, ValueError):
        tabs = field.tobytes().count(b"\t")
        if tabs:
            count = len(TSV_FIELDS) + tabs
            raise DataError(
                f"expected {len(TSV_FIELDS)} tab-separated fields, got {count}", path=tsv, line=number
            ) from None
        raise DataError("features are not valid base64", path=tsv, line=number, field="features") from None


def convert_tsv(
    tsv: Path,
    paths: StorePaths,
    dtype: str = "float32",
    dim: int = REAL_DIM,
    check: KeyCheck | None = None,
    progress: bool = False,
) -> int:
    """Convert ``tsv`` into the store at ``paths`` (``[rows * 36, dim]`` of ``dtype``, keys, stamp); returns rows.

    ``check(keys, line_numbers)`` may reject the keys (e.g. against the navigation graphs) before
    anything appears. Nothing is left behind on an error.
    """
    from tqdm import tqdm

    signature = tsv_signature(tsv, dtype)
    size = int(signature["tsv_size"])  # type: ignore[call-overload]
    row_floats = VIEWS * dim
    row_bytes = row_floats * np.dtype(dtype).itemsize
    keys: list[str] = []
    lines: list[int] = []
    seen: dict[str, int] = {}
    with atomic_outputs([paths.npy, paths.keys, paths.stamp]) as (tmp_npy, tmp_keys, tmp_stamp):
        with (
            open(tmp_npy, "r+b") as out,
            tqdm(
                total=size,
                unit="B",
                unit_scale=True,
                desc="features",
                disable=not progress,
                file=sys.stderr,
                dynamic_ncols=True,
            ) as bar,
        ):
            out.write(npy_header(0, dim, dtype))  # rewritten with the row count at the end
            for number, line in tsv_lines(tsv):
                key, field = _fields(line, tsv, number)
                if key in seen:
                    raise DataError(
                        f"duplicate row for {key} (first on line {seen[key]})",
                        path=tsv,
                        line=number,
                        field="viewpointId",
                    )
                raw = _decode(field, tsv, number)
                if len(raw) != row_floats * 4:
                    raise DataError(
                        f"expected {VIEWS}x{dim} floats, got {len(raw) / 4:g}", path=tsv, line=number, field="features"
                    )
                if dtype == "float32":
                    out.write(raw)
                else:
                    out.write(np.frombuffer(raw, dtype="<f4").astype(f"<{np.dtype(dtype).char}").tobytes())
                seen[key] = number
                keys.append(key)
                lines.append(number)
                bar.update(len(line) + 1)
            if not keys:
                raise DataError("feature TSV holds no rows", path=tsv)
            out.seek(0)
            out.write(npy_header(len(keys) * VIEWS, dim, dtype))
            out.truncate(HEADER_BYTES + len(keys) * row_bytes)
        if check is not None:
            check(keys, np.asarray(lines, dtype=np.int64))
        tmp_keys.write_text("\n".join(keys) + "\n", encoding="utf-8")
        tmp_stamp.write_text(dumps_json({**signature, "rows": len(keys), "dim": dim}), encoding="utf-8")
    return len(keys)
