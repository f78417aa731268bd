"""Inference-only models: every BatchNorm folded into the convolution or linear layer before it.

In eval mode a BatchNorm is a fixed per-channel affine map, so it can be merged into
the weights and bias of the layer that feeds it (``y = a * (W x + b) + c``). The folded
model computes the same function with one pass over each activation less; it cannot
be trained (no BatchNorm statistics any more) and is never saved as a checkpoint.
"""

from __future__ import annotations

import copy

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval, fuse_linear_bn_eval

_PAIRS = ((nn.Conv2d, nn.BatchNorm2d, fuse_conv_bn_eval),
          (nn.Linear, nn.BatchNorm1d, fuse_linear_bn_eval))


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """An eval-mode copy of ``model`` with each (layer, BatchNorm) pair of a
    ``nn.Sequential`` merged into one layer; ``model`` itself is left unchanged."""
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if not isinstance(module, nn.Sequential):
            continue
        children = list(module.named_children())
        for (name, layer), (bn_name, bn) in zip(children, children[1:], strict=False):
            for layer_type, bn_type, fuse in _PAIRS:
                if isinstance(layer, layer_type) and isinstance(bn, bn_type):
                    setattr(module, name, fuse(layer, bn))
                    setattr(module, bn_name, nn.Identity())
    return folded
