"""A full-size data root for the scale benchmarks: generated houses and tasks plus a fabricated ResNet TSV.

``make_world`` houses (90 by default, about the real 10,800 viewpoints), AskNav tasks from
``generate_original_tasks`` (``--scale`` of VNLA's counts), the synthetic store removed, and
``img_features/ResNet-152-imagenet.tsv`` written by the test fixture ``tests/feature_fixtures.py``:
one real-format row (36 x 2048 float32, base64) per viewpoint of every graph, about 4.25 GB at
10,800 rows. Each stage is skipped when its output exists, so the root is built once (keep it
under /tmp, never in a checkout).

    python benchmarks/scale_root.py --out /tmp/scale/root [--houses 90] [--scale 0.05]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.feature_fixtures import graph_keys, write_feature_tsv  # noqa: E402
from vnla_tools.io.dataroot import DataRoot  # noqa: E402
from vnla_tools.io.features import REAL_TSV  # noqa: E402

MARKER = "scale_root.json"


def build_scale_root(
    out: Path, houses: int = 90, scale: float = 0.05, seed: int = 0, workers: int | None = None
) -> dict:
    """Build (or reuse) the full-size root at ``out``; returns its description (also in ``out/scale_root.json``)."""
    from vnla_tools.tasks.original import generate_original_tasks, vnla_tasks_per_house
    from vnla_tools.world.make import make_world

    out = Path(out)
    marker = out / MARKER
    if marker.exists():
        return json.loads(marker.read_text())
    times = {}
    root = DataRoot(out)
    if not (out / "connectivity").is_dir():
        start = time.perf_counter()
        make_world(out, houses=houses, seed=seed, feature_dim=16, overwrite=True)
        times["make_world_s"] = round(time.perf_counter() - start, 1)
    if not root.task_file("asknav", "train").exists():
        start = time.perf_counter()
        generate_original_tasks(
            root,
            seed=seed,
            kinds=["asknav"],
            tasks_per_house=vnla_tasks_per_house(scale),
            workers=workers,
            progress=False,
        )
        times["gen_tasks_s"] = round(time.perf_counter() - start, 1)
    shutil.rmtree(root.features_dir / "synthetic", ignore_errors=True)
    tsv = root.features_dir / REAL_TSV
    start = time.perf_counter()
    rows = write_feature_tsv(tsv, graph_keys(root.connectivity_dir, root.scans()), seed=seed)
    times["write_tsv_s"] = round(time.perf_counter() - start, 1)
    info = {"houses": houses, "scale": scale, "seed": seed, "rows": rows, "tsv_bytes": tsv.stat().st_size, **times}
    marker.write_text(json.dumps(info, indent=1) + "\n")
    return info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/scale/root"))
    parser.add_argument("--houses", type=int, default=90)
    parser.add_argument("--scale", type=float, default=0.05, help="fraction of VNLA's tasks per house")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="task generation processes (default: all cores)")
    args = parser.parse_args()
    info = build_scale_root(args.out, args.houses, args.scale, args.seed, args.workers)
    print(json.dumps(info))


if __name__ == "__main__":
    main()
