"""The shipped data_samples/ are readable and equal to what the generator makes today."""

from pathlib import Path

import pytest

from real_mini.data.dataset import open_dataset
from real_mini.data.generate import generate_world

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"
SIZES = {"kitti": {"train": 1, "val": 0, "test": 0}, "nuscenes": {"train": 2, "val": 0, "test": 0}}


@pytest.mark.parametrize("world", ["kitti", "nuscenes"])
def test_samples_are_regenerated_byte_for_byte(world, tmp_path):
    fresh = generate_world(world, tmp_path / world, SIZES[world], seed=0, progress=False)
    shipped = SAMPLES / world
    files = sorted(p.relative_to(shipped) for p in shipped.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(fresh) for p in fresh.rglob("*") if p.is_file())
    for rel in files:
        if rel.suffix == ".npz":  # zip timestamps differ; compare the arrays
            import numpy as np

            a, b = np.load(shipped / rel)["data"], np.load(fresh / rel)["data"]
            assert (a == b).all(), rel
        elif rel.suffix == ".bin" and "velodyne" in rel.parts or rel.name.endswith(".pcd.bin"):
            # float32 points: Open3D's ray casting rounds the last bits differently on other
            # CPUs (1.5e-5 m on an AVX2-only one), so equal to well under a millimetre
            import numpy as np

            a = np.fromfile(shipped / rel, np.float32)
            b = np.fromfile(fresh / rel, np.float32)
            assert a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-4), rel
        else:
            assert (shipped / rel).read_bytes() == (fresh / rel).read_bytes(), rel


@pytest.mark.parametrize("world, fmt", [("kitti", "semantickitti"), ("nuscenes", "nuscenes")])
def test_samples_load(world, fmt):
    data = open_dataset(SAMPLES / world, "train")
    assert data.format == fmt and len(data) == SIZES[world]["train"]
    scan = data[0]
    assert scan.semantic is not None and len(scan.semantic) == len(scan)
