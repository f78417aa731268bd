"""What every benchmark shares: the budgets, repeated timing, memory, the test scan."""

from __future__ import annotations

import os
import platform
import resource
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: the budgets of the product brief, on 2 CPU cores and no GPU (benchmarks/README.md)
BUDGETS = {
    "synthesis_ms": 1.0,  # <= 1 ms per 120k-point scan
    "generation_scans_per_s": 20.0,  # >= 20 scans/s
    "inference_ms": 100.0,  # <= 100 ms per full scan (10 Hz)
    "render_s": 1.0,  # <= 1 s for 120k points at 1280x720
    "peak_memory_gb": 3.0,  # <= 3 GB
    "reproduce_quick_min": 10.0,  # <= 10 min (measured by others: see benchmarks/README.md)
    "notebooks_min": 10.0,  # <= 10 min (measured by others: see benchmarks/README.md)
}
SCALING_POINTS = (30_000, 60_000, 120_000, 240_000)
#: what ``real-mini bench`` measures (``--only`` picks some); ``learning`` trains for minutes.
CASES = ("synthesis", "generation", "model", "render", "scaling", "learning")


def summarize(samples: list[float]) -> dict:
    """Median, min, max and IQR of repeated measurements."""
    xs = sorted(float(x) for x in samples)
    q = np.percentile(xs, [25, 75]) if len(xs) > 1 else (xs[0], xs[0])
    return {"median": statistics.median(xs), "min": xs[0], "max": xs[-1],
            "iqr": float(q[1] - q[0]), "n": len(xs)}


def repeat(fn: Callable[[], object], n: int, warmup: int = 1) -> list[float]:
    """Seconds per call of ``fn`` over ``n`` timed calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def peak_rss_gb() -> float:
    """Peak resident memory of this process so far (Linux: ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark (Linux ``clear_refs`` 5); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_rss_since_reset_gb() -> float:
    """Peak RSS since :func:`reset_peak_rss` (VmHWM); the process peak where unsupported."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return peak_rss_gb()


def rss_gb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**30


#: instruction-set flags that change how fast (and with which kernels) torch runs on a CPU
CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")


def cpu(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> dict:
    """The CPU's model name and which of :data:`CPU_FLAGS` it has: two machines of "2 CPUs"
    differed 1.85x in speed and in the last bits of a trained model (docs/results.md,
    session 35)."""
    try:
        first = Path(cpuinfo).read_text().split("\n\n")[0]  # the first processor's block
    except OSError:
        return {"model": platform.processor() or "unknown", "flags": []}
    fields = {k.strip(): v.strip() for k, v in
              (line.split(":", 1) for line in first.splitlines() if ":" in line)}
    flags = set(fields.get("flags", "").split())
    return {"model": fields.get("model name", platform.processor() or "unknown"),
            "flags": [f for f in CPU_FLAGS if f in flags]}


def machine() -> dict:
    import torch

    return {"cpus": os.cpu_count(), "cpu": cpu(), "torch_threads": torch.get_num_threads(),
            "load_average_1min": round(os.getloadavg()[0], 2), "python": platform.python_version(),
            "torch": torch.__version__, "platform": platform.platform(),
            "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "(unset)")}


def kitti_scan(seed: int = 0):
    from real_mini.data import world as W

    return W.generate_scan(W.world_config("kitti"), seed)


def resize_scan(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Subsample (n < N) or duplicate with 1 cm jitter (n > N) a scan to ``n`` points."""
    if n <= len(points):
        return points[np.sort(rng.choice(len(points), n, replace=False))]
    extra = points[rng.integers(0, len(points), n - len(points))].copy()
    extra[:, :3] += rng.normal(0, 0.01, (len(extra), 3)).astype(np.float32)
    return np.concatenate([points, extra])
