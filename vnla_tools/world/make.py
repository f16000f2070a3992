"""``make_world``: generate synthetic houses and write a complete data root in the real formats.

Output (DESIGN.md "Data root"): ``connectivity/<scan>_connectivity.json`` + ``scans.txt``,
``splits/scenes_{train,val,test}.txt`` (VNLA's 61/11/18 proportions), per scan
``v1/scans/<scan>/house_segmentations/<scan>.house`` and ``panorama_to_region.txt``,
``img_features/synthetic/`` (view contents, projected on read by :mod:`vnla_tools.io.features`)
and ``world_manifest.json``. The root is built in a temporary sibling folder and renamed into
place, so a failure leaves no half-written world. Same seed and arguments -> same bytes.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vnla_tools import __version__
from vnla_tools.camera import NUM_VIEWS
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import make_dirs, remove_empty_dirs, write_json, write_text
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import REAL_DIM, SYNTHETIC_DIR, write_synthetic_store
from vnla_tools.io.house import write_house
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.io.panorama_regions import write_panorama_to_region
from vnla_tools.world.export import connectivity_json, house_tables, image_ids, scan_names
from vnla_tools.world.features import view_contents
from vnla_tools.world.layout import Layout, make_layout
from vnla_tools.world.objects import Objects, add_missing_labels, place_objects
from vnla_tools.world.priors import PRIORS_FILE, load_priors
from vnla_tools.world.viewpoints import Viewpoints, place_viewpoints

VNLA_SPLIT = {"train": 61, "val": 11, "test": 18}
NOISE_BANK = 4096
NOISE_TERMS = 2
ROOM_SCALE = 0.6
NOISE_SCALE = 1.0
# Each house's own look (docs/world.md "Features"): object style, room decoration, viewpoint texture.
APPEARANCE = {"house_style": 0.8, "region_style": 0.5, "viewpoint_texture": 0.5}
# Purposes of the seeded generators (each randomness source is its own generator).
_NAMES, _PLAN, _OBJECTS, _MISSING, _IDS, _NOISE, _SPLIT, _POSES = range(8)


def split_sizes(houses: int) -> dict[str, int]:
    """Scans per split in VNLA's 61/11/18 proportions (exactly those for 90), at least one each from 3 up."""
    total = sum(VNLA_SPLIT.values())
    val = int(round(houses * VNLA_SPLIT["val"] / total))
    test = int(round(houses * VNLA_SPLIT["test"] / total))
    if houses >= 3:
        val, test = max(val, 1), max(test, 1)
    return {"train": houses - val - test, "val": val, "test": test}


def _check_target(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise DataError("output exists and is not a folder", path=out)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise DataError("output folder is not empty (use --overwrite / overwrite=True to replace it)", path=out)
    check_output_dir(out.parent, what=f"folder that receives {out.name!r}")


def make_world(
    out: str | Path,
    houses: int = 90,
    seed: int = 0,
    feature_dim: int = REAL_DIM,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Generate ``houses`` synthetic houses into the data root ``out``; returns its path.

    ``feature_dim`` is the default projection size of the stored features (readers may pick another).
    ``progress(k)`` is called after each house is written.
    """
    out = Path(out)
    if houses < 1:
        raise DataError(f"need at least one house, got {houses}", field="houses")
    if feature_dim < 1:
        raise DataError(f"feature dim must be positive, got {feature_dim}", field="feature_dim")
    _check_target(out, overwrite)
    priors = load_priors()
    names = scan_names(np.random.default_rng([seed, _NAMES]), houses)
    layouts: list[Layout] = []
    viewpoints: list[Viewpoints] = []
    objects: list[Objects] = []
    for h in range(houses):
        rng = np.random.default_rng([seed, _PLAN, h])
        layout = make_layout(rng, priors)
        layouts.append(layout)
        viewpoints.append(place_viewpoints(rng, layout, priors.house))
        objects.append(place_objects(np.random.default_rng([seed, _OBJECTS, h]), layout, priors))
    objects = add_missing_labels(np.random.default_rng([seed, _MISSING]), layouts, objects, priors)

    created = make_dirs(out.parent)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        root = DataRoot(staging)
        contents = []
        for h, scan in enumerate(names):
            vps = viewpoints[h]
            ids = image_ids(np.random.default_rng([seed, _IDS, h]), vps.count)
            write_text(
                root.connectivity_file(scan), connectivity_json(np.random.default_rng([seed, _POSES, h]), ids, vps)
            )
            house = house_tables(scan, layouts[h], vps, objects[h], ids)
            write_house(root.house_file(scan), house)
            write_panorama_to_region(root.panorama_to_region_file(scan), house)
            room_letters = np.array([priors.letter_index(x) for x in layouts[h].room_letter])
            contents.append(view_contents(layouts[h], vps, objects[h], room_letters))
            if progress is not None:
                progress(h + 1)
        write_text(root.connectivity_dir / "scans.txt", "\n".join(names) + "\n")
        order = np.random.default_rng([seed, _SPLIT]).permutation(houses)
        sizes = split_sizes(houses)
        start = 0
        for split in ("train", "val", "test"):
            chosen = sorted(names[i] for i in order[start : start + sizes[split]])
            start += sizes[split]
            write_text(root.split_file(split), "".join(f"{s}\n" for s in chosen))
        noise = [
            np.random.default_rng([seed, _NOISE, h]).integers(0, NOISE_BANK, size=(vps.count * NUM_VIEWS, NOISE_TERMS))
            for h, vps in enumerate(viewpoints)
        ]
        write_synthetic_store(
            root.features_dir / SYNTHETIC_DIR,
            names,
            [v.count for v in viewpoints],
            [c.indptr for c in contents],
            [c.labels for c in contents],
            [c.weights for c in contents],
            [c.room for c in contents],
            noise,
            regions=[np.repeat(v.region, NUM_VIEWS) for v in viewpoints],
            manifest={
                "default_dim": int(feature_dim),
                "projection_seed": int(seed),
                "num_labels": len(priors.labels),
                "num_rooms": len(priors.letters),
                "noise_bank": NOISE_BANK,
                "room_scale": ROOM_SCALE,
                "noise_scale": NOISE_SCALE,
                "label_order": "accepted_objects",
                "room_order": "region_letters",
                "format_version": 2,
                "appearance": dict(APPEARANCE),
            },
        )
        write_json(
            staging / "world_manifest.json",
            {
                "tool": "vnla make-world",
                "version": __version__,
                "houses": houses,
                "seed": seed,
                "feature_dim": int(feature_dim),
                "priors_sha256": hashlib.sha256(PRIORS_FILE.read_bytes()).hexdigest(),
                "splits": sizes,
                "viewpoints": int(sum(v.count for v in viewpoints)),
                "objects": int(sum(o.count for o in objects)),
            },
        )
        _install(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        remove_empty_dirs(created)
        raise
    return out


def _install(staging: Path, out: Path) -> None:
    """Move the finished root into place (replacing an old one only after the new one is complete)."""
    os.chmod(staging, 0o755)
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
        os.replace(out, old / "world")
        os.replace(staging, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, out)
