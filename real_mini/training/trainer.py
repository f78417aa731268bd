"""Training stages of REAL: closed-set M_c, open-set M_o (OSeg), and the upper bound.

Each stage is one function of a :class:`TrainConfig`, the same object the CLI
builds from its flags (``real-mini train --stage closed|open|upper ...``):

* ``closed``: cross-entropy on the old classes, novel labels void (Sec. 5.1);
* ``open``: M_c -> M_o. The closed-set weights are loaded, r redundancy
  classifiers are added (random init) and the WHOLE network is fine-tuned with
  L = L_cal + λ_syn L_syn (Eq. 8) on scans with synthesized unknowns (Sec. 4.2),
  as the reference code does (Adam 1e-3, all layers);
* ``upper``: a closed-set model trained with the novel labels too (Tab. 1).

Everything is seeded: the scan order, the augmentation and the synthesis of
epoch e draw from ``default_rng([seed, e])``, so a run resumed after epoch e
continues exactly as the uninterrupted run would. A checkpoint is written
atomically after every epoch (``epoch_NN.pt`` and ``last.pt``, which ``--resume``
continues from) and at the end (``model.pt``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.formats import write_json_atomic
from real_mini.data.taxonomy import Split
from real_mini.errors import ConfigError
from real_mini.model.network import (
    SENSOR_GEOMETRY,
    ModelConfig,
    RealNet,
    load_checkpoint,
    load_weights,
    read_checkpoint,
    save_checkpoint,
)
from real_mini.training.losses import closed_loss, oseg_loss
from real_mini.training.synthesis import synthesize_unknowns

STAGES = ("closed", "open", "upper")


@dataclass
class TrainConfig:
    stage: str
    data: str  # data set root (a world or real data)
    out: str  # run folder: checkpoints and the training log
    world: str = "kitti"  # kitti | nuscenes: which split (old / novel classes) applies
    init: str | None = None  # checkpoint to start from (M_c for --stage open)
    epochs: int = 10
    lr: float = 1e-3
    batch_size: int = 2
    max_scans: int | None = None
    num_redundant: int = 3  # r
    lambda_cal: float = 0.1
    lambda_syn: float = 1.0
    p_syn: float = 0.5
    synthesis: str = "plain"  # plain | ground | none
    min_points: int = 20
    augment: bool = True
    seed: int = 0
    device: str = "cpu"
    threads: int | None = None
    resume: bool = False
    model: dict = field(default_factory=dict)  # ModelConfig overrides (e.g. widths)

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ConfigError(f"stage {self.stage!r} unknown; use one of {', '.join(STAGES)}")
        if self.stage == "open" and not self.init:
            raise ConfigError("--stage open needs --init CHECKPOINT of a closed-set model")
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError("epochs and batch_size must be >= 1")
        if self.synthesis not in ("plain", "ground", "none"):
            raise ConfigError(f"synthesis {self.synthesis!r} unknown; use plain, ground or none")

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ConfigError(f"train config has unknown keys {unknown}; known: {sorted(names)}")
        return cls(**d)


def _split_for(cfg: TrainConfig) -> Split:
    from real_mini.data.taxonomy import get_split

    return get_split(cfg.world)


def build_model(cfg: TrainConfig, split: Split, data_format: str) -> tuple[RealNet, dict]:
    """The stage's model and, for fine-tuning stages, the payload it starts from."""
    geometry = SENSOR_GEOMETRY["kitti" if data_format == "semantickitti" else data_format]
    base = dict(geometry, **cfg.model)
    if cfg.stage == "closed":
        return RealNet(ModelConfig(num_classes=split.num_old, num_redundant=0, **base)), {}
    if cfg.stage == "upper":
        n = split.num_old + len(split.novel)
        return RealNet(ModelConfig(num_classes=n, num_redundant=0, **base)), {}
    closed, payload = load_checkpoint(cfg.init, split=split, stage="closed")
    config = dataclasses.replace(closed.config, num_redundant=cfg.num_redundant)
    model = RealNet(config)
    # M_c -> M_o: every weight of M_c is kept; only the RC head is new (Sec. 4.1).
    state = model.state_dict()
    state.update(closed.state_dict())
    load_weights(model, state, str(cfg.init))
    return model, payload


def augment(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random yaw rotation and left/right mirror: both keep the scan a valid sweep."""
    a = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(a), math.sin(a)
    out = points.copy()
    x, y = points[:, 0], points[:, 1] * (-1.0 if rng.random() < 0.5 else 1.0)
    out[:, 0], out[:, 1] = c * x - s * y, s * x + c * y
    return out


def make_sample(
    scan, split: Split, cfg: TrainConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, model labels, synthesized mask) of one training scan."""
    stage = "upper" if cfg.stage == "upper" else "closed"
    labels = model_labels(scan, split, stage)
    points = scan.points
    syn = np.zeros(len(labels), bool)
    if cfg.stage == "open" and cfg.synthesis != "none" and scan.instance is not None:
        res = synthesize_unknowns(
            points, labels, scan.instance, split.model_ids(split.k_syn), rng,
            p_syn=cfg.p_syn, min_points=cfg.min_points, mode=cfg.synthesis,
        )
        points, labels, syn = res.points, res.labels, res.mask
    if cfg.augment:
        points = augment(points, rng)
    return points, labels, syn


def collate(samples: list[tuple[np.ndarray, ...]]) -> tuple[torch.Tensor, ...]:
    points = torch.from_numpy(np.concatenate([s[0] for s in samples]).astype(np.float32))
    labels = torch.from_numpy(np.concatenate([s[1] for s in samples]))
    syn = torch.from_numpy(np.concatenate([s[2] for s in samples]))
    sizes = torch.tensor([len(s[0]) for s in samples])
    batch = torch.repeat_interleave(torch.arange(len(samples)), sizes)
    return points, labels, syn, batch


def train(cfg: TrainConfig, dataset: LidarDataset | None = None) -> Path:
    """Run one stage; returns the path of the final checkpoint ``<out>/model.pt``."""
    out = Path(cfg.out)
    final = out / "model.pt"
    if (final.exists() or (out / "last.pt").exists()) and not cfg.resume:
        raise ConfigError(
            f"{out} already holds a run; choose another --out, or --resume to continue it"
        )
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    split = _split_for(cfg)
    data = dataset if dataset is not None else open_dataset(cfg.data, "train")
    n_scans = len(data) if cfg.max_scans is None else min(cfg.max_scans, len(data))
    model, _ = build_model(cfg, split, data.format)
    model.to(cfg.device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs) if (
        cfg.stage != "open") else None
    start = 0
    last = out / "last.pt"
    if cfg.resume and last.exists():
        payload = read_checkpoint(last)
        load_weights(model, payload["state_dict"], str(last))
        opt.load_state_dict(payload["optimizer"])
        if sched is not None:
            sched.load_state_dict(payload["scheduler"])
        start = int(payload["epoch"])
        torch.set_rng_state(payload["torch_rng"])
    log_path = out / "train_log.jsonl"
    meta = {"train_config": asdict(cfg), "num_parameters": model.num_parameters()}
    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(n_scans)
        model.train()
        sums: dict[str, float] = {}
        t0 = time.time()
        batches = [order[i : i + cfg.batch_size] for i in range(0, n_scans, cfg.batch_size)]
        bar = tqdm(batches, desc=f"{cfg.stage} {epoch + 1}/{cfg.epochs}", leave=False)
        for idx in bar:
            points, labels, syn, batch = collate([make_sample(data[int(i)], split, cfg, rng)
                                                  for i in idx])
            points, labels = points.to(cfg.device), labels.to(cfg.device)
            out_h = model(points, batch.to(cfg.device), len(idx))
            if cfg.stage == "open":
                loss, parts = oseg_loss(model.logits_open(out_h), labels, syn.to(cfg.device),
                                        cfg.lambda_cal, cfg.lambda_syn)
            else:
                loss, parts = closed_loss(model.logits_closed(out_h), labels)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix(loss=f"{parts['loss']:.3f}")
        if sched is not None:
            sched.step()
        means = {k: v / len(batches) for k, v in sums.items()}
        line = {"epoch": epoch + 1, "seconds": round(time.time() - t0, 2),
                **{k: round(v, 5) for k, v in means.items()}}
        tqdm.write(f"[{cfg.stage}] epoch {epoch + 1}/{cfg.epochs} " +
                   " ".join(f"{k}={v}" for k, v in line.items() if k != "epoch"))
        with open(log_path, "a") as fh:
            fh.write(json.dumps(line) + "\n")
        state = {**meta, "epoch": epoch + 1, "optimizer": opt.state_dict(),
                 "scheduler": sched.state_dict() if sched is not None else {},
                 "torch_rng": torch.get_rng_state()}
        save_checkpoint(out / f"epoch_{epoch + 1:02d}.pt", model, split, cfg.stage, state)
        save_checkpoint(last, model, split, cfg.stage, state)
    save_checkpoint(final, model, split, cfg.stage, {**meta, "epoch": cfg.epochs})
    write_json_atomic(out / "train_config.json", asdict(cfg))
    return final


def train_closed(**kwargs) -> Path:
    """M_c (Eq. 1): ``train_closed(data=..., out=..., world='kitti', epochs=...)``."""
    return train(TrainConfig(stage="closed", **kwargs))


def train_open(**kwargs) -> Path:
    """M_c -> M_o with L_cal + λ_syn L_syn (Eq. 8): ``train_open(init=M_c path, ...)``."""
    return train(TrainConfig(stage="open", **kwargs))


def train_upper(**kwargs) -> Path:
    """The upper bound of Tab. 1: all labels, novel included."""
    return train(TrainConfig(stage="upper", **kwargs))
