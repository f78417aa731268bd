"""The REAL head (paper Sec. 4.1): normal classifiers g_nm and redundancy classifiers g_re.

Both are linear layers on the same per-point features f(P). The output layout
is the model-id space of :mod:`real_mini.data.taxonomy`:

* Eq. 2 (open-set model M_o): ``[max_j g_re^j, g_nm^1..C]`` -> (N, 1 + C)
* Eq. 3 (after incremental learning, n RCs promoted):
  ``[max_{j>n} g_re^j, g_nm^1..C, g_re^1..n]`` -> (N, 1 + C + n)

So promoting RCs to new classes is one call, :meth:`RealHead.promote`, which
changes no weight: the old logits stay bit-identical and the promoted RC
starts from what it learned as an unknown detector. Like the reference code,
the unknown logit is the max over the remaining RCs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from real_mini.errors import ConfigError


@dataclass
class HeadOutput:
    normal: torch.Tensor  # (N, C) logits of the old classes
    redundant: torch.Tensor | None  # (N, r) logits of the RCs, None for r = 0


class RealHead(nn.Module):
    def __init__(self, in_dim: int, num_classes: int, num_redundant: int, num_promoted: int = 0):
        super().__init__()
        if num_promoted and num_promoted >= num_redundant:  # one RC must stay unknown
            raise ConfigError(f"cannot promote {num_promoted} of {num_redundant} RCs")
        self.normal = nn.Linear(in_dim, num_classes)
        self.redundant = nn.Linear(in_dim, num_redundant) if num_redundant > 0 else None
        self.num_promoted = num_promoted

    @property
    def num_redundant(self) -> int:
        return 0 if self.redundant is None else self.redundant.out_features

    def forward(self, features: torch.Tensor) -> HeadOutput:
        rc = None if self.redundant is None else self.redundant(features)
        return HeadOutput(self.normal(features), rc)

    def promote(self, n: int) -> None:
        """Eq. 3: RCs 1..n become the novel classes C+1..C+n; at least one RC stays unknown."""
        if not 0 <= n < max(self.num_redundant, 1):
            raise ConfigError(
                f"cannot promote {n} RCs: the head has r={self.num_redundant} and keeps at "
                "least one RC for the unknown; build the open-set model with a larger r"
            )
        self.num_promoted = n

    def logits_closed(self, out: HeadOutput) -> torch.Tensor:
        """Eq. 9 / Eq. 14: logits over the known classes, old then promoted novel."""
        if self.num_promoted == 0:
            return out.normal
        return torch.cat([out.normal, out.redundant[:, : self.num_promoted]], dim=1)

    def logits_open(self, out: HeadOutput) -> torch.Tensor:
        """Eq. 2 / Eq. 3: ``[unknown, old..., promoted...]`` in model-id order."""
        if out.redundant is None:
            raise ConfigError("a closed-set model (r=0) has no unknown logit; train --stage open")
        n = self.num_promoted
        unknown = out.redundant[:, n:].max(dim=1, keepdim=True).values
        return torch.cat([unknown, out.normal, out.redundant[:, :n]], dim=1)
