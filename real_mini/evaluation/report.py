"""``real-mini evaluate``: the Tab. 1 rows of a set of checkpoints with their scan-bootstrap
intervals, or the IL rows of a set of IL checkpoints, as JSON (and Markdown for Tab. 1)."""

from __future__ import annotations

from pathlib import Path

from real_mini.data.dataset import open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.taxonomy import get_split
from real_mini.errors import ConfigError
from real_mini.evaluation.evaluate import (
    closed_confusion,
    evaluate_methods,
    il_metrics,
    il_scores,
    table1_markdown,
)
from real_mini.evaluation.intervals import (
    format_share,
    il_share,
    intervals_markdown,
    table1_intervals,
    with_interval,
)
from real_mini.evaluation.scores import names_for
from real_mini.model.network import load_checkpoint


def evaluate_oseg(
    data: str, world: str, out: str, closed: str, open_: str | None = None,
    upper: str | None = None, max_scans: int | None = None, device: str = "cpu",
    force: bool = False,
) -> dict:
    """Evaluate M_c baselines, REAL (M_o) and the upper bound on the test split.

    Thresholds λ_th come from the val split; AUPR / AUROC and mIoU_old get their 95 %
    scan-bootstrap intervals and REAL its comparison with the best baseline and with M_c
    (:func:`table1_intervals`; only mIoU_old's where the test split holds no novel point). Writes
    ``metrics.json`` (the rows), ``intervals.json`` and ``table1.md`` into ``out``; refuses to
    overwrite them without ``force``.
    """
    out_dir = Path(out)
    targets = [out_dir / "metrics.json", out_dir / "table1.md", out_dir / "intervals.json"]
    if any(t.exists() for t in targets) and not force:
        raise ConfigError(f"{out_dir} already holds results; pass --force or choose another --out")
    split = get_split(world)
    val, test = open_dataset(data, "val"), open_dataset(data, "test")
    rows: dict[str, dict] = {}
    collected = {}
    for kind, path in (("closed", closed), ("open", open_), ("upper", upper)):
        if not path:
            continue
        model, _ = load_checkpoint(path, split=split, stage=kind)
        for method, (row, c) in evaluate_methods(model, val, test, split, names_for(kind),
                                                 device, max_scans).items():
            rows[method], collected[method] = row, c
    intervals = table1_intervals(rows, collected, split)
    results = {world: rows}
    markdown = table1_markdown(results)
    if intervals:
        markdown += "\n" + "\n".join(intervals_markdown({"table1": rows,
                                                          "table1_intervals": intervals}))
    write_json_atomic(targets[0], results)
    write_json_atomic(targets[2], {world: intervals})
    write_bytes_atomic(targets[1], markdown.encode())
    return {"results": results, "intervals": intervals, "markdown": markdown}


def evaluate_il(
    data: str, world: str, out: str, checkpoints: list[str], max_scans: int | None = None,
    device: str = "cpu", force: bool = False,
) -> dict:
    """IL metrics (Eq. 14) of incremental checkpoints on val and test: ``il_metrics.json``
    and the table ``il_table.md`` (:func:`il_rows_markdown`).

    Every checkpoint is scored over all the split's classes (``scored_at``: every novel class),
    as ``run_il`` scores Tab. 3 / 4 / 5, so a novel class a model does not know yet counts at
    IoU 0 and the rows compare with the tables' and with each other. Its test means
    get their 95 % scan-bootstrap intervals (``test.interval``). With an upper-bound
    checkpoint among them, each checkpoint that knows every novel class also gets its test
    mIoU_novel as a share of the upper bound's (:func:`il_share`, ``share_of_upper``).
    """
    target, table = Path(out) / "il_metrics.json", Path(out) / "il_table.md"
    if (target.exists() or table.exists()) and not force:
        raise ConfigError(f"{target.parent} already holds IL results; pass --force or choose "
                          "another --out")
    split = get_split(world)
    val, test = open_dataset(data, "val"), open_dataset(data, "test")
    at = len(split.novel)
    rows, per_scan = {}, {}
    for path in checkpoints:
        model, payload = load_checkpoint(path, split=split)
        step = model.config.num_promoted if payload["stage"] != "upper" else at
        per_scan[path] = closed_confusion(model, test, split, at, device, max_scans,
                                          per_scan=True)
        rows[path] = {"stage": payload["stage"], "step": step, "scored_at": at,
                      "method": payload.get("train_config", {}).get("method"),
                      "val": il_metrics(model, val, split, at, device, max_scans),
                      "test": il_scores(per_scan[path], split, intervals=True)}
    upper = [p for p, r in rows.items() if r["stage"] == "upper"]
    for path, row in rows.items():
        if upper and row["stage"] != "upper" and row["step"] == len(split.novel):
            row["share_of_upper"] = il_share(per_scan[upper[0]], per_scan[path], split)
    result = {world: rows}
    write_json_atomic(target, result)
    write_bytes_atomic(table, il_rows_markdown(rows).encode())
    return result


def il_rows_markdown(rows: dict[str, dict]) -> str:
    """An :func:`evaluate_il` result's rows (one per checkpoint) as a Markdown table, the
    test means with their 95 % intervals in brackets."""

    def cell(r: dict, key: str) -> str:
        if r[key] is None or r[key] != r[key]:  # NaN: no class of this mean known / present
            return "–"
        return with_interval(r, key)

    lines = ["| Checkpoint | stage, method | novel classes known | val mIoU | val mIoU_novel | "
             "val mIoU_old | test mIoU | test mIoU_novel | test mIoU_old | test mIoU_novel, "
             "share of the upper bound's |", "|---|---|---|" + "---|" * 7]
    for path, row in rows.items():
        share = row.get("share_of_upper")
        kind = row["stage"] + (f", {row['method']}" if row["stage"] == "incremental" else "")
        lines.append(f"| {path} | {kind} | {row['step']} | " + " | ".join(
            cell(row[s], k) for s in ("val", "test") for k in ("miou", "miou_novel", "miou_old"))
            + " | " + (format_share(share) if share else "–") + " |")
    scored = ("Every checkpoint is scored over all the classes, the novel ones included, as "
              "Tab. 3 / 4 / 5 are: a novel class a model does not know yet counts at IoU 0.")
    return "\n".join(lines + ["", scored + " Test cells in brackets: the 95 % interval over "
                              "1,000 resamples of the test scans (scan bootstrap); the share's "
                              "interval is paired (the ratio on each resample)."]) + "\n"
