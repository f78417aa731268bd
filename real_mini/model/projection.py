"""Spherical (range-image) projection of a spinning LiDAR scan (RangeNet++ style).

Every point gets a pixel (row from the elevation angle, column from the
azimuth). Several points can share a pixel; the backbone averages them into
the image and later gives each point its own feature again, so predictions
exist for EVERY input point, not only for the point that won a pixel.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

#: per-channel scale of the point features (x, y, z, remission, range):
#: brings street-scale values to about unit range.
FEATURE_SCALE = (50.0, 50.0, 5.0, 1.0, 50.0)


def project(
    xyz: torch.Tensor, height: int, width: int, fov_up: float, fov_down: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(row, col, range) of each point; rows outside the field of view are clamped."""
    rng = xyz.norm(dim=1).clamp_min(1e-3)
    pitch = torch.asin((xyz[:, 2] / rng).clamp(-1.0, 1.0))
    yaw = torch.atan2(xyz[:, 1], xyz[:, 0])
    up, down = math.radians(fov_up), math.radians(fov_down)
    row = ((up - pitch) / (up - down) * height).floor().clamp(0, height - 1).long()
    col = ((0.5 * (1.0 - yaw / math.pi)) * width).floor().clamp(0, width - 1).long()
    return row, col, rng


def point_features(points: torch.Tensor, rng: torch.Tensor) -> torch.Tensor:
    """(N, 5) normalised x, y, z, remission, range."""
    feats = torch.cat([points[:, :4], rng[:, None]], dim=1)
    return feats / feats.new_tensor(FEATURE_SCALE)


def scatter_mean_image(
    values: torch.Tensor, batch: torch.Tensor, row: torch.Tensor, col: torch.Tensor,
    batch_size: int, height: int, width: int,
) -> torch.Tensor:
    """(B, C+1, H, W): mean of ``values`` per pixel plus an occupancy channel."""
    flat = (batch * height + row) * width + col
    n_pix = batch_size * height * width
    channels = values.shape[1]
    summed = values.new_zeros(n_pix, channels).index_add_(0, flat, values)
    count = values.new_zeros(n_pix).index_add_(0, flat, torch.ones_like(flat, dtype=values.dtype))
    mean = summed / count.clamp_min(1.0)[:, None]
    img = torch.cat([mean, (count > 0).to(values.dtype)[:, None]], dim=1)
    return img.view(batch_size, height, width, channels + 1).permute(0, 3, 1, 2).contiguous()


def surface_features(img: torch.Tensor) -> torch.Tensor:
    """(B, 6, H, W) yaw-invariant image channels from a :func:`scatter_mean_image` image.

    z, remission, range (scaled as :data:`FEATURE_SCALE`), the up component of the
    surface normal, the incidence |n · ray| and occupancy. A yaw rotation of the scan
    only shifts the columns of these channels, while it changes x and y themselves:
    a convolution learns the street from them without first learning to ignore the
    heading (docs/decisions.md, "Backbone"). The normal is the cross product of the
    horizontal and vertical neighbour differences of the pixel's mean xyz; it is zero
    where a neighbour is empty.
    """
    xyz = img[:, 0:3] * img.new_tensor(FEATURE_SCALE[:3])[None, :, None, None]
    occ = img[:, -1:]
    du = F.pad(xyz[:, :, :, 2:] - xyz[:, :, :, :-2], (1, 1, 0, 0))
    dv = F.pad(xyz[:, :, 2:, :] - xyz[:, :, :-2, :], (0, 0, 1, 1))
    normal = torch.cross(du, dv, dim=1)
    # sqrt of the channel sum, not Tensor.norm(dim=1): on an NCHW image the norm kernel
    # took 6 ms, the sum 0.05 ms
    normal = normal / (normal * normal).sum(1, keepdim=True).sqrt().clamp_min(1e-6)
    both = (F.pad(occ[:, :, :, 2:] * occ[:, :, :, :-2], (1, 1, 0, 0))
            * F.pad(occ[:, :, 2:] * occ[:, :, :-2], (0, 0, 1, 1)) * occ)
    ray = xyz / (xyz * xyz).sum(1, keepdim=True).sqrt().clamp_min(1e-3)
    up = normal[:, 2:3].abs() * both
    incidence = (normal * ray).sum(1, keepdim=True).abs() * both
    return torch.cat([img[:, 2:5], up, incidence, occ], dim=1)
