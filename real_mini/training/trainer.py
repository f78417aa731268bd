"""Training stages of REAL: closed-set M_c, open-set M_o (OSeg), and the upper bound.

Each stage is one function of a :class:`TrainConfig`, the same object the CLI
builds from its flags (``real-mini train --stage closed|open|upper ...``):

* ``closed``: cross-entropy on the old classes, novel labels void (Sec. 5.1),
  optionally + a Lovász-softmax term (``lovasz``, as Cylinder3D; any stage takes it);
* ``open``: M_c -> M_o. The closed-set weights are loaded, r redundancy
  classifiers are added (random init) and the whole network is fine-tuned with
  L = L_cal + λ_syn L_syn (Eq. 8) on scans with synthesized unknowns (Sec. 4.2),
  as the reference code does (Adam 1e-3, all layers), except that the
  BatchNorm statistics of M_c are kept (``freeze_bn``, see
  :func:`keep_batchnorm_statistics`);
* ``upper``: a closed-set model trained with the novel labels too (Tab. 1);
* ``incremental``: M_o -> M_i (Sec. 4.3). ``step`` novel classes are known
  afterwards; the RCs of the new classes are promoted (Eq. 3) and trained with
  pseudo labels + Eq. 11 (``method="real"``) or a baseline (``finetune``,
  ``feature``, ``lwf``; see :mod:`real_mini.training.incremental`).

What differs between the stages is in :mod:`real_mini.training.stages`; the IL
teacher's pseudo labels in :mod:`real_mini.training.teacher`; what makes a run
reusable in :mod:`real_mini.training.runs`.

Every stage learns with one recipe: Adam on a per-step warm-up + cosine schedule
(:func:`warmup_cosine`), the loss of each step on a seeded sample of a quarter
of the scan's points (:func:`point_sample`, ``point_fraction``; the range image
still holds them all), and the redundancy classifiers' rate scaled by ``rc_lr_scale``.

Everything is seeded: the scan order, the augmentation, the point sample and the
synthesis of epoch e draw from ``default_rng([seed, e])``, so a run resumed after epoch e
continues exactly as the uninterrupted run would. A checkpoint is written
atomically after every epoch (``last.pt``, which ``--resume`` continues from; also
``epoch_NN.pt`` with ``--keep-epochs``) and at the end (``model.pt``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.formats import write_json_atomic
from real_mini.data.taxonomy import Split, get_split
from real_mini.data.worlds import get_world, world_for_format
from real_mini.errors import ConfigError, ResumeMismatch
from real_mini.model.network import (
    ModelConfig,
    RealNet,
    load_checkpoint,
    load_weights,
    read_checkpoint,
    save_checkpoint,
)
from real_mini.progress import tqdm
from real_mini.training import runs
from real_mini.training.batchnorm import keep_batchnorm_statistics, recompute_batchnorm_statistics
from real_mini.training.config import Incremental, Runtime, Synthesis, TrainConfig
from real_mini.training.distributed import distributed_setup
from real_mini.training.incremental import freeze_for_feature_extraction, lwf_loss
from real_mini.training.losses import class_weights, closed_loss, oseg_loss
from real_mini.training.stages import Stage, stage_of
from real_mini.training.synthesis import synthesize_unknowns
from real_mini.training.teacher import given_labels, teacher_labels

__all__ = ["Incremental", "Runtime", "Synthesis", "TrainConfig", "train", "train_closed",
           "train_incremental", "train_open", "train_upper"]


def build_model(
    cfg: TrainConfig, split: Split, data_format: str
) -> tuple[RealNet, RealNet | None]:
    """The stage's model and, for incremental learning, the frozen previous model."""
    world = get_world(cfg.world)  # real data of another format: that format's geometry
    if world.format != data_format:
        world = world_for_format(data_format)
    geometry = world.geometry
    base = dict(geometry, **cfg.model)
    if cfg.stage == "closed":
        if not cfg.init:
            return RealNet(ModelConfig(num_classes=split.num_old, num_redundant=0, **base)), None
        # warm start (e.g. a synthetic world's M_c fine-tuned on real scans): its architecture
        pretrained, _ = load_checkpoint(cfg.init, split=split, stage="closed")
        return pretrained, None
    if cfg.stage == "upper":
        n = split.num_old + len(split.novel)
        return RealNet(ModelConfig(num_classes=n, num_redundant=0, **base)), None
    if cfg.stage == "open":
        closed, _ = load_checkpoint(cfg.init, split=split, stage="closed")
        model = RealNet(dataclasses.replace(closed.config, num_redundant=cfg.num_redundant))
        # M_c -> M_o: every weight of M_c is kept; only the RC head is new (Sec. 4.1).
        state = model.state_dict()
        state.update(closed.state_dict())
        load_weights(model, state, str(cfg.init))
        return model, None
    # incremental: M_o (or M_i of the previous step) -> M_i, RCs promoted (Eq. 3)
    teacher, payload = load_checkpoint(cfg.init, split=split)
    if payload["stage"] not in ("open", "incremental"):
        raise ConfigError(f"{cfg.init}: incremental learning starts from an open-set model, "
                          f"not a {payload['stage']!r} one")
    known = teacher.config.num_promoted
    if not known < cfg.il.step <= len(split.novel):
        raise ConfigError(f"--step {cfg.il.step}: {cfg.init} already knows {known} novel classes; "
                          f"choose a step in {known + 1}..{len(split.novel)}")
    model = RealNet(dataclasses.replace(teacher.config))
    load_weights(model, teacher.state_dict(), str(cfg.init))
    model.promote(cfg.il.step)
    teacher.eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return model, teacher


def augment(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random yaw rotation and left/right mirror: both keep the scan a valid sweep."""
    a = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(a), math.sin(a)
    out = points.copy()
    x, y = points[:, 0], points[:, 1] * (-1.0 if rng.random() < 0.5 else 1.0)
    out[:, 0], out[:, 1] = c * x - s * y, s * x + c * y
    return out


def make_sample(
    scan, split: Split, cfg: TrainConfig, rng: np.random.Generator,
    labels: np.ndarray | None = None, known: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, model labels, synthesized mask) of one training scan.

    ``labels`` overrides the stage's labels (the pseudo labels of REAL's IL).
    """
    stage = stage_of(cfg)
    if labels is None:
        labels = model_labels(scan, split, stage.label_view(), step=cfg.il.step, known=known)
    points = scan.points
    syn = np.zeros(len(labels), bool)
    if stage.synthesizes(cfg, split) and scan.instance is not None:
        res = synthesize_unknowns(
            points, labels, scan.instance, split.model_ids(split.k_syn), rng,
            p_syn=cfg.syn.p_syn, min_points=cfg.syn.min_points, mode=cfg.syn.mode,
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


def epoch_batches(order: np.ndarray, batch_size: int, rank: int = 0,
                  world_size: int = 1) -> list[np.ndarray]:
    """The scan indices of each step of one epoch on this rank, in ``order``."""
    batches = [order[i : i + batch_size] for i in range(0, len(order), batch_size)]
    if world_size > 1:  # equal shares, or the ranks would wait on each other forever
        batches = batches[: len(batches) - len(batches) % world_size][rank::world_size]
    return batches


def warmup_cosine(total_steps: int, warmup: float = 0.1):
    """Learning-rate factor of step t: linear warm-up over the first 10 % of the steps, then
    cosine decay to 0 (one-cycle style; a constant rate undid a converged M_c)."""
    warm = max(1, int(warmup * total_steps))

    def factor(t: int) -> float:
        if t < warm:
            return (t + 1) / warm
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (t - warm) / max(1, total_steps - warm))))
    return factor


def point_sample(n: int, fraction: float, rng: np.random.Generator) -> torch.Tensor | None:
    """Indices of the points whose loss a training step computes (None: all of them)."""
    if fraction >= 1.0:
        return None
    k = max(1, int(round(n * fraction)))
    return torch.from_numpy(np.sort(rng.choice(n, k, replace=False)))


def stage_loss(stage: Stage, cfg: TrainConfig, model: RealNet, teacher: RealNet | None,
               out_h, points, batch, labels, syn, batch_size: int,
               weight: torch.Tensor | None = None,
               subset: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """The loss of each stage and IL method (Eq. 8 / Eq. 11, CE, or CE + distillation)."""
    if stage.loss == "oseg":
        return oseg_loss(model.logits_open(out_h), labels, syn, cfg.lambda_cal, cfg.syn.lambda_syn,
                         weight, cfg.lovasz)
    closed = model.logits_closed(out_h)
    loss, parts = closed_loss(closed, labels, weight, cfg.lovasz)
    if stage.loss == "lwf":
        with torch.no_grad():
            old = teacher.logits_closed(teacher(points, batch, batch_size, subset))
        kd = lwf_loss(closed[:, : old.shape[1]], old, cfg.il.lwf_temperature)
        loss = loss + cfg.il.lwf_weight * kd
        parts = {**parts, "loss": loss.item(), "ce": parts.get("ce", parts["loss"]),
                 "kd": kd.item()}
    return loss, parts


def _class_weights(stage: Stage, cfg: TrainConfig, split: Split, data: LidarDataset,
                   n_scans: int, labels: dict[int, np.ndarray], known: int
                   ) -> torch.Tensor | None:
    """CE class weights freq^-power over the labels the stage learns from (None: unweighted)."""
    if cfg.class_weight_power <= 0:
        return None
    plain = cfg.updated(augment=False, synthesis="none")
    every = [labels[i] if i in labels else
             make_sample(data[i], split, plain, np.random.default_rng(0), known=known)[1]
             for i in range(n_scans)]
    return class_weights(every, stage.num_label_ids(cfg, split), cfg.class_weight_power)


def _set_batchnorm_mode(stage: Stage, cfg: TrainConfig, model: RealNet) -> None:
    model.train()
    if stage.batchnorm == "frozen":
        model.backbone.eval()  # frozen f: its statistics stay those of M_o
    elif stage.batchnorm == "keep" and cfg.freeze_bn:
        keep_batchnorm_statistics(model)


def optimizer_groups(model: RealNet, params: list[torch.nn.Parameter], lr: float,
                     rc_lr_scale: float) -> list[dict]:
    """Adam's two parameter groups: everything at ``lr``, the redundancy classifiers g_re
    (the promoted ones included) at ``lr * rc_lr_scale``."""
    rc = model.head.redundant
    rcs = set() if rc is None else {id(p) for p in rc.parameters()}
    return [{"params": [p for p in params if id(p) not in rcs], "lr": lr},
            {"params": [p for p in params if id(p) in rcs], "lr": lr * rc_lr_scale}]


def train(cfg: TrainConfig, dataset: LidarDataset | None = None) -> Path:
    """Run one stage; returns the path of the final checkpoint ``<out>/model.pt``."""
    out, stage = Path(cfg.out), stage_of(cfg)
    final, last = out / "model.pt", out / "last.pt"
    if (final.exists() or last.exists()) and not cfg.runtime.resume:
        raise ConfigError(
            f"{out} already holds a run; choose another --out, or --resume to continue it"
        )
    rank, world_size = distributed_setup(cfg.runtime.device)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    torch.manual_seed(cfg.seed)
    split = get_split(cfg.world)
    data = dataset if dataset is not None else open_dataset(cfg.data, "train")
    if cfg.scans is not None:
        data = data.subset(cfg.scans)
    n_scans = len(data) if cfg.max_scans is None else min(cfg.max_scans, len(data))
    model, teacher = build_model(cfg, split, data.format)
    model.to(cfg.runtime.device)
    known = teacher.config.num_promoted if teacher is not None else 0
    params = list(model.parameters())
    if stage.trains == "promoted":
        params = freeze_for_feature_extraction(model, list(range(known, cfg.il.step)))
    net = model
    if world_size > 1:  # DDP averages the gradients; every rank holds the same weights
        net = torch.nn.parallel.DistributedDataParallel(model)
    lr = cfg.lr if cfg.lr is not None else stage.lr
    opt = torch.optim.Adam(optimizer_groups(model, params, lr, cfg.rc_lr_scale))
    steps_per_epoch = len(epoch_batches(np.arange(n_scans), cfg.batch_size, rank, world_size))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, warmup_cosine(max(steps_per_epoch, 1) * cfg.epochs))

    # what the run learns from: labels, class weights, and the fingerprints of what it read
    fingerprints: dict[str, str | None] = {"train": data.fingerprint()}
    labels, digest = given_labels(cfg, data, n_scans)
    if cfg.il.novel_labels:  # the open-world loop rewrites them each round
        fingerprints[runs.NOVEL_LABELS] = digest
    meta_extra: dict = {}
    if teacher is not None and stage.uses_teacher:
        teacher.to(cfg.runtime.device)
    if stage.labels == "pseudo":
        pseudo = teacher_labels(teacher, cfg, split, data, n_scans, labels)
        labels, meta_extra = pseudo.labels, pseudo.meta
        fingerprints.update(pseudo.data)
    weight = _class_weights(stage, cfg, split, data, n_scans, labels, known)
    if weight is not None:
        weight = weight.to(cfg.runtime.device)
    meta_extra["class_weights"] = None if weight is None else weight.cpu().tolist()
    inputs = runs.run_inputs(cfg, fingerprints)
    meta = {"train_config": cfg.to_dict(), "num_parameters": model.num_parameters(),
            "run_inputs": inputs, "run_key": runs.run_key(inputs), **meta_extra}

    start = 0
    if cfg.runtime.resume and rank == 0:
        for stale in out.glob(".*.tmp"):  # half-written files of a killed run, never trusted
            stale.unlink()
    if cfg.runtime.resume and last.exists():
        payload = read_checkpoint(last)
        if payload.get("run_key") != meta["run_key"]:  # this run's inputs, as read above
            diff = runs.differences(payload.get("run_inputs"), cfg) or ["its inputs changed"]
        else:
            diff = []
        if diff:  # a resumed schedule or BN mode would silently change half-way
            raise ResumeMismatch(f"{last} was started with other inputs ({'; '.join(diff)}); "
                                 "resume it with the same settings, or choose another --out "
                                 "(reproduce: --force restarts it)")
        load_weights(model, payload["state_dict"], str(last))
        opt.load_state_dict(payload["optimizer"])
        sched.load_state_dict(payload["scheduler"])
        start = int(payload["epoch"])
        torch.set_rng_state(payload["torch_rng"])

    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(n_scans)
        _set_batchnorm_mode(stage, cfg, model)
        sums: dict[str, float] = {}
        t0 = time.time()
        batches = epoch_batches(order, cfg.batch_size, rank, world_size)
        bar = tqdm(batches, desc=f"{cfg.stage} {epoch + 1}/{cfg.epochs}", leave=False,
                   disable=rank > 0 or None)
        for idx in bar:
            points, y, syn, batch = collate([
                make_sample(data[int(i)], split, cfg, rng, labels.get(int(i)), known)
                for i in idx])
            subset = point_sample(len(points), cfg.point_fraction, rng)
            if subset is not None:
                y, syn = y[subset], syn[subset]
                subset = subset.to(cfg.runtime.device)
            points, y, batch = (t.to(cfg.runtime.device) for t in (points, y, batch))
            out_h = net(points, batch, len(idx), subset)
            loss, parts = stage_loss(stage, cfg, model, teacher, out_h, points, batch, y,
                                     syn.to(cfg.runtime.device), len(idx), weight, subset)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix(loss=f"{parts['loss']:.3f}")
        if rank > 0:
            continue  # rank 0 logs and checkpoints; the weights are the same on every rank
        means = {k: v / max(len(batches), 1) for k, v in sums.items()}
        line = {"epoch": epoch + 1, "seconds": round(time.time() - t0, 2),
                **{k: round(v, 5) for k, v in means.items()}}
        tqdm.write(f"[{cfg.stage}] epoch {epoch + 1}/{cfg.epochs} " +
                   " ".join(f"{k}={v}" for k, v in line.items() if k != "epoch") +
                   f" ({out})")  # which run: reproduce trains two side by side
        with open(out / "train_log.jsonl", "a") as fh:
            fh.write(json.dumps(line) + "\n")
        state = {**meta, "epoch": epoch + 1, "optimizer": opt.state_dict(),
                 "scheduler": sched.state_dict(), "torch_rng": torch.get_rng_state()}
        # last.pt first: a kill between the two writes still leaves the newest epoch resumable
        save_checkpoint(last, model, split, cfg.stage, state)
        if cfg.runtime.keep_epochs:
            save_checkpoint(out / f"epoch_{epoch + 1:02d}.pt", model, split, cfg.stage, state)

    if rank == 0:
        if stage.batchnorm == "precise" and cfg.precise_bn:
            recompute_batchnorm_statistics(model, data, n_scans, cfg.runtime.device)
        save_checkpoint(final, model, split, cfg.stage, {**meta, "epoch": cfg.epochs})
        write_json_atomic(out / "train_config.json", cfg.to_dict())
        write_json_atomic(out / runs.RUN_INPUTS, inputs)  # last: it marks the run finished
    if world_size > 1:  # no rank returns before model.pt exists
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return final


def train_closed(**kwargs) -> Path:
    """M_c (Eq. 1): ``train_closed(data=..., out=..., world='kitti', epochs=...)``."""
    return train(TrainConfig.from_dict({"stage": "closed", **kwargs}))


def train_open(**kwargs) -> Path:
    """M_c -> M_o with L_cal + λ_syn L_syn (Eq. 8): ``train_open(init=M_c path, ...)``."""
    return train(TrainConfig.from_dict({"stage": "open", **kwargs}))


def train_incremental(**kwargs) -> Path:
    """M_o -> M_i (Sec. 4.3): ``train_incremental(init=M_o path, step=1, method='real')``."""
    return train(TrainConfig.from_dict({"stage": "incremental", **kwargs}))


def train_upper(**kwargs) -> Path:
    """The upper bound of Tab. 1: all labels, novel included."""
    return train(TrainConfig.from_dict({"stage": "upper", **kwargs}))
