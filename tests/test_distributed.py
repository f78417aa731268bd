"""The torchrun / DistributedDataParallel path, on CPU with gloo and 2 processes."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import torch

from real_mini.model.network import load_checkpoint


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_gloo_training(tiny_world, tmp_path):
    cfg = tmp_path / "small.json"
    cfg.write_text(json.dumps({"model": {"widths": [8, 16], "feat_dim": 16}, "batch_size": 1}))
    out = tmp_path / "ddp"
    torchrun = Path(sys.executable).with_name("torchrun")
    cmd = [str(torchrun), "--nproc_per_node", "2", "--master_port", str(_free_port()),
           "-m", "real_mini.cli", "train", "--stage", "closed", "--data", str(tiny_world),
           "--out", str(out), "--epochs", "2", "--config", str(cfg)]
    env = {**os.environ, "TQDM_DISABLE": "1", "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [e["epoch"] for e in log] == [1, 2]  # one writer (rank 0), no duplicate lines
    model, payload = load_checkpoint(out / "model.pt")
    assert payload["epoch"] == 2
    assert all(torch.isfinite(p).all() for p in model.parameters())


def _broadcast_worker(rank: int, init: str, results) -> None:
    import torch.distributed as dist

    from real_mini.training.distributed import broadcast_from_rank0

    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    try:
        got = broadcast_from_rank0(torch.full((3,), float(rank + 1)), "cpu")
        results[rank] = (got.tolist(), broadcast_from_rank0(None, "cpu"))
    finally:
        dist.destroy_process_group()


def test_pseudo_label_offsets_are_rank_0s_on_every_rank(tmp_path):
    # each rank fits its own offsets; on CUDA they may differ, so rank 0's are shared
    import torch.multiprocessing as mp

    with mp.Manager() as manager:
        results = manager.dict()
        mp.spawn(_broadcast_worker, args=(f"file://{tmp_path / 'store'}", results), nprocs=2)
        assert dict(results) == {0: ([1.0] * 3, None), 1: ([1.0] * 3, None)}
