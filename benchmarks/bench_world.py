"""World + scan generation throughput (DESIGN.md Sec. 6 budget: >= 20 full scans/s).

Prints scans per second for each world, the share of time spent in Open3D ray
casting (BVH build + cast_rays), and the throughput of two worker processes.
Not a test: run ``python benchmarks/bench_world.py [n_scans]``.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from real_mini.data import world as W


def _one(args: tuple[str, int]) -> int:
    return len(W.generate_scan(W.world_config(args[0]), args[1]))


def bench(world: str, n: int) -> None:
    cfg = W.world_config(world)
    W._generate(cfg, 10_000)  # warm template caches and Open3D
    cast = pts = tris = 0.0
    t0 = time.perf_counter()
    for seed in range(n):
        scan, cast_s, n_tri = W._generate(cfg, seed)
        cast += cast_s
        pts += len(scan)
        tris += n_tri
    dt = time.perf_counter() - t0
    print(f"{world:9s} {n / dt:6.1f} scans/s  {1000 * dt / n:6.1f} ms/scan  "
          f"ray casting {100 * cast / dt:4.1f} % ({1000 * cast / n:.1f} ms)  "
          f"{pts / n:,.0f} points  {tris / n:,.0f} triangles")


def bench_pool(world: str, n: int, workers: int = 2) -> None:
    with ProcessPoolExecutor(workers) as ex:
        list(ex.map(_one, [(world, 10_000 + i) for i in range(workers)]))  # warm up
        t0 = time.perf_counter()
        list(ex.map(_one, [(world, s) for s in range(n)], chunksize=4))
        dt = time.perf_counter() - t0
    print(f"{world:9s} {n / dt:6.1f} scans/s with {workers} worker processes")


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    print(f"cpus: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    for w in W.WORLDS:
        bench(w, n)
    bench_pool("kitti", n)
