"""Backbones f (paper Sec. 4.1): point cloud -> one feature vector per input point.

Every backbone takes ``(points (N, 4), batch (N,), batch_size)`` and returns
``(N, out_dim)`` features; the REAL head does not care which one produced them.
Register a new backbone in :data:`BACKBONES`.

``RangeUNet`` is a compact range-image U-Net in the SalsaNext / RangeNet++
family: points are averaged into a H x W spherical image, a 4-level U-Net
encodes it, and each point's pixel feature is fused with the point's own
features (including its depth relative to its pixel), so points that share a
pixel across a depth edge can still be told apart. Dropout in the bottleneck
makes MC-Dropout usable as a baseline.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from real_mini.model.projection import point_features, project, scatter_mean_image


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.LeakyReLU(0.1, inplace=True),
    )


class RangeUNet(nn.Module):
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
        in_ch = 6  # 5 mean point features + occupancy
        self.stem = nn.Sequential(_conv(in_ch, widths[0]), _conv(widths[0], widths[0]))
        self.down = nn.ModuleList(
            nn.Sequential(_conv(widths[i], widths[i + 1], stride=2),
                          _conv(widths[i + 1], widths[i + 1]))
            for i in range(len(widths) - 1)
        )
        self.bottleneck_dropout = nn.Dropout2d(dropout)
        self.up = nn.ModuleList(
            nn.Sequential(_conv(widths[i + 1] + widths[i], widths[i]), _conv(widths[i], widths[i]))
            for i in reversed(range(len(widths) - 1))
        )
        point_in = 6  # 5 point features + depth relative to the pixel mean
        self.point_mlp = nn.Sequential(nn.Linear(point_in, 32), nn.BatchNorm1d(32), nn.ReLU(True))
        # no per-point dropout: drawing a mask for every point of every scan cost a
        # quarter of the training step (profiled); the bottleneck dropout is enough
        # for MC-Dropout.
        self.fuse = nn.Sequential(
            nn.Linear(widths[0] + 32, out_dim), nn.BatchNorm1d(out_dim), nn.ReLU(True),
        )

    def forward(self, points: torch.Tensor, batch: torch.Tensor, batch_size: int) -> torch.Tensor:
        row, col, rng = project(points[:, :3], self.height, self.width, self.fov_up, self.fov_down)
        feats = point_features(points, rng)
        img = scatter_mean_image(feats, batch, row, col, batch_size, self.height, self.width)
        skips = [self.stem(img)]
        for block in self.down:
            skips.append(block(skips[-1]))
        x = self.bottleneck_dropout(skips.pop())
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
            x = block(torch.cat([x, skip], dim=1))
        # index_select, not advanced indexing: its backward (index_add) is deterministic on
        # CPU, while that of x[batch, row, col] (index_put with accumulate) is not.
        flat = (batch * self.height + row) * self.width + col
        pix = x.permute(0, 2, 3, 1).reshape(-1, x.shape[1]).index_select(0, flat)
        rel_depth = feats[:, 4:5] - img[:, 4].reshape(-1).index_select(0, flat)[:, None]
        pts = self.point_mlp(torch.cat([feats, rel_depth], dim=1))
        return self.fuse(torch.cat([pix, pts], dim=1))


BACKBONES = {"range_unet": RangeUNet}
