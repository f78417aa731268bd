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
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.formats import write_json_atomic
from real_mini.data.labels import labels_fingerprint, load_labels
from real_mini.data.taxonomy import IGNORE, Split
from real_mini.errors import ConfigError, FormatError, ResumeMismatch
from real_mini.model.network import (
    SENSOR_GEOMETRY,
    ModelConfig,
    RealNet,
    load_checkpoint,
    load_weights,
    read_checkpoint,
    save_checkpoint,
)
from real_mini.training import runs
from real_mini.training.config import TrainConfig
from real_mini.training.incremental import (
    calibration_offsets,
    freeze_for_feature_extraction,
    lwf_loss,
    pseudo_labels,
)
from real_mini.training.losses import class_weights, closed_loss, oseg_loss
from real_mini.training.synthesis import synthesize_unknowns


def _calibrates(cfg: TrainConfig, known: int) -> bool:
    """Whether the pseudo labels of a teacher that knows ``known`` novel classes get
    val-fitted offsets."""
    return cfg.calibrate_il_teacher and known > 0


def _wants_val(cfg: TrainConfig, known: int) -> bool:
    """Whether an IL run of ``cfg`` from a teacher that knows ``known`` novel classes reads
    the val split (λ_th of the unknown filter, or the offsets of a calibrated teacher)."""
    if cfg.stage != "incremental" or cfg.method != "real":
        return False
    return cfg.pseudo_unknown_filter or _calibrates(cfg, known)


def _split_for(cfg: TrainConfig) -> Split:
    from real_mini.data.taxonomy import get_split

    return get_split(cfg.world)


def build_model(
    cfg: TrainConfig, split: Split, data_format: str
) -> tuple[RealNet, RealNet | None]:
    """The stage's model and, for incremental learning, the frozen previous model."""
    geometry = SENSOR_GEOMETRY["kitti" if data_format == "semantickitti" else data_format]
    base = dict(geometry, **cfg.model)
    if cfg.stage == "closed":
        return RealNet(ModelConfig(num_classes=split.num_old, num_redundant=0, **base)), None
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
    if not known < cfg.step <= len(split.novel):
        raise ConfigError(f"--step {cfg.step}: {cfg.init} already knows {known} novel classes; "
                          f"choose a step in {known + 1}..{len(split.novel)}")
    model = RealNet(dataclasses.replace(teacher.config))
    load_weights(model, teacher.state_dict(), str(cfg.init))
    model.promote(cfg.step)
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
    if labels is None:
        if cfg.stage == "incremental":
            labels = model_labels(scan, split, "incremental", step=cfg.step, known=known)
        else:
            labels = model_labels(scan, split, "upper" if cfg.stage == "upper" else "closed")
    points = scan.points
    syn = np.zeros(len(labels), bool)
    synthesize = cfg.stage == "open" or (cfg.stage == "incremental" and cfg.method == "real"
                                         and (cfg.step < len(split.novel) or cfg.syn_at_last_step))
    if synthesize and cfg.synthesis != "none" and scan.instance is not None:
        ids = split.model_ids(split.k_syn)
        res = synthesize_unknowns(
            points, labels, scan.instance, ids, rng,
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


def stage_loss(cfg: TrainConfig, model: RealNet, teacher: RealNet | None, out_h, points,
               batch, labels, syn, batch_size: int, weight: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, dict]:
    """The loss of each stage and IL method (Eq. 8 / Eq. 11, CE, or CE + distillation)."""
    if cfg.stage == "open" or (cfg.stage == "incremental" and cfg.method == "real"):
        logits = model.logits_open(out_h)
        return oseg_loss(logits, labels, syn, cfg.lambda_cal, cfg.lambda_syn, weight,
                         cfg.lovasz)
    closed = model.logits_closed(out_h)
    loss, parts = closed_loss(closed, labels, weight, cfg.lovasz)
    if cfg.stage == "incremental" and cfg.method == "lwf":
        with torch.no_grad():
            old = teacher.logits_closed(teacher(points, batch, batch_size))
        kd = lwf_loss(closed[:, : old.shape[1]], old, cfg.lwf_temperature)
        loss = loss + cfg.lwf_weight * kd
        parts = {**parts, "loss": loss.item(), "ce": parts.get("ce", parts["loss"]),
                 "kd": kd.item()}
    return loss, parts


def open_val(cfg: TrainConfig) -> tuple[LidarDataset | None, str]:
    """The labelled val split of ``cfg.data`` and "", or None and why it cannot be read."""
    try:
        return open_dataset(cfg.data, "val"), ""
    except (ConfigError, FormatError) as e:
        return None, str(e)


def teacher_threshold(teacher: RealNet, cfg: TrainConfig, split: Split) -> float | None:
    """The previous model's λ_th (Eq. 10) on the val split, for its pseudo labels; None
    (every point gets its closed-set label) when the data set has no labelled val split."""
    from real_mini.evaluation.evaluate import pick_model_threshold

    val, why = open_val(cfg)
    if val is None:
        tqdm.write(f"[incremental] no val split ({why}): pseudo labels without the unknown "
                   "filter")
        return None
    return pick_model_threshold(teacher, val, split, cfg.device)


def pseudo_logit_shift(teacher: RealNet, cfg: TrainConfig) -> torch.Tensor | None:
    """What is added to the teacher's closed-set logits before they become pseudo labels:
    val-fitted offsets for a teacher that is itself an IL model (``calibrate_il_teacher``),
    or None."""
    if not _calibrates(cfg, teacher.config.num_promoted):  # M_o has promoted no RC yet
        return None
    val, why = open_val(cfg)
    if val is None:
        tqdm.write(f"[incremental] no val split ({why}): pseudo labels of the IL teacher not "
                   "calibrated")
        return None
    return calibration_offsets(teacher, val, _split_for(cfg), cfg.device)


def broadcast_from_rank0(value: torch.Tensor | None, device: str) -> torch.Tensor | None:
    """``value`` as rank 0 computed it, on every rank of a ``torchrun`` launch.

    Fitted from a forward pass: on CUDA two ranks may land a grid step apart, and
    their pseudo labels would then disagree. Every rank must agree on None.
    """
    import torch.distributed as dist

    if value is None or not dist.is_available() or not dist.is_initialized():
        return value
    t = value.to(device).contiguous()
    dist.broadcast(t, 0)
    return t.cpu()


def _given_labels(cfg: TrainConfig, data: LidarDataset, n_scans: int
                  ) -> tuple[dict[int, np.ndarray], str | None]:
    """The ``novel_labels`` file of an incremental step, by scan index (empty without one),
    and the digest of the labels read (``labels_fingerprint``; None without a file)."""
    if not cfg.novel_labels:
        return {}, None
    table = load_labels(cfg.novel_labels)
    out = {}
    for i in range(n_scans):
        name = data.names()[i]
        if name not in table:
            raise ConfigError(f"{cfg.novel_labels}: no labels for scan {name!r}")
        if len(table[name]) != len(data[i]):
            raise ConfigError(f"{cfg.novel_labels}: scan {name!r} has {len(data[i])} points, "
                              f"the file gives {len(table[name])} labels")
        out[i] = table[name]
    return out, labels_fingerprint(table)


def distributed_setup(device: str) -> tuple[int, int]:
    """(rank, world size); joins the process group when launched by ``torchrun``.

    gloo on CPU (tested with 2 processes), NCCL on CUDA devices.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return dist.get_rank(), world_size


def pseudo_label_quality(scans, labels: list[np.ndarray], split: Split, step: int) -> dict:
    """How much of each scan the pseudo labels cover, and how often they are right."""
    covered = correct = total = 0
    for scan, lab in zip(scans, labels, strict=True):
        truth = model_labels(scan, split, "eval", step=step)
        valid = truth > 0
        total += int(valid.sum())
        has = valid & (lab != IGNORE)
        covered += int(has.sum())
        correct += int((lab[has] == truth[has]).sum())
    return {"coverage": round(covered / max(total, 1), 4),
            "accuracy": round(correct / max(covered, 1), 4)}


def keep_batchnorm_statistics(model: torch.nn.Module) -> None:
    """Normalise with the running statistics of the init model, in training as at test.

    With one scan per batch the running statistics are an average over the last
    few scans only: measured on the nuScenes world, the val road IoU of M_o
    swung between 68 and 94 from one epoch to the next, and one epoch of
    fine-tuning with ground-truth labels took it from 93 to 9 (recomputing the
    statistics on the train split brought it back to 84). The affine weights
    still learn; only the statistics stay put.
    """
    for m in model.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.eval()


@torch.no_grad()
def recompute_batchnorm_statistics(model: RealNet, data: LidarDataset, n_scans: int,
                                   device: str = "cpu") -> None:
    """Precise BatchNorm (Wu & Johnson, "Rethinking 'Batch' in BatchNorm", 2021): replace the
    running statistics by their plain average over one pass of the train scans.

    At one scan per batch the momentum average is dominated by the last few
    scans of the last epoch. Measured on the nuScenes world (M_c, Lovász, 32
    epochs, 40-scan val split): mIoU_old 38.1 with the running statistics,
    39.5 with the recomputed ones. The weights do not change. The pass runs in
    training mode, dropout included, as the statistics were collected in training.
    """
    layers = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not layers:
        return
    momenta = [m.momentum for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # None: cumulative average over every batch seen
    was_training = model.training
    model.train()
    for i in range(n_scans):
        pts = torch.from_numpy(np.ascontiguousarray(data[i].points, dtype=np.float32)).to(device)
        model(pts, torch.zeros(len(pts), dtype=torch.long, device=device), 1)
    for m, momentum in zip(layers, momenta, strict=True):
        m.momentum = momentum
    model.train(was_training)


def train(cfg: TrainConfig, dataset: LidarDataset | None = None) -> Path:
    """Run one stage; returns the path of the final checkpoint ``<out>/model.pt``."""
    out = Path(cfg.out)
    final = out / "model.pt"
    if (final.exists() or (out / "last.pt").exists()) and not cfg.resume:
        raise ConfigError(
            f"{out} already holds a run; choose another --out, or --resume to continue it"
        )
    rank, world_size = distributed_setup(cfg.device)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    split = _split_for(cfg)
    data = dataset if dataset is not None else open_dataset(cfg.data, "train")
    n_scans = len(data) if cfg.max_scans is None else min(cfg.max_scans, len(data))
    model, teacher = build_model(cfg, split, data.format)
    model.to(cfg.device)
    known = teacher.config.num_promoted if teacher is not None else 0
    params = list(model.parameters())
    if cfg.stage == "incremental" and cfg.method == "feature":
        params = freeze_for_feature_extraction(model, list(range(known, cfg.step)))
    net = model
    if world_size > 1:  # DDP averages the gradients; every rank holds the same weights
        net = torch.nn.parallel.DistributedDataParallel(model)
    lr = cfg.lr if cfg.lr is not None else (2e-3 if cfg.stage in ("closed", "upper") else 1e-3)
    opt = torch.optim.Adam(params, lr=lr)
    # cosine decay in every stage: fine-tuning a converged M_c at a constant 1e-3 cost
    # 4.5 points of mIoU_old in 3 epochs (measured on the KITTI world)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    cached_labels: dict[int, np.ndarray] = {}
    meta_extra: dict = {}
    # the splits this run learns from, fingerprinted for reuse (None: wanted but unreadable)
    fingerprints: dict[str, str | None] = {"train": data.fingerprint()}
    given, digest = _given_labels(cfg, data, n_scans)
    if cfg.novel_labels:  # the open-world loop rewrites them each round
        fingerprints[runs.NOVEL_LABELS] = digest
    if teacher is not None:  # LwF runs it every step, REAL for its pseudo labels
        teacher.to(cfg.device)
    if cfg.stage == "incremental" and cfg.method == "real":
        th = teacher_threshold(teacher, cfg, split) if cfg.pseudo_unknown_filter else None
        meta_extra["teacher_threshold"] = th
        shift = broadcast_from_rank0(pseudo_logit_shift(teacher, cfg),
                                     cfg.device)
        meta_extra["pseudo_logit_shift"] = None if shift is None else shift.tolist()
        if _wants_val(cfg, known):  # None: unreadable, so a val split added later retrains it
            val, _ = open_val(cfg)
            fingerprints["val"] = None if val is None else val.fingerprint()
        for i in tqdm(range(n_scans), desc="pseudo labels", leave=False):
            cached_labels[i] = pseudo_labels(teacher, data[i], split, cfg.step, known,
                                             cfg.pseudo_threshold, cfg.device, given.get(i), th,
                                             shift)
        meta_extra["pseudo_label_quality"] = pseudo_label_quality(
            [data[i] for i in range(n_scans)], [cached_labels[i] for i in range(n_scans)],
            split, cfg.step)
        tqdm.write(f"[incremental] pseudo labels: {meta_extra['pseudo_label_quality']}")
    else:
        cached_labels.update(given)
    weight = None
    if cfg.class_weight_power > 0:
        num_ids = 1 + split.num_old + (len(split.novel) if cfg.stage == "upper" else 0) + (
            cfg.step if cfg.stage == "incremental" else 0)
        labels_all = [cached_labels[i] if i in cached_labels else
                      make_sample(data[i], split, dataclasses.replace(cfg, augment=False,
                                                                      synthesis="none"),
                                  np.random.default_rng(0), known=known)[1]
                      for i in range(n_scans)]
        weight = class_weights(labels_all, num_ids, cfg.class_weight_power).to(cfg.device)
    meta_extra["class_weights"] = None if weight is None else weight.cpu().tolist()
    start = 0
    last = out / "last.pt"
    if cfg.resume and rank == 0:
        for stale in out.glob(".*.tmp"):  # half-written files of a killed run, never trusted
            stale.unlink()
    inputs = runs.run_inputs(cfg, fingerprints)
    if cfg.resume and last.exists():
        payload = read_checkpoint(last)
        diff = runs.differences(payload.get("run_inputs"), cfg)
        if diff:  # a resumed schedule or BN mode would silently change half-way
            raise ResumeMismatch(f"{last} was started with other inputs ({'; '.join(diff)}); "
                                 "resume it with the same settings, or choose another --out "
                                 "(reproduce: --force restarts it)")
        load_weights(model, payload["state_dict"], str(last))
        opt.load_state_dict(payload["optimizer"])
        sched.load_state_dict(payload["scheduler"])
        start = int(payload["epoch"])
        torch.set_rng_state(payload["torch_rng"])
    log_path = out / "train_log.jsonl"
    meta = {"train_config": asdict(cfg), "num_parameters": model.num_parameters(),
            "run_inputs": inputs, "run_key": runs.run_key(inputs), **meta_extra}
    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(n_scans)
        model.train()
        if cfg.stage == "incremental" and cfg.method == "feature":
            model.backbone.eval()  # frozen f: batch-norm statistics stay those of M_o
        elif cfg.freeze_bn and cfg.stage in ("open", "incremental"):
            keep_batchnorm_statistics(model)
        sums: dict[str, float] = {}
        t0 = time.time()
        batches = [order[i : i + cfg.batch_size] for i in range(0, n_scans, cfg.batch_size)]
        if world_size > 1:  # equal shares, or the ranks would wait on each other forever
            batches = batches[: len(batches) - len(batches) % world_size][rank::world_size]
        bar = tqdm(batches, desc=f"{cfg.stage} {epoch + 1}/{cfg.epochs}", leave=False,
                   disable=rank > 0 or None)
        for idx in bar:
            points, labels, syn, batch = collate([
                make_sample(data[int(i)], split, cfg, rng, cached_labels.get(int(i)), known)
                for i in idx])
            points, labels, batch = (t.to(cfg.device) for t in (points, labels, batch))
            out_h = net(points, batch, len(idx))
            loss, parts = stage_loss(cfg, model, teacher, out_h, points, batch, labels,
                                     syn.to(cfg.device), len(idx), weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix(loss=f"{parts['loss']:.3f}")
        sched.step()
        if rank > 0:
            continue  # rank 0 logs and checkpoints; the weights are the same on every rank
        means = {k: v / max(len(batches), 1) for k, v in sums.items()}
        line = {"epoch": epoch + 1, "seconds": round(time.time() - t0, 2),
                **{k: round(v, 5) for k, v in means.items()}}
        tqdm.write(f"[{cfg.stage}] epoch {epoch + 1}/{cfg.epochs} " +
                   " ".join(f"{k}={v}" for k, v in line.items() if k != "epoch"))
        with open(log_path, "a") as fh:
            fh.write(json.dumps(line) + "\n")
        state = {**meta, "epoch": epoch + 1, "optimizer": opt.state_dict(),
                 "scheduler": sched.state_dict(),
                 "torch_rng": torch.get_rng_state()}
        # last.pt first: a kill between the two writes still leaves the newest epoch resumable
        save_checkpoint(last, model, split, cfg.stage, state)
        save_checkpoint(out / f"epoch_{epoch + 1:02d}.pt", model, split, cfg.stage, state)
    if rank == 0:
        if cfg.precise_bn and cfg.stage in ("closed", "upper"):
            recompute_batchnorm_statistics(model, data, n_scans, cfg.device)
        save_checkpoint(final, model, split, cfg.stage, {**meta, "epoch": cfg.epochs})
        write_json_atomic(out / "train_config.json", asdict(cfg))
        write_json_atomic(out / runs.RUN_INPUTS, inputs)  # last: it marks the run finished
    if world_size > 1:  # no rank returns before model.pt exists
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return final


def train_closed(**kwargs) -> Path:
    """M_c (Eq. 1): ``train_closed(data=..., out=..., world='kitti', epochs=...)``."""
    return train(TrainConfig(stage="closed", **kwargs))


def train_open(**kwargs) -> Path:
    """M_c -> M_o with L_cal + λ_syn L_syn (Eq. 8): ``train_open(init=M_c path, ...)``."""
    return train(TrainConfig(stage="open", **kwargs))


def train_incremental(**kwargs) -> Path:
    """M_o -> M_i (Sec. 4.3): ``train_incremental(init=M_o path, step=1, method='real')``."""
    return train(TrainConfig(stage="incremental", **kwargs))


def train_upper(**kwargs) -> Path:
    """The upper bound of Tab. 1: all labels, novel included."""
    return train(TrainConfig(stage="upper", **kwargs))
