"""Time to build COM, COM-RO and COM-WS (PMI) for a 90-house world: toolkit vs two baselines.

All three start from the same parsed ``House`` objects and the same loaded GloVe vectors (the GloVe
load is excluded from every timing) and apply the same definitions (docs/reference/com.md §2-§5).

- **Seed-script baseline** (what the dissertation's scripts do): per house, per region, a Python
  set of object types, then a nested loop over every ordered pair adding 1; room-object counts per
  region and type; PMI + logistic as a loop over all N x N entries; COM-WS similarities pair by
  pair with gensim's ``n_similarity`` (102,400 calls at N = 320).
- **Strong baseline** (what a competent user writes in an afternoon): the same counting loops, but
  PMI + logistic vectorised in numpy and COM-WS as one matrix product of the unit mean word
  vectors.

Both baselines are checked to equal the toolkit before the times and both ratios are printed.

The world is ``vnla_tools.world.make.make_world``'s 90 houses (written, then read back with
``read_house``), or with ``--world synthetic`` (or without the world module) 90 in-memory houses
with Matterport-like sizes (15-45 regions, 5-60 objects per region) drawn from ``--seed``.

    python benchmarks/com_speed.py [--seed 0] [--repeats 3] [--world make|synthetic] [--data ROOT]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from gensim.models import KeyedVectors

from vnla_tools.com import build_com
from vnla_tools.com.wordvectors import load_glove
from vnla_tools.io.house import House, read_house
from vnla_tools.io.labels import accepted_objects, com_room_words, object_table, region_letters

N_HOUSES = 90


def synthetic_houses(seed: int, n_houses: int = N_HOUSES) -> list[House]:
    """Houses with random regions and objects; categories mix accepted and non-accepted mapping indices."""
    rng = np.random.default_rng(seed)
    accepted = object_table()["category_mapping_index"].to_numpy()
    other = np.setdiff1d(np.arange(1, 1660), accepted)
    letters = np.array(region_letters())
    houses = []
    for h in range(n_houses):
        mapping = np.concatenate([rng.choice(accepted, 120, replace=False), rng.choice(other, 20, replace=False)])
        n_regions = int(rng.integers(15, 46))
        per_region = rng.integers(5, 61, size=n_regions)
        region = np.repeat(np.arange(n_regions), per_region)
        n_objects = len(region)
        zeros = np.zeros(n_objects)
        houses.append(
            House(
                name=f"synthetic{h:02d}",
                levels=pd.DataFrame(
                    {
                        "num_regions": [0],
                        "label": [""],
                        **{c: [0.0] for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")},
                    }
                ),
                regions=pd.DataFrame(
                    {
                        "level": np.zeros(n_regions, dtype=np.int64),
                        "label": rng.choice(letters, n_regions),
                        **{
                            c: np.zeros(n_regions)
                            for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi", "height")
                        },
                    }
                ),
                categories=pd.DataFrame(
                    {
                        "category_mapping_index": mapping,
                        "category_mapping_name": ["x"] * len(mapping),
                        "mpcat40_index": np.ones(len(mapping), dtype=np.int64),
                        "mpcat40_name": ["x"] * len(mapping),
                    }
                ),
                objects=pd.DataFrame(
                    {
                        "region": region,
                        "category": rng.integers(0, len(mapping), n_objects),
                        **{f"{v}{a}": zeros for v in ("c", "a0", "a1", "r") for a in "xyz"},
                    }
                ),
            )
        )
    return houses


def world_houses(seed: int, source: str) -> tuple[list[House], str]:
    """The synthetic world generator's 90 houses (``source="make"``, when available), else
    :func:`synthetic_houses`."""
    if source == "make" and importlib.util.find_spec("vnla_tools.world.make") is not None:
        from vnla_tools.world import make

        if hasattr(make, "make_world"):
            out = Path(tempfile.mkdtemp(prefix="com_speed_"))
            make.make_world(out, houses=N_HOUSES, seed=seed, overwrite=True)
            try:
                paths = sorted(out.glob("v1/scans/*/house_segmentations/*.house"))
                return [read_house(p) for p in paths], f"make_world(houses={N_HOUSES}, seed={seed})"
            finally:
                shutil.rmtree(out)
    return synthetic_houses(seed), f"synthetic_houses(seed={seed})"


# ---------------------------------------------------------------- the direct Python loop


def loop_pmi(c: list[list[float]]) -> list[list[float]]:
    n = len(c)
    total_diag = sum(c[i][i] for i in range(n))
    total_pairs = sum(c[i][j] for i in range(n) for j in range(n) if i != j)
    out = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            if i == j:
                out[i][j] = 1.0
            elif c[i][j] != 0:
                v = math.log(c[i][j] / total_pairs) - (math.log(c[i][i] / total_diag) + math.log(c[j][j] / total_diag))
                out[i][j] = 1.0 / (1.0 + math.exp(-v))
    return out


def loop_counts(houses: list[House], with_rooms: bool) -> list[list[float]]:
    objects = accepted_objects()
    n_obj = len(objects)
    by_mapping = {m: o for o, m in enumerate(object_table()["category_mapping_index"].tolist())}
    letter_index = {letter: r for r, letter in enumerate(region_letters())}
    n = n_obj + (len(letter_index) if with_rooms else 0)
    c = [[0] * n for _ in range(n)]
    for house in houses:
        mapping = house.categories["category_mapping_index"].tolist()
        letters = house.regions["label"].tolist()
        types: list[set[int]] = [set() for _ in letters]
        for region, category in zip(house.objects["region"].tolist(), house.objects["category"].tolist()):
            if region < 0 or category < 0:
                continue
            o = by_mapping.get(mapping[category])
            if o is not None:
                types[region].add(o)
        for region, present in enumerate(types):
            for i in present:
                for j in present:
                    c[i][j] += 1
            if with_rooms:
                r = n_obj + letter_index[letters[region]]
                for o in present:
                    c[r][o] += 1
                    c[o][r] += 1
                    c[r][r] += 1
    return c


def loop_ws(vectors: KeyedVectors) -> list[list[float]]:
    labels = accepted_objects() + com_room_words()
    words = [label.split(" ") for label in labels]
    sims = [[float(vectors.n_similarity(a, b)) for b in words] for a in words]
    return loop_pmi([[max(s, 0.0) for s in row] for row in sims])


def numpy_pmi(counts) -> np.ndarray:
    """PMI + logistic over all entries at once (1 on the diagonal, 0 where the count is 0)."""
    c = np.asarray(counts, dtype=np.float64)
    diag = np.diag(c).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        log_p = np.log(diag / diag.sum())
        v = np.log(c / (c.sum() - diag.sum())) - (log_p[:, None] + log_p[None, :])
        out = np.where(c != 0, 1.0 / (1.0 + np.exp(-v)), 0.0)
    np.fill_diagonal(out, 1.0)
    return out


def numpy_ws(vectors: KeyedVectors) -> np.ndarray:
    """COM-WS: n_similarity of every pair as one product of the unit mean vectors, clipped at 0, then PMI."""
    labels = accepted_objects() + com_room_words()
    means = np.stack([np.mean([vectors[w] for w in label.split(" ")], axis=0) for label in labels]).astype(np.float64)
    means /= np.linalg.norm(means, axis=1, keepdims=True)
    return numpy_pmi(np.maximum(means @ means.T, 0.0))


def strong_baseline(houses: list[House], vectors: KeyedVectors) -> dict[str, np.ndarray]:
    return {
        "com": numpy_pmi(loop_counts(houses, with_rooms=False)),
        "ro": numpy_pmi(loop_counts(houses, with_rooms=True)),
        "ws": numpy_ws(vectors),
    }


def baseline(houses: list[House], vectors: KeyedVectors) -> dict[str, list[list[float]]]:
    return {
        "com": loop_pmi(loop_counts(houses, with_rooms=False)),
        "ro": loop_pmi(loop_counts(houses, with_rooms=True)),
        "ws": loop_ws(vectors),
    }


def toolkit(houses: list[House], vectors: KeyedVectors) -> dict[str, np.ndarray]:
    return {variant: build_com(houses, variant, "pmi", vectors=vectors)[0] for variant in ("com", "ro", "ws")}


def best_of(repeats: int, func, *args):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = func(*args)
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="runs of each side; the best time counts")
    parser.add_argument(
        "--world",
        choices=["make", "synthetic"],
        default="make",
        help="houses from make_world (written and read back as .house files) or built in memory",
    )
    parser.add_argument(
        "--data",
        type=Path,
        default=None,
        help="read the houses of this data root instead (e.g. /tmp/scale/root: make_world 90, seed 0)",
    )
    args = parser.parse_args()

    if args.data is not None:
        paths = sorted(args.data.glob("v1/scans/*/house_segmentations/*.house"))
        houses, source = [read_house(p) for p in paths], f"the .house files of {args.data}"
    else:
        houses, source = world_houses(args.seed, args.world)
    n_regions = sum(len(h.regions) for h in houses)
    n_objects = sum(len(h.objects) for h in houses)
    print(f"world: {len(houses)} houses, {n_regions} regions, {n_objects} objects from {source}")
    vectors = load_glove()  # excluded from both timings
    fast_time, fast = best_of(args.repeats, toolkit, houses, vectors)
    strong_time, strong = best_of(args.repeats, strong_baseline, houses, vectors)
    loop_time, slow = best_of(args.repeats, baseline, houses, vectors)
    for variant in fast:
        worst = float(np.max(np.abs(fast[variant] - np.asarray(slow[variant]))))
        worst_strong = float(np.max(np.abs(fast[variant] - strong[variant])))
        print(
            f"  {variant}: {fast[variant].shape[0]}x{fast[variant].shape[1]}, max |toolkit - loop| = {worst:.2e}, "
            f"max |toolkit - strong| = {worst_strong:.2e}"
        )
        assert worst < 1e-6 and worst_strong < 1e-6, f"{variant} differs from a baseline"
    print(f"toolkit (com+ro+ws, pmi): {fast_time:.3f} s")
    print(f"strong baseline (counting loops + numpy PMI + one product for WS): {strong_time:.3f} s")
    print(f"seed-script baseline (loops, pairwise n_similarity): {loop_time:.3f} s")
    print(
        f"speed-up vs the seed-script baseline: {loop_time / fast_time:.1f}x (target >= 20x); "
        f"vs the strong baseline: {strong_time / fast_time:.1f}x (best of {args.repeats} each; GloVe load excluded)"
    )


if __name__ == "__main__":
    main()
