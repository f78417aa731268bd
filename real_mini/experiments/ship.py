"""Ship small trained checkpoints with the repository (``data_samples/checkpoints/``).

The notebooks load them instead of training for minutes: M_c, M_o and the upper
bound of each world, and its REAL incremental models (all novel classes at once on
the KITTI world, one class per step on the nuScenes world). The weights are stored
in half precision (half the bytes; the model computes in float32 after loading),
and each shipped model comes with the metrics that very file scores on the first
test scans of its world, so a test can check that the current code still loads it
and reproduces them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

from real_mini.data.dataset import open_dataset
from real_mini.data.formats import atomic_path, write_bytes_atomic, write_json_atomic
from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import get_split
from real_mini.errors import ConfigError
from real_mini.evaluation.evaluate import il_metrics
from real_mini.model.network import load_checkpoint, read_checkpoint

CHECK_SCANS = 2


def check_world(world: str, root: str | Path, seed: int = 0) -> Path:
    """The first test scans of a world (scan seeds do not depend on the split sizes)."""
    return generate_world(world, root, {"train": 0, "val": 0, "test": CHECK_SCANS}, seed=seed,
                          progress=False)


def shipped_metrics(checkpoint: str | Path, world: str, data: str | Path) -> dict:
    """mIoU / mIoU_old / mIoU_novel of a checkpoint on the check scans ``data``."""
    split = get_split(world)
    model, payload = load_checkpoint(checkpoint, split=split)
    # scored over all classes: a model that does not know a novel class gets IoU 0 on it
    m = il_metrics(model, open_dataset(data, "test"), split, len(split.novel))
    return {"stage": payload["stage"], "knows_novel": model.config.num_promoted,
            "miou": m["miou"],
            "miou_old": m["miou_old"], "miou_novel": m["miou_novel"]}


def shipped_models(oseg: dict, il: dict) -> dict[str, str]:
    """``{name: checkpoint}`` of one world's ``run_oseg`` and ``run_il`` results to ship."""
    ck = oseg["checkpoints"]
    models = {"closed": ck["closed"], "open": ck["open-real"], "upper": ck["upper"]}
    if "sequential" in il:
        models.update({f"il_step{s['step']}": s["checkpoint"] for s in il["sequential"]})
    else:
        models["il"] = il["checkpoints"]["real"]
    return models


def save_half(payload: dict, target: str | Path) -> None:
    """Write a checkpoint's payload (:func:`read_checkpoint`) to ``target`` with its float
    weights in float16."""
    half = {k: v.half() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    with atomic_path(target) as tmp:
        torch.save({**payload, "state_dict": half}, tmp)


def training_record(checkpoint: str | Path | dict) -> dict:
    """How a checkpoint (a path, or its payload) was trained, for the course's model cards:
    its stage's epochs and the number of scans it trained on (counted while its data set is
    still there; ``scans`` and ``max_scans`` narrow the train split as in the trainer)."""
    payload = checkpoint if isinstance(checkpoint, dict) else read_checkpoint(checkpoint)
    cfg = payload["train_config"]
    data = Path(cfg["data"])
    n = None
    if data.is_dir():
        n = len(cfg["scans"]) if cfg.get("scans") else len(open_dataset(data, "train"))
        n = n if cfg.get("max_scans") is None else min(n, cfg["max_scans"])
    return {"epochs": cfg["epochs"], "method": cfg["method"], "step": cfg["step"],
            "train_scans": n,
            "backbone": payload["model_config"]["backbone"],
            "num_parameters": payload["num_parameters"]}


def ship(checkpoints: dict[str, str], world: str, dest: str | Path, seed: int = 0,
         force: bool = False) -> Path:
    """Copy ``{name: path}`` into ``dest`` as ``<world>_<name>.pt`` with their metrics;
    shipped files already there are replaced only with ``force``."""
    dest = Path(dest)
    there = [f"{world}_{name}.pt" for name in checkpoints if (dest / f"{world}_{name}.pt").exists()]
    if there and not force:
        raise ConfigError(f"{dest} already holds {', '.join(there)}; pass --force to replace them")
    data = check_world(world, dest / ".check" / world, seed)
    record = {}
    for name, path in checkpoints.items():
        target, payload = dest / f"{world}_{name}.pt", read_checkpoint(path)
        save_half(payload, target)
        # the metrics of the written file: what a user who loads it reproduces
        record[target.name] = {**shipped_metrics(target, world, data),
                               "trained": training_record(payload)}
    shutil.rmtree(dest / ".check", ignore_errors=True)
    write_json_atomic(dest / f"{world}_metrics.json",
                      {"world": world, "seed": seed, "test_scans": CHECK_SCANS, "models": record})
    return dest


#: shipped beside models trained on real SemanticKITTI scans
REAL_LICENCE = """# Models trained on real SemanticKITTI scans

`semantickitti_mini_closed.pt` (M_c) and `semantickitti_mini_open.pt` (M_o) were trained by
`real-mini real` on the 40 train scans of `shared/real_scans/semantickitti_mini`
(SemanticKITTI, Behley et al., ICCV 2019; KITTI odometry, Geiger et al., CVPR 2012).
As works derived from those data they are shared under the data's licence:
CC BY-NC-SA 4.0 (labels) and CC BY-NC-SA 3.0 (scans): non-commercial use, with
attribution, under the same licence.
"""


def ship_real(results: str | Path, dest: str | Path, force: bool = False) -> list[Path]:
    """Copy M_c and M_o of a ``real-mini real`` folder into ``dest`` (half precision), with
    the licence of the real data they learned from."""
    result = json.loads((Path(results) / "real.json").read_text())
    ck = result["oseg"]["checkpoints"]
    dest = Path(dest)
    targets = {dest / "semantickitti_mini_closed.pt": ck["closed"],
               dest / "semantickitti_mini_open.pt": ck["open-real"]}
    there = [t.name for t in targets if t.exists()]
    if there and not force:
        raise ConfigError(f"{dest} already holds {', '.join(there)}; pass --force to replace them")
    for target, source in targets.items():
        save_half(read_checkpoint(source), target)
    write_bytes_atomic(dest / "semantickitti_mini_LICENCE.md", REAL_LICENCE.encode())
    return list(targets)


def ship_results(results: str | Path, dest: str | Path, force: bool = False) -> list[str]:
    """Ship the models of every world of a ``real-mini reproduce`` folder, or those of a
    ``real-mini real`` folder; returns what was shipped (worlds, or ``semantickitti_mini``)."""
    results = Path(results)
    if (results / "real.json").is_file():
        ship_real(results, dest, force)
        return ["semantickitti_mini"]
    worlds = sorted(p.stem.removeprefix("oseg_") for p in results.glob("oseg_*.json"))
    if not worlds:
        raise ConfigError(f"{results}: no oseg_<world>.json; run `real-mini reproduce` first")
    for world in worlds:
        il_path = results / f"il_{world}.json"
        if not il_path.is_file():
            raise ConfigError(f"{il_path}: missing; the reproduce run of {world} did not finish")
        oseg = json.loads((results / f"oseg_{world}.json").read_text())
        ship(shipped_models(oseg, json.loads(il_path.read_text())), world, dest, force=force)
    return worlds
