"""The real-LiDAR study (experiments/real.py): warm-started M_c, scan subsets, per-class
reports, and one tiny end-to-end run on a world written in the SemanticKITTI layout."""

import json

import numpy as np
import pytest
import torch

from real_mini.data.dataset import open_dataset
from real_mini.data.taxonomy import KITTI_SPLIT
from real_mini.errors import ConfigError
from real_mini.evaluation.evaluate import class_report
from real_mini.experiments import real
from real_mini.model.network import load_checkpoint
from real_mini.training import runs
from real_mini.training.trainer import TrainConfig, train

SMALL = {"widths": [8, 16], "feat_dim": 16}


def _closed(tiny_world, out, **kw) -> TrainConfig:
    model = {} if kw.get("init") else SMALL  # a warm start keeps the init's architecture
    return TrainConfig(stage="closed", data=str(tiny_world), out=str(out), epochs=1,
                       model=model, precise_bn=False, **kw)


def test_closed_stage_warm_starts_from_a_closed_checkpoint(tiny_world, tmp_path):
    first = train(_closed(tiny_world, tmp_path / "a", max_scans=1))
    # a vanishing rate: the warm-started weights stay those of the init, a fresh model's do not
    warm = train(_closed(tiny_world, tmp_path / "b", max_scans=1, init=str(first), lr=1e-12,
                         seed=1))
    fresh = train(_closed(tiny_world, tmp_path / "c", max_scans=1, lr=1e-12, seed=1))
    a, b, c = (load_checkpoint(p)[0].state_dict() for p in (first, warm, fresh))
    conv = next(k for k in a if k.endswith("weight") and a[k].dim() == 4)
    assert torch.allclose(a[conv], b[conv], atol=1e-6)
    assert not torch.allclose(a[conv], c[conv], atol=1e-3)


def test_upper_bound_refuses_an_init():
    with pytest.raises(ConfigError, match="upper trains from scratch"):
        TrainConfig(stage="upper", data=".", out="x", init="m.pt")


def test_scans_restrict_training_to_the_named_scans(tiny_world, tmp_path):
    names = open_dataset(tiny_world, "train").names()
    cfg = _closed(tiny_world, tmp_path / "one", scans=[names[1]])
    path = train(cfg)
    assert runs.differences(runs.saved_inputs(path.parent), cfg) == []  # reusable as is
    inputs = json.loads((path.parent / "run_inputs.json").read_text())
    assert inputs["config"]["scans"] == [names[1]]
    assert inputs["data"]["train"] == open_dataset(tiny_world, "train").subset(
        [names[1]]).fingerprint()
    with pytest.raises(ConfigError, match="not-a-scan"):
        train(_closed(tiny_world, tmp_path / "bad", scans=["not-a-scan"]))


def test_spread_takes_scans_from_the_whole_split():
    names = [f"{s:02d}/{f:06d}" for s in range(8) for f in range(5)]
    assert real.spread(names, 5) == ["00/000000", "02/000000", "04/000000", "05/000004",
                                     "07/000004"]
    assert real.spread(names, 99) == names


def test_class_report_scores_present_classes_and_names_confusions():
    k = 1 + KITTI_SPLIT.num_old
    conf = np.zeros((k, k), np.int64)
    car, road, side = (KITTI_SPLIT.model_classes.index(c) for c in ("car", "road", "sidewalk"))
    conf[car, car], conf[car, road] = 6, 4  # car: 60 % right, 40 % called road
    conf[road, road] = 10
    conf[side, side], conf[side, road], conf[side, car] = 5, 3, 2
    r = class_report(conf, KITTI_SPLIT)
    iou = {"car": 6 / (6 + 4 + 2), "road": 10 / (10 + 4 + 3), "sidewalk": 5 / 10}
    assert set(r["classes"]) == set(iou)  # classes without ground truth are not averaged
    assert r["classes"]["road"]["share"] == pytest.approx(100 * 10 / 30, abs=0.01)
    for name, v in iou.items():
        assert r["classes"][name]["iou"] == pytest.approx(100 * v, abs=0.05)
    assert r["miou_old"] == pytest.approx(100 * np.mean(list(iou.values())), abs=0.05)
    assert r["classes"]["sidewalk"]["confused_with"] == [["road", 30.0], ["car", 20.0]]
    assert r["classes"]["road"]["confused_with"] == []


def test_study_end_to_end_on_a_semantickitti_layout_root(tiny_world, tmp_path, monkeypatch):
    """World pretraining, zero-shot, Tab. 1 without an upper bound, and the curve's equal
    step budgets, on a world read as a real SemanticKITTI root."""
    monkeypatch.setattr(real, "REAL_PROTOCOL", real.Protocol({}, 1, 1, 1, ablations=False,
                                                             upper=False))
    monkeypatch.setattr(real, "CURVE_SCANS", (1, 3))
    world_closed = train(_closed(tiny_world, tmp_path / "world", max_scans=1))
    result = real.run_real(tiny_world, tmp_path / "study", world_closed=world_closed)
    assert result["oseg"]["mode"] == "real"
    assert "upper" not in result["oseg"]["checkpoints"]
    assert {"closed", "msp", "maxlogit", "mcdropout", "real"} == set(result["oseg"]["table1"])
    assert result["zero_shot"]["miou_old"] >= 0
    curve = result["curve"]
    assert {(p["init"], p["scans"]) for p in curve} == {
        (i, n) for i in ("scratch", "world") for n in (1, 3)}
    assert {p["steps"] for p in curve} == {3}  # 3 epochs of 1 scan, 1 epoch of 3
    md = (tmp_path / "study" / "real.md").read_text()
    assert "zero-shot world M_c IoU" in md and "| 3 |" in md
    # the tiny world has its own test scans: the tables say so
    assert "real scans (test split)" in md and "world" not in md.split("### M_c per class")[0]
    # run_oseg's own tables name the data set's scans, not the world whose split they take
    oseg_md = (tmp_path / "study" / "oseg_kitti.md").read_text()
    assert "kitti scans (test split)" in oseg_md  # the root folder is named kitti
    assert (tmp_path / "study" / "renders" / "real_curve.png").is_file()



def test_committed_real_tables_are_rendered_from_their_json():
    """docs/results_real.md holds exactly what docs/results/real/real.json renders to."""
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    result = json.loads((repo / "docs" / "results" / "real" / "real.json").read_text())
    assert real.real_markdown(result) in (repo / "docs" / "results_real.md").read_text()
    # the checkpoints the notebook loads are the study's
    assert result["oseg"]["checkpoints"]["open-real"].endswith("open-real/model.pt")


def test_shipped_real_models_reproduce_the_committed_study():
    """The half-precision M_c shipped for notebook 7 scores what the study measured (on the
    real val scans, where they are present)."""
    from real_mini.data.taxonomy import get_split
    from real_mini.experiments import course as C

    m_c, path = C.real_model("closed")
    assert (path.parent / "semantickitti_mini_LICENCE.md").is_file()
    root = C.real_root()
    if root is None:
        pytest.skip("the real scans (../shared/real_scans/semantickitti_mini) are not present")
    committed = C.real_results()["closed"]["miou_old"]
    assert real.evaluate_closed(m_c, root, get_split("kitti"))["miou_old"] == pytest.approx(
        committed, abs=0.5)


def test_tab1_miou_old_is_also_given_over_the_classes_the_val_scans_hold():
    """Tab. 1 counts a class the val scans lack as IoU 0 once a model predicts it; the study
    also prints its own mIoU_old, over the classes present (the per-class table's mean)."""
    per = {"closed": {"car": {"iou": 40.0}, "road": {"iou": 60.0}},
           "real": {"car": {"iou": 30.0}, "road": {"iou": 60.0}}}
    oseg = {"per_class": per, "table1": {"closed": {"miou_old": 50.0}, "real": {"miou_old": 30.0}}}
    text = real.present_classes_markdown(oseg)
    assert "Over the 2 old classes" in text and "M_c 50.0, REAL 45.0." in text
    assert "at IoU 0" in text and "REAL 30.0." in text  # REAL predicted an absent class
    oseg["table1"]["real"]["miou_old"] = 45.0
    assert "at IoU 0" not in real.present_classes_markdown(oseg)
