"""Write a synthetic world to disk in its real data set's format.

The KITTI-like world is written in the SemanticKITTI layout (one sequence per
split: train ``00``, val ``01``, test ``02``), the nuScenes-like world in the
lidarseg + panoptic layout; both carry ``realmini_index.json`` naming the
format, the splits and the generator settings, so a second call with the same
settings reuses the world instead of regenerating it. Scan ``i`` of split
``k`` is drawn from ``SeedSequence([seed, k, i])``: the same seed gives
byte-identical files, and growing a split keeps the scans it already had.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from real_mini.data import formats
from real_mini.data.dataset import read_index
from real_mini.data.world import generate_scan, world_config
from real_mini.data.worlds import get_world
from real_mini.errors import ConfigError
from real_mini.progress import tqdm

SPLIT_NAMES = ("train", "val", "test")
KITTI_SEQUENCES = {"train": "00", "val": "01", "test": "02"}
DEFAULT_SIZES = {"train": 40, "val": 8, "test": 12}


def scan_seed(seed: int, split_index: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, split_index, i]).generate_state(1)[0])


def generate_world(
    world: str, out: str | Path, sizes: dict[str, int] | None = None, seed: int = 0,
    force: bool = False, progress: bool = True,
) -> Path:
    """Generate (or reuse) a world; returns its root folder."""
    fmt = get_world(world).format  # refuses an unknown world
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    bad = {k: v for k, v in sizes.items()
           if k not in SPLIT_NAMES or not isinstance(v, int) or v < 0}
    if bad or sum(sizes.values()) == 0:
        raise ConfigError(f"split sizes {sizes} invalid: use train/val/test counts >= 0, not all 0")
    root = Path(out)
    settings = {"world": world, "seed": seed, "sizes": sizes, "generator": 1}
    old = read_index(root) if root.is_dir() else None
    reuse: dict = {}
    if old is not None:
        if old.get("settings") == settings:
            return root
        if not force and _grown(old.get("settings"), settings):
            # scan k of a split depends on (seed, split, k) only, so the scans already there
            # are the first scans of the larger world: keep them, generate the rest
            reuse = old["scans"]
        elif not force:
            raise ConfigError(
                f"{root} holds a world made with other settings ({old.get('settings')}); "
                "pass --force to overwrite it or choose another --out"
            )
    elif root.is_dir() and any(root.iterdir()) and not force:
        raise ConfigError(f"{root} exists and holds no {formats.INDEX_NAME}: not a real-mini "
                          "world, or one whose generation was interrupted; choose an empty --out, "
                          "or pass --force to generate the world there")
    config = world_config(world)
    index: dict = {"format": fmt, "world": world, "settings": settings, "splits": {}, "scans": {}}
    jobs = [(k, name, i) for k, name in enumerate(SPLIT_NAMES) for i in range(sizes.get(name, 0))]
    for k, name, i in tqdm(jobs, desc=f"generate {world}", disable=not progress):
        key = (f"{KITTI_SEQUENCES[name]}/{i:06d}" if fmt == "semantickitti"
               else f"{world}-{name}-{i:06d}")
        if key in reuse and all((root / f).is_file() for f in reuse[key].values()):
            entry = reuse[key]
        else:
            scan = generate_scan(config, scan_seed(seed, k, i))
            if fmt == "semantickitti":
                path = formats.write_semantickitti(root, KITTI_SEQUENCES[name], i, scan)
                entry = {"lidar": str(path.relative_to(root))}
            else:
                entry = formats.write_nuscenes(root, key, scan)
        index["scans"][key] = entry
        index["splits"].setdefault(name, []).append(key)
    # the index is written last: a world without it is incomplete and never trusted
    formats.write_json_atomic(root / formats.INDEX_NAME, index)
    return root


def _grown(old: dict | None, new: dict) -> bool:
    """Whether ``new`` asks for the same world as ``old`` with no split smaller."""
    if not old or {k: v for k, v in old.items() if k != "sizes"} != {
            k: v for k, v in new.items() if k != "sizes"}:
        return False
    return all(new["sizes"].get(name, 0) >= n for name, n in old.get("sizes", {}).items())
