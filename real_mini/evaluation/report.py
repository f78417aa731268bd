"""``real-mini evaluate``: the Tab. 1 rows of a set of checkpoints, as JSON and Markdown."""

from __future__ import annotations

from pathlib import Path

from real_mini.data.dataset import open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.taxonomy import get_split
from real_mini.errors import ConfigError
from real_mini.evaluation.evaluate import evaluate_methods, il_metrics, table1_markdown
from real_mini.evaluation.scores import names_for
from real_mini.model.network import load_checkpoint


def evaluate_oseg(
    data: str, world: str, out: str, closed: str, open_: str | None = None,
    upper: str | None = None, max_scans: int | None = None, device: str = "cpu",
    force: bool = False,
) -> dict:
    """Evaluate M_c baselines, REAL (M_o) and the upper bound on the test split.

    Thresholds λ_th come from the val split. Writes ``metrics.json`` and
    ``table1.md`` into ``out``; refuses to overwrite them without ``force``.
    """
    out_dir = Path(out)
    targets = [out_dir / "metrics.json", out_dir / "table1.md"]
    if any(t.exists() for t in targets) and not force:
        raise ConfigError(f"{out_dir} already holds results; pass --force or choose another --out")
    split = get_split(world)
    val, test = open_dataset(data, "val"), open_dataset(data, "test")
    rows: dict[str, dict] = {}
    for kind, path in (("closed", closed), ("open", open_), ("upper", upper)):
        if not path:
            continue
        model, _ = load_checkpoint(path, split=split, stage=kind)
        for method, (row, _) in evaluate_methods(model, val, test, split, names_for(kind),
                                                 device, max_scans).items():
            rows[method] = row
    results = {world: rows}
    markdown = table1_markdown(results)
    write_json_atomic(targets[0], results)
    write_bytes_atomic(targets[1], markdown.encode())
    return {"results": results, "markdown": markdown}


def evaluate_il(
    data: str, world: str, out: str, checkpoints: list[str], max_scans: int | None = None,
    device: str = "cpu", force: bool = False,
) -> dict:
    """IL metrics (Eq. 14) of incremental checkpoints on val and test: ``il_metrics.json``.

    Each checkpoint is scored after the number of novel classes it knows.
    """
    target = Path(out) / "il_metrics.json"
    if target.exists() and not force:
        raise ConfigError(f"{target} exists; pass --force or choose another --out")
    split = get_split(world)
    val, test = open_dataset(data, "val"), open_dataset(data, "test")
    rows = {}
    for path in checkpoints:
        model, payload = load_checkpoint(path, split=split)
        step = model.config.num_promoted if payload["stage"] != "upper" else len(split.novel)
        rows[path] = {"stage": payload["stage"], "step": step,
                      "method": payload.get("train_config", {}).get("method"),
                      "val": il_metrics(model, val, split, step, device, max_scans),
                      "test": il_metrics(model, test, split, step, device, max_scans)}
    result = {world: rows}
    write_json_atomic(target, result)
    return result
