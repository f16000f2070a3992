"""Real-format ResNet features at full size: the toolkit's conversion vs the original reader, in one run.

On a root from ``benchmarks/scale_root.py`` (a fabricated TSV of the real size, one row per
viewpoint), measures in this order:

1. one plain read of the TSV (puts both contenders on the same warm page cache);
2. the original code's reader: ``csv.DictReader`` + ``base64.b64decode`` per row into a dict of
   ``[36, 2048]`` arrays, all in RAM (what VNLA's ``load_features`` does);
3. the toolkit's first open, per ``--dtype``: streaming conversion with every row validated and the
   keys matched to the graphs, into a fresh cache folder (``--cache``);
4. a later open (the stamp matches: no conversion) and the time to read every row of the
   memory-mapped store.

Rows of the toolkit's store are checked against the reader's dict (float32 exactly, float16 to
its precision) before the times are printed.

    python benchmarks/features_speed.py [--root /tmp/scale/root] [--cache /tmp/scale/cache] [--dtype float32,float16]
"""

from __future__ import annotations

import argparse
import base64
import csv
import os
import resource
import shutil
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vnla_tools.io.dataroot import DataRoot  # noqa: E402
from vnla_tools.io.feature_tsv import TSV_FIELDS  # noqa: E402
from vnla_tools.io.features import REAL_TSV, RealFeatureStore  # noqa: E402


def original_reader(tsv: Path) -> dict[str, np.ndarray]:
    """The original code's way: csv + base64 per row into a dict of every viewpoint's features."""
    csv.field_size_limit(sys.maxsize)
    features = {}
    with open(tsv, newline="") as handle:
        for item in csv.DictReader(handle, delimiter="\t", fieldnames=TSV_FIELDS):
            key = f"{item['scanId']}_{item['viewpointId']}"
            features[key] = np.frombuffer(base64.b64decode(item["features"]), dtype=np.float32).reshape((36, 2048))
    return features


def plain_read(path: Path) -> float:
    start = time.perf_counter()
    with open(path, "rb") as handle:
        while handle.read(64 << 20):
            pass
    return time.perf_counter() - start


def read_every_row(matrix: np.ndarray) -> float:
    total = 0.0
    for lo in range(0, len(matrix), 36 * 256):
        total += float(np.asarray(matrix[lo : lo + 36 * 256], dtype=np.float32).sum(dtype=np.float64))
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("/tmp/scale/root"))
    parser.add_argument("--cache", type=Path, default=Path("/tmp/scale/cache"), help="emptied first")
    parser.add_argument("--dtype", default="float32,float16")
    parser.add_argument("--skip-original", action="store_true", help="do not run the original reader")
    args = parser.parse_args()
    root = DataRoot(args.root)
    tsv = root.features_dir / REAL_TSV
    size = tsv.stat().st_size
    print(f"TSV: {tsv} ({size / 1e9:.2f} GB); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"plain read of the TSV (warms the page cache): {plain_read(tsv):.1f} s")
    reference: dict[str, np.ndarray] = {}
    naive = naive_cpu = None
    if not args.skip_original:
        start, cpu = time.perf_counter(), time.process_time()
        reference = original_reader(tsv)
        naive, naive_cpu = time.perf_counter() - start, time.process_time() - cpu
        print(
            f"original reader (csv + base64 into a dict, {len(reference):,} rows in RAM): {naive:.1f} s "
            f"({naive_cpu:.1f} s CPU)"
        )
    shutil.rmtree(args.cache, ignore_errors=True)
    for dtype in args.dtype.split(","):
        start, cpu = time.perf_counter(), time.process_time()
        store = RealFeatureStore(root, tsv, dtype=dtype, cache_dir=args.cache, progress=False)
        first, first_cpu = time.perf_counter() - start, time.process_time() - cpu
        npy_size = store.paths.npy.stat().st_size
        start = time.perf_counter()
        again = RealFeatureStore(root, tsv, dtype=dtype, cache_dir=args.cache, progress=False)
        reopen = time.perf_counter() - start
        start = time.perf_counter()
        read_every_row(again.matrix)
        read_all = time.perf_counter() - start
        if reference:
            names = list(again.key_row)
            for name in names[:: max(1, len(names) // 200)]:
                got = np.asarray(again.matrix[again.key_row[name] : again.key_row[name] + 36], dtype=np.float32)
                if dtype == "float32":
                    assert np.array_equal(got, reference[name]), name
                else:
                    assert np.allclose(got, reference[name], rtol=1e-3, atol=1e-4), name
        ratio = (
            f"; {naive / first:.2f}x the original reader's speed ({naive_cpu / first_cpu:.2f}x in CPU time)"
            if naive
            else ""
        )
        print(
            f"toolkit {dtype}: first open (convert + validate + graph check) {first:.1f} s ({first_cpu:.1f} s CPU) -> "
            f"{npy_size / 1e9:.2f} GB .npy{ratio}"
        )
        print(f"toolkit {dtype}: later open {reopen:.2f} s, reading every row of the memory map {read_all:.1f} s")
        del store, again
    print(
        f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB "
        f"(the original reader's dict included)"
    )


if __name__ == "__main__":
    main()
