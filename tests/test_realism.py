"""Realism statistics of synthetic and real scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from real_mini.data import realism
from real_mini.data.realism import (
    estimate_ring,
    load_real_scans,
    real_scans_dir,
    realism_table,
    scan_stats,
)
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import SEMANTIC_KITTI
from real_mini.data.world import generate_scan, world_config


@pytest.fixture(scope="module")
def synthetic() -> list[Scan]:
    return [generate_scan(world_config("kitti"), s) for s in range(3)]


def test_real_scans_dir_env_and_absent(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("REAL_MINI_REAL_SCANS", str(tmp_path / "nothing"))
    assert real_scans_dir() is None
    (tmp_path / "sk" / "sequences").mkdir(parents=True)
    monkeypatch.setenv("REAL_MINI_REAL_SCANS", str(tmp_path / "sk"))
    assert real_scans_dir() == tmp_path / "sk"
    assert load_real_scans() == []


def test_default_real_scans_dir_is_beside_the_repo(monkeypatch) -> None:
    monkeypatch.delenv("REAL_MINI_REAL_SCANS", raising=False)
    expected = (Path(realism.__file__).resolve().parents[2].parent / "shared" / "real_scans"
                / "semantickitti")
    got = real_scans_dir()
    assert got is None or got == expected


def test_scan_stats_are_normalised(synthetic) -> None:
    for sc in synthetic:
        st = scan_stats(sc, SEMANTIC_KITTI)
        assert st["points"] == len(sc)
        assert abs(sum(st["class_share"].values()) - 1) < 1e-9
        assert abs(st["range_hist"].sum() - 1) < 1e-9
        assert abs(st["remission_hist"].sum() - 1) < 1e-9
        assert st["points_per_ring"].sum() == len(sc)
        assert st["class_share"]["road"] > 0.05


def test_estimate_ring_recovers_synthetic_rings(synthetic) -> None:
    sc = synthetic[0]
    est = estimate_ring(sc.xyz, 64)
    # the wrap detector may shift by a ring where a whole beam is empty; require near-agreement
    assert np.mean(np.abs(est.astype(int) - sc.ring) <= 1) > 0.95


def test_realism_table_is_markdown(synthetic) -> None:
    st = [scan_stats(s, SEMANTIC_KITTI) for s in synthetic]
    table = realism_table(st, st[:1])
    lines = table.splitlines()
    assert lines[0].startswith("| statistic |") and lines[1].startswith("|---")
    assert any(line.startswith("| % road |") for line in lines)
    assert any("range 0-10 m" in line for line in lines)
    assert all(line.count("|") == 4 for line in lines)


@pytest.mark.skipif(real_scans_dir() is None, reason="real SemanticKITTI scans not available")
def test_real_scans_compare_with_synthetic(synthetic) -> None:
    real = load_real_scans()
    assert len(real) >= 1
    for sc in real:
        ring = estimate_ring(sc.xyz, 64)
        assert 55 <= int(ring.max()) + 1 <= 70
    rs = [scan_stats(s, SEMANTIC_KITTI) for s in real]
    ss = [scan_stats(s, SEMANTIC_KITTI) for s in synthetic]
    # same order of magnitude in points and the same dominant ground class
    pr = np.mean([s["points"] for s in rs]) / np.mean([s["points"] for s in ss])
    assert 0.7 < pr < 1.4
    for st in rs + ss:
        assert st["range_hist"][:3].sum() > 0.8  # most points within 40 m
    assert "| % road |" in realism_table(ss, rs)


def test_class_profiles_on_a_hand_made_scan() -> None:
    """Road: 300 points on the ground from 5 to 35 m; two cars: one of 40 points centred at
    15 m (inside the 10-20 m band) and one of 25 at 30 m (outside it)."""
    from real_mini.data.realism import class_profile_table, class_profiles

    road_id = 40  # SemanticKITTI raw ids
    car_id = 10
    x = np.linspace(5.0, 35.0, 300)
    road = np.c_[x, np.zeros(300), np.full(300, -1.7), np.full(300, 0.3)]
    car1 = np.c_[np.full(40, 15.0), np.linspace(-1, 1, 40), np.full(40, -0.5), np.full(40, 0.6)]
    car2 = np.c_[np.full(25, 30.0), np.linspace(-1, 1, 25), np.full(25, -0.5), np.full(25, 0.6)]
    pts = np.concatenate([road, car1, car2]).astype(np.float32)
    sem = np.r_[np.full(300, road_id), np.full(65, car_id)].astype(np.uint32)
    inst = np.r_[np.zeros(300), np.full(40, 1), np.full(25, 2)].astype(np.uint32)
    prof = class_profiles([Scan(points=pts, semantic=sem, instance=inst)], SEMANTIC_KITTI)
    assert set(prof) == {"road", "car"}
    assert prof["road"]["share"] == pytest.approx(300 / 365)
    assert prof["road"]["z"][1] == pytest.approx(-1.7) and prof["road"]["range"][1] == \
        pytest.approx(20.0, abs=0.1)
    assert prof["road"]["objects"] == 0 and prof["road"]["object_points"] is None  # stuff
    assert prof["car"]["objects"] == 1 and prof["car"]["object_points"] == 40
    assert prof["car"]["remission"] == pytest.approx(0.6)
    table = class_profile_table(prof, prof).splitlines()
    assert len(table) == 4 and table[3].startswith("| road |")  # rows in taxonomy order
    assert table[2].startswith("| car |") and table[2].endswith("| 40 (1) / 40 (1) |")
