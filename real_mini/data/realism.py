"""How real do the synthetic worlds look? Scan statistics and a comparison table.

Used to tune the synthetic worlds against the real SemanticKITTI
scans in ``../shared/real_scans`` (class shares, range, rings, remission).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Taxonomy

RANGE_BINS = (0.0, 10.0, 20.0, 40.0, 60.0, 80.0, np.inf)
REMISSION_BINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0001)


def real_scans_dir() -> Path | None:
    """Folder of the real SemanticKITTI scans (``$REAL_MINI_REAL_SCANS`` wins), or None."""
    env = os.environ.get("REAL_MINI_REAL_SCANS")
    p = Path(env) if env else (
        Path(__file__).resolve().parents[2].parent / "shared" / "real_scans" / "semantickitti"
    )
    return p if (p / "sequences").is_dir() else None


def load_real_scans(root: Path | None = None) -> list[Scan]:
    """Read every ``sequences/*/velodyne/*.bin`` (+ ``labels``) below ``root``."""
    root = root or real_scans_dir()
    if root is None:
        return []
    scans = []
    for b in sorted((root / "sequences").glob("*/velodyne/*.bin")):
        pts = np.fromfile(b, dtype=np.float32).reshape(-1, 4)
        lab_path = b.parent.parent / "labels" / (b.stem + ".label")
        sem = inst = None
        if lab_path.exists():
            lab = np.fromfile(lab_path, dtype=np.uint32)
            sem, inst = lab & 0xFFFF, lab >> 16
        scans.append(Scan(points=pts, semantic=sem, instance=inst,
                          name=f"{b.parent.parent.name}/{b.stem}"))
    return scans


def estimate_ring(xyz: np.ndarray, n_beams: int = 64) -> np.ndarray:
    """Beam index from the point order: a new ring starts where the azimuth wraps around.

    KITTI stores points beam by beam with the azimuth phase growing from +x; a drop of
    more than half a turn marks the next beam. Falls back to elevation quantiles if the
    wrap count is implausible.
    """
    phase = np.mod(np.arctan2(xyz[:, 1], xyz[:, 0]), 2 * np.pi)
    starts = np.nonzero(np.diff(phase) < -np.pi)[0] + 1
    if starts.size:
        # jitter around the seam can wrap twice in a row; keep wraps far apart
        keep = np.r_[True, np.diff(starts) > 64]
        starts = starts[keep]
    if n_beams // 2 <= starts.size + 1 <= n_beams * 3 // 2:
        ring = np.zeros(len(xyz), dtype=np.int64)
        ring[starts] = 1
        return np.cumsum(ring).astype(np.int16)
    el = np.arctan2(xyz[:, 2], np.linalg.norm(xyz[:, :2], axis=1))
    order = np.argsort(-el, kind="stable")
    ring = np.empty(len(xyz), dtype=np.int64)
    ring[order] = np.arange(len(xyz)) * n_beams // max(1, len(xyz))
    return ring.astype(np.int16)


def scan_stats(scan: Scan, taxonomy: Taxonomy, n_beams: int = 64) -> dict:
    """Points, class shares (training classes), range, ring and remission histograms."""
    n = len(scan)
    out: dict = {"points": n}
    if scan.semantic is not None:
        lut = taxonomy.lut()
        sem = np.asarray(scan.semantic, dtype=np.int64)
        tid = np.where(sem < len(lut), lut[np.minimum(sem, len(lut) - 1)], -1)
        counts = np.bincount(np.clip(tid, 0, None), minlength=taxonomy.num_classes + 1)
        out["class_share"] = {"ignore": counts[0] / max(n, 1)} | {
            name: counts[i + 1] / max(n, 1) for i, name in enumerate(taxonomy.class_names)
        }
    r = np.linalg.norm(scan.xyz, axis=1)
    out["range_hist"] = np.histogram(r, bins=RANGE_BINS)[0] / max(n, 1)
    ring = scan.ring if scan.ring is not None else estimate_ring(scan.xyz, n_beams)
    out["points_per_ring"] = np.bincount(np.clip(ring, 0, n_beams - 1).astype(np.int64),
                                         minlength=n_beams)[:n_beams]
    out["remission_hist"] = np.histogram(scan.remission, bins=REMISSION_BINS)[0] / max(n, 1)
    return out


def _ring_rows(stats: list[dict]) -> dict[str, float]:
    ppr = np.mean([s["points_per_ring"] for s in stats], axis=0)
    k = len(ppr) // 4
    return {f"points/ring, beams {i * k}-{(i + 1) * k - 1}": float(ppr[i * k:(i + 1) * k].mean())
            for i in range(4)}


def _rows(stats: list[dict]) -> dict[str, float]:
    if not stats:
        return {}
    rows = {"points": float(np.mean([s["points"] for s in stats]))}
    if all("class_share" in s for s in stats):
        for c in stats[0]["class_share"]:
            rows[f"% {c}"] = 100 * float(np.mean([s["class_share"][c] for s in stats]))
    edges = RANGE_BINS
    for i in range(len(edges) - 1):
        hi = "inf" if np.isinf(edges[i + 1]) else f"{edges[i + 1]:g}"
        rows[f"% range {edges[i]:g}-{hi} m"] = 100 * float(
            np.mean([s["range_hist"][i] for s in stats]))
    rows |= _ring_rows(stats)
    e = REMISSION_BINS
    for i in range(len(e) - 1):
        rows[f"% remission {e[i]:g}-{min(e[i + 1], 1.0):g}"] = 100 * float(
            np.mean([s["remission_hist"][i] for s in stats]))
    return rows


def realism_table(synthetic_stats: list[dict], real_stats: list[dict]) -> str:
    """Markdown table: mean of each statistic, synthetic KITTI world vs real scans."""
    syn, real = _rows(synthetic_stats), _rows(real_stats)
    lines = [f"| statistic | synthetic (n={len(synthetic_stats)}) | real (n={len(real_stats)}) |",
             "|---|---:|---:|"]
    for key in list(syn) + [k for k in real if k not in syn]:
        a = f"{syn[key]:.2f}" if key in syn else "-"
        b = f"{real[key]:.2f}" if key in real else "-"
        if key == "points" or key.startswith("points/"):
            a = f"{syn[key]:.0f}" if key in syn else "-"
            b = f"{real[key]:.0f}" if key in real else "-"
        lines.append(f"| {key} | {a} | {b} |")
    return "\n".join(lines)


#: points per object are compared for objects whose centre lies in this range band (m)
OBJECT_BAND = (10.0, 20.0)


def class_profiles(scans: list[Scan], taxonomy: Taxonomy, min_points: int = 5) -> dict:
    """Per training class, over ``scans``: the share of the labelled points, the horizontal
    range and the height (z in the sensor frame) at the 10th / 50th / 90th percentile, the
    median remission, and the median point count of the objects whose centre lies in
    :data:`OBJECT_BAND` (objects = instance ids with at least ``min_points`` points; stuff
    has none).

    What the marginal table of :func:`realism_table` cannot show: whether a class sits at
    the right distance and height, reflects like its real counterpart, and is sampled as
    densely as a real object of its size.
    """
    lut = taxonomy.lut()
    per = {name: {"xyz": [], "rem": [], "objects": []} for name in taxonomy.class_names}
    total = 0
    for scan in scans:
        if scan.semantic is None:
            continue
        sem = np.asarray(scan.semantic, dtype=np.int64)
        tid = np.where(sem < len(lut), lut[np.minimum(sem, len(lut) - 1)], 0)
        total += int((tid > 0).sum())
        inst = (np.zeros(len(sem), np.int64) if scan.instance is None
                else np.asarray(scan.instance, dtype=np.int64))
        for c in np.unique(tid[tid > 0]):
            name = taxonomy.class_names[c - 1]
            m = tid == c
            per[name]["xyz"].append(scan.xyz[m])
            per[name]["rem"].append(scan.remission[m])
            ids, counts = np.unique(inst[m], return_counts=True)
            for i, n in zip(ids, counts, strict=True):
                if i == 0 or n < min_points:
                    continue
                centre = scan.xyz[m][inst[m] == i].mean(0)
                if OBJECT_BAND[0] <= np.linalg.norm(centre[:2]) < OBJECT_BAND[1]:
                    per[name]["objects"].append(int(n))
    out = {}
    for name, d in per.items():
        if not d["xyz"]:
            continue
        xyz, rem = np.concatenate(d["xyz"]), np.concatenate(d["rem"])
        rng = np.linalg.norm(xyz[:, :2], axis=1)
        out[name] = {
            "share": len(xyz) / max(total, 1),
            "range": np.percentile(rng, [10, 50, 90]).tolist(),
            "z": np.percentile(xyz[:, 2], [10, 50, 90]).tolist(),
            "remission": float(np.median(rem)),
            "objects": len(d["objects"]),
            "object_points": float(np.median(d["objects"])) if d["objects"] else None,
        }
    return out


def class_profile_table(synthetic: dict, real: dict) -> str:
    """Markdown: one row per class present in both profiles, each cell "synthetic / real"
    (percentile triples "synthetic ‖ real")."""
    lo, hi = (f"{v:g}" for v in OBJECT_BAND)
    lines = ["| class | % of labelled points | horizontal range p10 / p50 / p90 (m) "
             "| z p10 / p50 / p90 (m) "
             f"| median remission | points per object at {lo}-{hi} m (objects) |",
             "|---|---|---|---|---|---|"]

    def trio(v: list[float]) -> str:
        return " / ".join(f"{x:.1f}" for x in v)

    def objects(p: dict) -> str:
        return "–" if p["object_points"] is None else f"{p['object_points']:.0f} ({p['objects']})"

    for name in (n for n in synthetic if n in real):
        s, r = synthetic[name], real[name]
        lines.append(f"| {name} | {100 * s['share']:.1f} / {100 * r['share']:.1f} "
                     f"| {trio(s['range'])} ‖ {trio(r['range'])} "
                     f"| {trio(s['z'])} ‖ {trio(r['z'])} "
                     f"| {s['remission']:.2f} / {r['remission']:.2f} "
                     f"| {objects(s)} / {objects(r)} |")
    return "\n".join(lines)
