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
