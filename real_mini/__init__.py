"""real-mini: open-world semantic segmentation for LiDAR point clouds (REAL, ECCV 2022), CPU-first.

Stages (paper Sec. 4): :mod:`real_mini.training.trainer` (closed-set M_c, open-set
M_o, incremental M_i), the REAL head in :mod:`real_mini.model.head`, the losses in
:mod:`real_mini.training.losses`, unknown-object synthesis in
:mod:`real_mini.training.synthesis`, metrics in :mod:`real_mini.evaluation.metrics`.
"""

import os

# OpenMP threads that spin while waiting lose their core whenever another job
# runs on the machine: measured on 2 cores under load, one training step took
# 3.35 s with the default policy and 0.34 s with PASSIVE (benchmarks/README.md).
# Only effective when torch has not been imported yet.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# real-mini renders off-screen (rendering/server.py) and never uses Open3D's WebVisualizer,
# which Open3D enables in every Jupyter kernel that imports it, printing a three-line banner
# into the first cell of each notebook. Only effective before open3d is imported.
os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")

__version__ = "0.1.0"
