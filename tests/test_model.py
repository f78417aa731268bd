import pickle

import pytest
import torch

from real_mini.data.taxonomy import KITTI_SPLIT, NUSCENES_SPLIT
from real_mini.errors import CheckpointError, ConfigError
from real_mini.model.network import ModelConfig, RealNet, load_checkpoint, save_checkpoint

SMALL = dict(height=16, width=64, widths=(8, 16), feat_dim=16)


def _points(n=500, seed=0):
    g = torch.Generator().manual_seed(seed)
    p = torch.randn(n, 4, generator=g) * torch.tensor([15.0, 15.0, 1.0, 0.2])
    return p, torch.zeros(n, dtype=torch.long)


def test_every_point_gets_a_prediction_and_eq2_layout():
    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, **SMALL)).eval()
    pts, b = _points()
    out = model(pts, b, 1)
    assert out.normal.shape == (500, 18) and out.redundant.shape == (500, 3)
    lo = model.logits_open(out)
    assert lo.shape == (500, 19)
    assert torch.equal(lo[:, 0], out.redundant.max(1).values)  # Eq. 2: max over RCs
    assert torch.equal(lo[:, 1:], out.normal)


def test_promotion_eq3_keeps_old_logits_and_moves_the_right_rc():
    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=12, num_redundant=5, **SMALL)).eval()
    pts, b = _points()
    with torch.no_grad():
        before = model(pts, b, 1)
        model.promote(2)
        after = model(pts, b, 1)
    assert torch.equal(before.normal, after.normal)
    lo = model.logits_open(after)
    assert lo.shape == (500, 1 + 12 + 2)
    assert torch.equal(lo[:, 1:13], before.normal)  # old logits bit-identical
    assert torch.equal(lo[:, 13:], after.redundant[:, :2])  # RC 1..n -> new classes
    assert torch.equal(lo[:, 0], after.redundant[:, 2:].max(1).values)  # rest stays unknown
    assert model.logits_closed(after).shape == (500, 14)  # Eq. 14
    with pytest.raises(ConfigError, match="larger r"):
        model.promote(5)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, **SMALL)).eval()
    path = save_checkpoint(tmp_path / "m.pt", model, KITTI_SPLIT, "open", {"epoch": 3})
    back, payload = load_checkpoint(path, split=KITTI_SPLIT, stage="open")
    back.eval()
    pts, b = _points()
    with torch.no_grad():
        assert torch.equal(model.logits_open(model(pts, b, 1)), back.logits_open(back(pts, b, 1)))
    assert payload["epoch"] == 3 and payload["split"]["novel"] == ["other-vehicle"]


def test_strict_mismatch_errors(tmp_path):
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, **SMALL))
    path = save_checkpoint(tmp_path / "m.pt", model, KITTI_SPLIT, "open")
    with pytest.raises(CheckpointError, match="trained on split"):
        load_checkpoint(path, split=NUSCENES_SPLIT)
    with pytest.raises(CheckpointError, match="expected 'closed'"):
        load_checkpoint(path, stage="closed")
    other = RealNet(ModelConfig(num_classes=18, num_redundant=2, **SMALL))
    from real_mini.model.network import load_weights, read_checkpoint

    with pytest.raises(CheckpointError, match=r"redundancy classifiers \(r\)"):
        load_weights(other, read_checkpoint(path)["state_dict"], str(path))
    closed = RealNet(ModelConfig(num_classes=18, num_redundant=0, **SMALL))
    with pytest.raises(CheckpointError, match="no RC head"):
        load_weights(closed, read_checkpoint(path)["state_dict"], str(path))


def test_corrupt_truncated_and_malicious_checkpoints(tmp_path):
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, **SMALL))
    path = save_checkpoint(tmp_path / "m.pt", model, KITTI_SPLIT, "open")
    data = path.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_checkpoint(tmp_path / "trunc.pt")
    (tmp_path / "junk.pt").write_bytes(b"hello world")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "junk.pt")

    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    torch.save({"format": "real-mini-checkpoint/1", "x": Evil()}, tmp_path / "evil.pt",
               pickle_protocol=pickle.HIGHEST_PROTOCOL)
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not marker.exists()
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "none.pt")


def test_default_size_budget():
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3))
    assert model.num_parameters() <= 1_000_000


@pytest.mark.parametrize("backbone", ["range_resunet", "range_unet"])
def test_a_subset_of_points_gets_exactly_their_features(backbone):
    """Training computes the loss of a point sample: the same logits the full scan gives them."""
    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, backbone=backbone,
                                **SMALL)).eval()
    pts, b = _points()
    subset = torch.tensor([3, 7, 100, 499])
    with torch.no_grad():
        full, part = model(pts, b, 1), model(pts, b, 1, subset)
    assert torch.allclose(full.normal[subset], part.normal, atol=1e-6)
    assert torch.allclose(full.redundant[subset], part.redundant, atol=1e-6)


def test_surface_features_see_no_heading():
    """Rotating a scan about z by whole pixels only shifts the columns of the default
    backbone's input image (x and y themselves change)."""
    import math

    from real_mini.bench.measure import kitti_scan
    from real_mini.model.projection import (
        point_features,
        project,
        scatter_mean_image,
        surface_features,
    )

    h, w, up, down = 64, 512, 3.0, -25.0
    pts = torch.from_numpy(kitti_scan(0).points)

    def image(p):
        row, col, rng = project(p[:, :3], h, w, up, down)
        raw = scatter_mean_image(point_features(p, rng), torch.zeros(len(p), dtype=torch.long),
                                 row, col, 1, h, w)
        return raw, surface_features(raw)

    def rotate(p, a):
        out = p.clone()
        out[:, 0] = math.cos(a) * p[:, 0] - math.sin(a) * p[:, 1]
        out[:, 1] = math.sin(a) * p[:, 0] + math.cos(a) * p[:, 1]
        return out

    # the sensor's 2048 azimuth steps put a quarter of the points on pixel borders: half a
    # step off them, then 16 pixel columns further
    half_step = math.pi / 2048
    pts = rotate(pts, half_step)
    rot = rotate(pts, 2 * math.pi * 16 / w)
    (raw0, f0), (raw1, f1) = image(pts), image(rot)
    shifted = torch.roll(f0, shifts=-16, dims=3)
    inner = (slice(None), slice(None), slice(1, -1), slice(2, -2))  # no wrap-around borders
    same = (shifted[inner] - f1[inner]).abs() < 1e-3
    assert same.float().mean() > 0.995
    assert (torch.roll(raw0, -16, 3)[:, :2] - raw1[:, :2]).abs().max() > 0.1  # x, y changed
    occupied = f0[0, 5] > 0
    assert f0[0, 3][occupied].max() <= 1 + 1e-6 and f0[0, 4][occupied].min() >= 0
    road = (pts[:, 2] < -1.5) & (pts[:, :2].norm(dim=1) < 15)  # the ground near the car
    row, col, _ = project(pts[road, :3], h, w, up, down)
    assert f0[0, 3][row, col].median() > 0.9  # its normal points up


@pytest.mark.parametrize("backbone", ["range_resunet", "range_unet"])
def test_folded_batchnorm_computes_the_same_logits_and_leaves_the_model_alone(backbone):
    from real_mini.model.fusion import fold_batchnorm

    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=18, num_redundant=3, backbone=backbone, **SMALL))
    pts, b = _points()
    model.train()
    model(pts, b, 1)  # move the BatchNorm statistics away from their initial values
    model.eval()
    folded = fold_batchnorm(model)
    bn = torch.nn.modules.batchnorm._BatchNorm
    assert not any(isinstance(m, bn) for m in folded.modules())
    assert any(isinstance(m, bn) for m in model.modules())  # the original keeps its layers
    with torch.no_grad():
        a, f = model.logits_open(model(pts, b, 1)), folded.logits_open(folded(pts, b, 1))
    assert torch.allclose(a, f, atol=1e-4)


@pytest.mark.parametrize("backbone", ["range_resunet", "range_unet"])
def test_the_split_fusion_of_inference_is_the_concatenated_one(backbone):
    """Outside training the fuse layer runs as two products; it is the same function, with
    its BatchNorm and folded into the linear layer."""
    from real_mini.model.fusion import fold_batchnorm

    torch.manual_seed(0)
    bb = RealNet(ModelConfig(num_classes=18, num_redundant=3, backbone=backbone, **SMALL)).backbone
    pixel, point = torch.randn(300, 8).t().contiguous().t(), torch.randn(300, 32)
    bb.train()
    bb.fuse(torch.cat([pixel, point], dim=1))  # BatchNorm statistics away from their start
    bb.eval()
    folded = fold_batchnorm(bb)
    with torch.no_grad():
        concatenated = bb.fuse(torch.cat([pixel, point], dim=1))
        assert torch.allclose(bb.fuse_point(pixel, point), concatenated, atol=1e-5)
        assert torch.allclose(folded.fuse_point(pixel, point), concatenated, atol=1e-5)


def test_gather_pixels_matches_indexing_for_a_batch_of_two():
    from real_mini.model.backbone import gather_pixels

    img = torch.randn(2, 5, 4, 6)
    b = torch.tensor([0, 1, 1, 0])
    row, col = torch.tensor([0, 3, 2, 1]), torch.tensor([5, 0, 4, 2])
    flat = (b * 4 + row) * 6 + col
    assert torch.equal(gather_pixels(img, flat), img[b, :, row, col])


def test_dropout_samples_are_full_forward_passes_with_the_bottleneck_dropout_on():
    """MC-Dropout runs the encoder once; each sample equals a whole forward pass with the
    same dropout mask, and the model is left in eval mode."""
    torch.manual_seed(0)
    model = RealNet(ModelConfig(num_classes=18, num_redundant=0, dropout=0.5, **SMALL)).eval()
    pts, b = _points()
    torch.manual_seed(3)
    samples = model.dropout_samples(pts, b, 3)
    torch.manual_seed(3)
    model.backbone.bottleneck_dropout.train()
    with torch.no_grad():
        full = [model(pts, b, 1) for _ in range(3)]
    model.eval()
    for s, f in zip(samples, full, strict=True):
        assert torch.equal(s.normal, f.normal)
    assert not torch.equal(samples[0].normal, samples[1].normal)  # the masks differ
    assert not any(m.training for m in model.modules())

