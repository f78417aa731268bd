"""The checkpoints shipped in data_samples/checkpoints load with today's code and still
score what they scored when they were shipped."""

import json
from pathlib import Path

import pytest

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
