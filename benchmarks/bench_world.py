"""World + scan generation throughput (DESIGN.md Sec. 6 budget: >= 20 full scans/s).

Prints scans per second for each world, the share of time spent in Open3D ray
casting (BVH build + cast_rays), and the throughput of two worker processes.
Not a test: run ``python benchmarks/bench_world.py [n_scans]``. The measurement
itself lives in :mod:`real_mini.benchmarks` (also run by ``real-mini bench``).
"""

from __future__ import annotations

import os
import sys

from real_mini.benchmarks import bench_generation, bench_generation_pool
from real_mini.data import world as W


def bench(world: str, n: int) -> None:
    g = bench_generation(world, n)
    print(f"{world:9s} {g['scans_per_s']:6.1f} scans/s  {g['ms_per_scan']['median']:6.1f} "
          f"ms/scan (median)  ray casting {100 * g['ray_cast_share']:4.1f} % "
          f"({g['ray_cast_ms']['median']:.1f} ms)  {g['mean_points']:,.0f} points")


def bench_pool(world: str, n: int, workers: int = 2) -> None:
    g = bench_generation_pool(world, n, workers)
    print(f"{world:9s} {g['scans_per_s']:6.1f} scans/s with {workers} worker processes")


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    print(f"cpus: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    for w in W.WORLDS:
        bench(w, n)
    bench_pool("kitti", n)
