"""Ship small trained checkpoints with the repository (``data_samples/checkpoints/``).

The notebooks load them instead of training for minutes. Each shipped model
comes with the metrics it scored on the first test scans of its world, so a
test can check that the current code still loads it and reproduces them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from real_mini.data.dataset import open_dataset
from real_mini.data.formats import atomic_path, write_json_atomic
from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import get_split
from real_mini.evaluation.evaluate import il_metrics
from real_mini.model.network import load_checkpoint

CHECK_SCANS = 2


def check_world(world: str, root: str | Path, seed: int = 0) -> Path:
    """The first test scans of a world (scan seeds do not depend on the split sizes)."""
    return generate_world(world, root, {"train": 0, "val": 0, "test": CHECK_SCANS}, seed=seed,
                          progress=False)


def shipped_metrics(checkpoint: str | Path, world: str, data: str | Path) -> dict:
    split = get_split(world)
    model, payload = load_checkpoint(checkpoint, split=split)
    # scored over all classes: a model that does not know a novel class gets IoU 0 on it
    m = il_metrics(model, open_dataset(data, "test"), split, len(split.novel))
    return {"stage": payload["stage"], "knows_novel": model.config.num_promoted,
            "miou": m["miou"],
            "miou_old": m["miou_old"], "miou_novel": m["miou_novel"]}


def ship(checkpoints: dict[str, str], world: str, dest: str | Path, seed: int = 0) -> Path:
    """Copy ``{name: path}`` into ``dest`` as ``<world>_<name>.pt`` with their metrics."""
    dest = Path(dest)
    data = check_world(world, dest / ".check" / world, seed)
    record = {}
    for name, path in checkpoints.items():
        target = dest / f"{world}_{name}.pt"
        with atomic_path(target) as tmp:
            shutil.copyfile(path, tmp)
        record[target.name] = shipped_metrics(target, world, data)
    shutil.rmtree(dest / ".check", ignore_errors=True)
    write_json_atomic(dest / f"{world}_metrics.json",
                      {"world": world, "seed": seed, "test_scans": CHECK_SCANS, "models": record})
    return dest
