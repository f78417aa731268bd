"""RealNet = backbone f + REAL head, its config, and safe, strict checkpoints.

Checkpoints record the model config, the class split, the stage and the
training config. They are loaded with ``torch.load(weights_only=True)``, so a
checkpoint can never run code, and loaded strictly: a checkpoint of another
shape (other r, other class count, other backbone) is refused with a message
that names the field, where the reference code silently dropped the RC head.
"""

from __future__ import annotations

import pickle
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from real_mini.data.formats import atomic_path
from real_mini.data.taxonomy import Split
from real_mini.errors import CheckpointError, ConfigError
from real_mini.model.backbone import BACKBONES
from real_mini.model.head import HeadOutput, RealHead

CHECKPOINT_FORMAT = "real-mini-checkpoint/1"


@dataclass
class ModelConfig:
    num_classes: int  # C: normal classifiers (old classes; all classes for the upper bound)
    num_redundant: int = 3  # r: redundancy classifiers (0 for the closed-set model)
    num_promoted: int = 0  # n: RCs promoted to novel classes (Eq. 3)
    backbone: str = "range_resunet"
    height: int = 64
    width: int = 512
    fov_up: float = 3.0
    fov_down: float = -25.0
    widths: tuple[int, ...] = (16, 32, 64, 128)
    feat_dim: int = 64
    dropout: float = 0.2

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ConfigError(f"model.backbone {self.backbone!r} unknown; use {sorted(BACKBONES)}")
        self.widths = tuple(self.widths)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"model config has unknown keys {sorted(unknown)}")
        return cls(**d)


class RealNet(nn.Module):
    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = BACKBONES[config.backbone](
            height=config.height, width=config.width, fov_up=config.fov_up,
            fov_down=config.fov_down, widths=config.widths, out_dim=config.feat_dim,
            dropout=config.dropout,
        )
        self.head = RealHead(config.feat_dim, config.num_classes, config.num_redundant,
                             config.num_promoted)

    def forward(self, points: torch.Tensor, batch: torch.Tensor, batch_size: int,
                subset: torch.Tensor | None = None) -> HeadOutput:
        """The head's logits of the points ``subset`` indexes (every point when None)."""
        return self.head(self.backbone(points, batch, batch_size, subset))

    @torch.no_grad()
    def forward_scan(self, points: np.ndarray, device: str = "cpu"
                     ) -> tuple[HeadOutput, torch.Tensor, torch.Tensor]:
        """One scan's (N, 4) points through the model in eval mode: (output, points, batch)."""
        self.eval()
        pts = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)).to(device)
        batch = torch.zeros(len(pts), dtype=torch.long, device=device)
        return self(pts, batch, 1), pts, batch

    @torch.no_grad()
    def dropout_samples(self, points: torch.Tensor, batch: torch.Tensor, n: int
                        ) -> list[HeadOutput]:
        """``n`` outputs of one scan with the bottleneck dropout on (MC-Dropout), everything
        else in eval mode. The encoder, which has no dropout, runs once."""
        self.eval()
        enc = self.backbone.encode(points, batch, 1)
        self.backbone.bottleneck_dropout.train()
        try:
            return [self.head(self.backbone.decode(enc)) for _ in range(n)]
        finally:
            self.eval()

    def predict_closed(self, out: HeadOutput) -> torch.Tensor:
        """Eq. 9 / Eq. 14: the closed-set class in model ids (closed column c is id c + 1)."""
        return self.logits_closed(out).argmax(1) + 1

    def promote(self, n: int) -> None:
        self.head.promote(n)
        self.config.num_promoted = n

    def logits_open(self, out: HeadOutput) -> torch.Tensor:
        return self.head.logits_open(out)

    def logits_closed(self, out: HeadOutput) -> torch.Tensor:
        return self.head.logits_closed(out)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def save_checkpoint(
    path: str | Path, model: RealNet, split: Split, stage: str, extra: dict | None = None
) -> Path:
    """Atomically write weights + everything needed to rebuild and trust them."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": asdict(model.config),
        "split": split.to_dict(),
        "stage": stage,
        "state_dict": model.state_dict(),
        **(extra or {}),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint's payload without ever executing code from it."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found; train it with `real-mini train`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise CheckpointError(
            f"{path}: refused: the file holds objects other than tensors and plain data "
            f"(it could run code when loaded): {str(e).splitlines()[0]}"
        ) from e
    except Exception as e:  # torch raises many types on garbage: KeyError, EOFError, ...
        raise CheckpointError(f"{path}: corrupted or truncated checkpoint ({e})") from e
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a real-mini checkpoint (format {CHECKPOINT_FORMAT})")
    return payload


def load_checkpoint(
    path: str | Path, split: Split | None = None, stage: str | None = None
) -> tuple[RealNet, dict]:
    """Rebuild the model a checkpoint describes and load its weights strictly."""
    payload = read_checkpoint(path)
    try:
        config = ModelConfig.from_dict(payload["model_config"])
    except (ConfigError, TypeError) as e:
        raise CheckpointError(f"{path}: bad model config ({e})") from e
    if split is not None and payload["split"] != split.to_dict():
        raise CheckpointError(
            f"{path}: trained on split {payload['split']}, not {split.to_dict()}; "
            "use a checkpoint of this world / split"
        )
    if stage is not None and payload["stage"] != stage:
        raise CheckpointError(f"{path}: a {payload['stage']!r} checkpoint, expected {stage!r}")
    model = RealNet(config)
    load_weights(model, payload["state_dict"], str(path))
    return model, payload


def load_weights(model: RealNet, state_dict: dict, source: str) -> None:
    """Strict load; shape mismatches name the part (e.g. the RC head) and both sizes."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    if missing or unexpected:
        raise CheckpointError(
            f"{source}: weights do not fit the model (missing {missing[:4]}, unexpected "
            f"{unexpected[:4]}); a closed-set checkpoint has no RC head: pass it as the "
            "--init of an open-set stage instead"
        )
    for k, v in state_dict.items():
        if v.shape != own[k].shape:
            part = "redundancy classifiers (r)" if "redundant" in k else (
                "normal classifiers (class count)" if "normal" in k else "backbone")
            raise CheckpointError(
                f"{source}: {k} has shape {tuple(v.shape)}, the model expects "
                f"{tuple(own[k].shape)}: the {part} differ"
            )
    model.load_state_dict(state_dict, strict=True)
