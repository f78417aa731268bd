"""Backbones f (paper Sec. 4.1): point cloud -> one feature vector per input point.

Every backbone takes ``(points (N, 4), batch (N,), batch_size, subset)`` and
returns features of the points ``subset`` indexes (all N when it is None); the
REAL head does not care which one produced them. Its forward is
``decode(encode(...))``, split at the bottleneck dropout, so MC-Dropout draws its
samples from one encoder pass. Register a new backbone in :data:`BACKBONES`.

Both backbones are compact range-image U-Nets in the SalsaNext / RangeNet++
family: points are averaged into a H x W spherical image, a 4-level U-Net
encodes it, and each point's pixel feature is fused with the point's own
features (including its depth relative to its pixel), so points that share a
pixel across a depth edge can still be told apart. Dropout in the bottleneck
makes MC-Dropout usable as a baseline.

* ``range_resunet`` (the default): residual blocks, and yaw-invariant inputs
  (:func:`~real_mini.model.projection.surface_features`: height, remission,
  range, normal and incidence instead of x and y), which learn several times
  faster per CPU second (``benchmarks/README.md``, learning curve);
* ``range_unet``: plain conv blocks on x, y, z, remission and range, the
  backbone of the checkpoints shipped before it, kept so they load and as the
  reference of the learning-curve benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from real_mini.model.projection import (
    point_features,
    project,
    scatter_mean_image,
    surface_features,
)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.LeakyReLU(0.1, inplace=True),
    )


def _plain(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(_conv(cin, cout, stride), _conv(cout, cout))


class ResBlock(nn.Module):
    """Two 3x3 convolutions with an identity (or 1x1) shortcut, as in ResNet / SalsaNext."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.body = nn.Sequential(
            _conv(cin, cout, stride),
            nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout),
        )
        self.shortcut = nn.Identity() if cin == cout and stride == 1 else nn.Sequential(
            nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(self.body(x) + self.shortcut(x), 0.1)


@dataclass
class Encoded:
    """What :meth:`RangeUNet.encode` hands to :meth:`RangeUNet.decode`."""

    skips: list[torch.Tensor]  # the stem's and each level's output, the bottleneck last
    flat: torch.Tensor  # (n,) each point's flat pixel index (b * H + row) * W + col
    point: torch.Tensor  # (n, 32) the per-point branch


def gather_pixels(image: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
    """(n, C) channels of a (B, C, H, W) image at the flat pixel indices ``flat``
    (``(b * H + row) * W + col``).

    The gather runs along the pixels of a channel-major (C, B*H*W) view: the rows of a
    (B*H*W, C) permuted view are strided, and gathering them is several times slower
    (docs/decisions.md, "evaluation cost"). index_select, not advanced indexing: its backward
    (index_add) is deterministic on CPU, while that of ``image[b, :, row, col]``
    (index_put with accumulate) is not.
    """
    channels = image.shape[1]
    return image.transpose(0, 1).reshape(channels, -1).index_select(1, flat).t()


class RangeUNet(nn.Module):
    residual = False

    def __init__(
        self,
        height: int,
        width: int,
        fov_up: float,
        fov_down: float,
        widths: tuple[int, ...] = (16, 32, 64, 128),
        out_dim: int = 64,
        dropout: float = 0.2,
    ) -> None:
        super().__init__()
        self.height, self.width, self.fov_up, self.fov_down = height, width, fov_up, fov_down
        self.out_dim = out_dim
        block = ResBlock if self.residual else _plain  # a level's downsampling block
        refine = ResBlock if self.residual else _conv  # what follows the stem / an up-merge
        in_ch = 6  # 5 mean point features (or 5 surface features) + occupancy
        self.stem = nn.Sequential(_conv(in_ch, widths[0]), refine(widths[0], widths[0]))
        self.down = nn.ModuleList(block(widths[i], widths[i + 1], stride=2)
                                  for i in range(len(widths) - 1))
        self.bottleneck_dropout = nn.Dropout2d(dropout)
        self.up = nn.ModuleList(
            nn.Sequential(_conv(widths[i + 1] + widths[i], widths[i]),
                          refine(widths[i], widths[i]))
            for i in reversed(range(len(widths) - 1))
        )
        point_in = 6  # 5 point features + depth relative to the pixel mean
        self.point_mlp = nn.Sequential(nn.Linear(point_in, 32), nn.BatchNorm1d(32), nn.ReLU(True))
        # no per-point dropout: drawing a mask for every point of every scan cost a
        # quarter of the training step; the bottleneck dropout is enough for MC-Dropout.
        self.fuse = nn.Sequential(
            nn.Linear(widths[0] + 32, out_dim), nn.BatchNorm1d(out_dim), nn.ReLU(True),
        )

    def image(self, feats: torch.Tensor, batch: torch.Tensor, row: torch.Tensor,
              col: torch.Tensor, batch_size: int) -> torch.Tensor:
        """The network's input image: per-pixel means of the point features + occupancy."""
        return scatter_mean_image(feats, batch, row, col, batch_size, self.height, self.width)

    def point_inputs(self, feats: torch.Tensor, pixel: torch.Tensor) -> torch.Tensor:
        """(n, 6) inputs of the per-point MLP: the point's features and its depth relative to
        its pixel (``pixel``: the input image's channels at each point's pixel)."""
        return torch.cat([feats, feats[:, 4:5] - pixel[:, 4:5]], dim=1)

    def encode(self, points: torch.Tensor, batch: torch.Tensor, batch_size: int,
               subset: torch.Tensor | None = None) -> Encoded:
        """Everything before the bottleneck dropout: the encoder's skips and the per-point
        branch, of the points ``subset`` indexes (all when None)."""
        row, col, rng = project(points[:, :3], self.height, self.width, self.fov_up, self.fov_down)
        feats = point_features(points, rng)
        img = self.image(feats, batch, row, col, batch_size)
        skips = [self.stem(img)]
        for block in self.down:
            skips.append(block(skips[-1]))
        flat = (batch * self.height + row) * self.width + col
        if subset is not None:  # training on a sample of the points: the image saw them all
            flat, feats = flat.index_select(0, subset), feats.index_select(0, subset)
        point = self.point_mlp(self.point_inputs(feats, gather_pixels(img, flat)))
        return Encoded(skips, flat, point)

    def decode(self, enc: Encoded) -> torch.Tensor:
        """From the bottleneck dropout on: the decoder, and each point's pixel feature fused
        with its own branch."""
        skips = list(enc.skips)
        x = self.bottleneck_dropout(skips.pop())
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
            x = block(torch.cat([x, skip], dim=1))
        return self.fuse_point(gather_pixels(x, enc.flat), enc.point)

    def fuse_point(self, pixel: torch.Tensor, point: torch.Tensor) -> torch.Tensor:
        """:attr:`fuse` of ``[pixel, point]``. Outside training its linear layer runs as two
        products summed in place: the same function without the (n, 48) concatenation and
        its strided copy of the gathered pixels, about 5 ms of a scan's 100
        (benchmarks/README.md, "Model")."""
        if self.training:
            return self.fuse(torch.cat([pixel, point], dim=1))
        linear, c = self.fuse[0], pixel.shape[1]
        out = torch.addmm(linear.bias, pixel, linear.weight[:, :c].t())
        return self.fuse[1:](out.addmm_(point, linear.weight[:, c:].t()))

    def forward(self, points: torch.Tensor, batch: torch.Tensor, batch_size: int,
                subset: torch.Tensor | None = None) -> torch.Tensor:
        return self.decode(self.encode(points, batch, batch_size, subset))


class RangeResUNet(RangeUNet):
    """:class:`RangeUNet` with residual blocks on the yaw-invariant surface features."""

    residual = True

    def image(self, feats: torch.Tensor, batch: torch.Tensor, row: torch.Tensor,
              col: torch.Tensor, batch_size: int) -> torch.Tensor:
        return surface_features(super().image(feats, batch, row, col, batch_size))

    def point_inputs(self, feats: torch.Tensor, pixel: torch.Tensor) -> torch.Tensor:
        """z, remission, range, the depth relative to the pixel, and the pixel's normal and
        incidence: the point's own yaw-invariant geometry."""
        return torch.cat([feats[:, 2:5], feats[:, 4:5] - pixel[:, 2:3], pixel[:, 3:5]], dim=1)


BACKBONES = {"range_resunet": RangeResUNet, "range_unet": RangeUNet}
