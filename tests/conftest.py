import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("TQDM_DISABLE", "1")

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real_scans" / "semantickitti"


@pytest.fixture(scope="session")
def real_root() -> Path:
    if not (REAL / "sequences").is_dir():
        pytest.skip("real SemanticKITTI scans (../shared/real_scans) not present")
    return REAL


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    from real_mini.data.generate import generate_world

    root = tmp_path_factory.mktemp("world") / "kitti"
    return generate_world("kitti", root, {"train": 3, "val": 2, "test": 2}, seed=3,
                          progress=False)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
