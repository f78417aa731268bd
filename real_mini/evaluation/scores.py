"""The unknown scores of Tab. 1, one registry entry each (higher = more likely unknown).

A score is a function of a model's output on one scan. Evaluation, the Tab. 1
table, the PR / ROC plots and the OSeg experiments iterate :data:`SCORES` in
registration order, so a new baseline is one :func:`register` call::

    register(UnknownScore("entropy", "Entropy", "closed",
                          lambda s: -(s.probs() * s.probs().log()).sum(1)))

``model`` says which model a score reads: ``closed`` (the closed-set M_c),
``open`` (M_o, with redundancy classifiers) or ``upper`` (the upper bound).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch.nn import functional as F

from real_mini.data.taxonomy import UNKNOWN
from real_mini.model.network import RealNet

MC_SAMPLES = 5
MC_SEED = 0  # the dropout masks of MC-Dropout: the same every run, so Tab. 1 is reproducible


@dataclass
class ScanOutput:
    """What a score may read: the model, its output on one scan, and that scan's input."""

    model: RealNet
    out: object  # the model's head output (RealNet.forward_scan)
    points: torch.Tensor
    batch: torch.Tensor
    num_old: int  # C: the upper bound's columns after C are novel

    def closed_logits(self) -> torch.Tensor:
        return self.model.logits_closed(self.out)

    def probs(self) -> torch.Tensor:
        """Softmax over the closed-set logits."""
        return F.softmax(self.closed_logits(), 1)


@dataclass(frozen=True)
class UnknownScore:
    name: str  # the key in results and on the command line
    display: str  # the row name of Tab. 1 and the plot legends
    model: str  # closed | open | upper
    fn: Callable[[ScanOutput], torch.Tensor]
    has_score: bool = True  # False: the closed-set row, which has no unknown score


SCORES: dict[str, UnknownScore] = {}


def register(score: UnknownScore) -> UnknownScore:
    """Add a score to :data:`SCORES` (a name may be registered once)."""
    if score.name in SCORES:
        raise ValueError(f"an unknown score named {score.name!r} is already registered")
    if score.model not in ("closed", "open", "upper"):
        raise ValueError(f"score {score.name!r}: model must be closed, open or upper")
    SCORES[score.name] = score
    return score


def names_for(model: str) -> list[str]:
    """The registered scores that read ``model`` (closed | open | upper), in order."""
    return [n for n, s in SCORES.items() if s.model == model]


def _msp(s: ScanOutput) -> torch.Tensor:
    """1 - max softmax of the closed-set logits (Hendrycks & Gimpel)."""
    return 1.0 - s.probs().max(1).values


def _mc_dropout(s: ScanOutput) -> torch.Tensor:
    """Mean over classes of the variance of the softmax over 5 dropout samples (as the
    reference code); a forked random stream leaves the caller's state alone."""
    model = s.model
    with torch.random.fork_rng(devices=[s.points.device] if s.points.is_cuda else []):
        torch.manual_seed(MC_SEED)
        probs = torch.stack([F.softmax(model.logits_closed(out), 1)
                             for out in model.dropout_samples(s.points, s.batch, MC_SAMPLES)])
    # two passes, not Tensor.var, whose kernel is far slower on a (5, N, C) stack
    # (docs/decisions.md, "evaluation cost")
    return ((probs - probs.mean(0)) ** 2).mean(0).mean(1)


register(UnknownScore("closed", "Closed-set", "closed", _msp, has_score=False))
register(UnknownScore("upper", "Upper bound", "upper",
                      lambda s: s.probs()[:, s.num_old:].sum(1)))
register(UnknownScore("msp", "MSP", "closed", _msp))
register(UnknownScore("maxlogit", "MaxLogit", "closed",
                      lambda s: -s.closed_logits().max(1).values))
register(UnknownScore("mcdropout", "MC-Dropout", "closed", _mc_dropout))
# REAL: the unknown channel's softmax over [unknown, old logits] (Eq. 2), as the authors
register(UnknownScore("real", "REAL", "open",
                      lambda s: F.softmax(s.model.logits_open(s.out), 1)[:, UNKNOWN]))
