import numpy as np
import pytest

from real_mini.data.dataset import stage_lut
from real_mini.data.taxonomy import (
    IGNORE,
    KITTI_SPLIT,
    NUSCENES,
    NUSCENES_SPLIT,
    SEMANTIC_KITTI,
    UNKNOWN,
    Split,
)
from real_mini.errors import ConfigError


def test_semantickitti_learning_map_matches_official_yaml():
    lut = SEMANTIC_KITTI.lut()
    # a few rows of semantic-kitti.yaml's learning_map
    assert lut[10] == 1 and lut[252] == 1  # car, moving-car
    assert lut[13] == 5 and lut[16] == 5 and lut[20] == 5 and lut[259] == 5  # -> other-vehicle
    assert lut[60] == 9  # lane-marking -> road
    assert lut[52] == 0 and lut[99] == 0 and lut[1] == 0  # ignored
    assert SEMANTIC_KITTI.num_classes == 19
    assert SEMANTIC_KITTI.class_names[4] == "other-vehicle"
    assert len(SEMANTIC_KITTI.palette) == 20
    # color_map is BGR in the yaml: car [245,150,100] -> RGB (100,150,245)
    assert SEMANTIC_KITTI.palette[1] == (100, 150, 245)


def test_nuscenes_mapping():
    lut = NUSCENES.lut()
    assert NUSCENES.num_classes == 16 and len(NUSCENES.raw_names) == 32
    assert lut[17] == NUSCENES.train_id("car")
    assert lut[15] == lut[16] == NUSCENES.train_id("bus")
    assert lut[2] == lut[3] == lut[4] == lut[6] == NUSCENES.train_id("pedestrian")
    assert lut[9] == NUSCENES.train_id("barrier")
    assert lut[31] == 0 and lut[0] == 0


def test_paper_splits():
    assert KITTI_SPLIT.num_old == 18 and KITTI_SPLIT.novel == ("other-vehicle",)
    assert NUSCENES_SPLIT.num_old == 12 and len(NUSCENES_SPLIT.novel) == 4
    assert KITTI_SPLIT.model_classes[0] == "unknown"
    assert KITTI_SPLIT.model_palette().shape == (20, 3)


def test_split_rejects_missing_class():
    with pytest.raises(ConfigError, match="does not have"):
        Split(SEMANTIC_KITTI, novel=("spaceship",), k_syn=("car",))
    with pytest.raises(ConfigError, match="old classes"):
        Split(SEMANTIC_KITTI, novel=("car",), k_syn=("car",))


def test_stage_views():
    tid_ov = SEMANTIC_KITTI.train_id("other-vehicle")
    tid_car = SEMANTIC_KITTI.train_id("car")
    closed = stage_lut(KITTI_SPLIT, "closed")
    assert closed[tid_ov] == IGNORE and closed[tid_car] == 1 and closed[0] == IGNORE
    ev = stage_lut(KITTI_SPLIT, "eval")
    assert ev[tid_ov] == UNKNOWN and ev[tid_car] == 1
    inc = stage_lut(NUSCENES_SPLIT, "incremental", step=2)
    cv = NUSCENES.train_id("construction_vehicle")
    assert inc[cv] == 12 + 2
    assert np.sum(inc != IGNORE) == 1
    upper = stage_lut(KITTI_SPLIT, "upper")
    assert upper[tid_ov] == 19
    with pytest.raises(ConfigError):
        stage_lut(KITTI_SPLIT, "incremental", step=2)
