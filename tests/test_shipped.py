"""The checkpoints shipped in data_samples/checkpoints load with today's code and still
score what they scored when they were shipped."""

import json
from pathlib import Path

import pytest
import torch

from real_mini.experiments.ship import check_world, shipped_metrics

SHIPPED = Path(__file__).resolve().parents[1] / "data_samples" / "checkpoints"
RECORDS = sorted(SHIPPED.glob("*_metrics.json")) if SHIPPED.is_dir() else []


@pytest.mark.skipif(not RECORDS, reason="no checkpoints shipped yet")
@pytest.mark.parametrize("record", RECORDS, ids=lambda p: p.stem)
def test_shipped_checkpoints_reproduce_their_metrics(record, tmp_path):
    rec = json.loads(record.read_text())
    data = check_world(rec["world"], tmp_path / rec["world"], rec["seed"])
    for name, expected in rec["models"].items():
        got = shipped_metrics(SHIPPED / name, rec["world"], data)
        for key in ("miou", "miou_old", "miou_novel"):
            assert got[key] == pytest.approx(expected[key], abs=1e-3), (name, key)


def test_ship_halves_the_weights_records_training_and_never_silently_replaces(
        tiny_world, tmp_path):
    from real_mini.errors import ConfigError
    from real_mini.experiments.ship import ship
    from real_mini.model.network import load_checkpoint, read_checkpoint
    from real_mini.training.trainer import TrainConfig, train

    closed = train(TrainConfig(stage="closed", data=str(tiny_world), out=str(tmp_path / "c"),
                               epochs=1, max_scans=1, model={"widths": [8, 16], "feat_dim": 16}))
    dest = tmp_path / "ship"
    ship({"closed": str(closed)}, "kitti", dest)
    shipped = read_checkpoint(dest / "kitti_closed.pt")["state_dict"]
    original = read_checkpoint(closed)["state_dict"]
    for key, value in shipped.items():
        assert value.dtype == (torch.float16 if original[key].is_floating_point()
                               else original[key].dtype), key
    model, _ = load_checkpoint(dest / "kitti_closed.pt")  # loads into the float32 model
    assert next(model.parameters()).dtype == torch.float32
    rec = json.loads((dest / "kitti_metrics.json").read_text())["models"]["kitti_closed.pt"]
    assert rec["trained"]["epochs"] == 1 and rec["trained"]["train_scans"] == 1  # max_scans
    with pytest.raises(ConfigError, match="--force"):
        ship({"closed": str(closed)}, "kitti", dest)
    ship({"closed": str(closed)}, "kitti", dest, force=True)


def test_course_loads_exactly_what_it_says(tiny_world, tmp_path, monkeypatch):
    """A shipped model is loaded only by name; a live run trains the config it is given."""
    from real_mini.experiments.course import common

    monkeypatch.setattr(common, "CHECKPOINTS", tmp_path / "none")
    with pytest.raises(FileNotFoundError, match="RETRAIN = True"):
        common.shipped("kitti", "closed")
    small = {"widths": [8, 16], "feat_dim": 16}
    _, a = common.train_live("closed", "kitti", tiny_world, "a", work=tmp_path, epochs=1,
                             max_scans=1, model=small)
    _, b = common.train_live("closed", "kitti", tiny_world, "b", work=tmp_path, epochs=2,
                             max_scans=1, model=small)
    assert read_epochs(a) == 1 and read_epochs(b) == 2
    card = common.model_card(b).data
    assert "Trained live" in card and "2 epochs on 1 training scan of" in card  # max_scans


def read_epochs(path) -> int:
    from real_mini.model.network import read_checkpoint

    return read_checkpoint(path)["train_config"]["epochs"]
