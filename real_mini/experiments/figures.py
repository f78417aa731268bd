"""``real-mini figures``: the foundation figures of ``renders/``, headless and deterministic.

* ``world_vs_real.png``: a synthetic KITTI-world scan next to a real SemanticKITTI
  scan, same camera, same palette (``world_synthetic.png``, the synthetic scan
  alone, where ``shared/real_scans`` is missing);
* ``worlds_birdseye.png``: both synthetic worlds from above;
* ``cameras.png``: one scan through the three cameras (chase, bird's-eye, orbit);
* ``remission.png``: the remission channel with its colour bar.
"""

from __future__ import annotations

from pathlib import Path

from real_mini.data.realism import load_real_scans
from real_mini.data.taxonomy import NUSCENES, SEMANTIC_KITTI
from real_mini.data.world import generate_scan, world_config
from real_mini.rendering import Camera, panels, render_scan, save_png, scan_colors
from real_mini.rendering.views import class_legend


def foundation_figures(out: str | Path = "renders", seed: int = 0) -> list[Path]:
    out = Path(out)
    written = []
    kitti = generate_scan(world_config("kitti"), seed)
    nus = generate_scan(world_config("nuscenes"), seed)
    chase = Camera.chase()
    real = load_real_scans()
    scans, titles = [kitti], [f"synthetic KITTI world, seed {seed} ({len(kitti):,} points)"]
    if real:
        r = next((s for s in real if s.name.startswith("08")), real[0])
        scans.append(r)
        titles.append(f"real SemanticKITTI {r.name} ({len(r):,} points)")
    images = [render_scan(s, SEMANTIC_KITTI, "label", chase) for s in scans]
    fig = panels(images, titles, legend=class_legend(SEMANTIC_KITTI, scans))
    # without the real scans the comparison cannot be drawn: never replace the committed one
    written.append(save_png(fig, out / ("world_vs_real.png" if real else "world_synthetic.png")))

    bev = [render_scan(kitti, SEMANTIC_KITTI, "label", Camera.birdseye(kitti.xyz), point_size=2),
           render_scan(nus, NUSCENES, "label", Camera.birdseye(nus.xyz), point_size=3)]
    fig = panels(bev, ["KITTI-like world, HDL-64E-like sensor",
                       "nuScenes-like world, HDL-32E-like sensor"],
                 panel_legends=[class_legend(SEMANTIC_KITTI, [kitti]),
                                class_legend(NUSCENES, [nus])])
    written.append(save_png(fig, out / "worlds_birdseye.png"))

    cams = [("chase view", chase), ("bird's-eye view", Camera.birdseye(kitti.xyz)),
            ("orbit: azimuth 135°, elevation 30°", Camera.orbit(135, 30, 35))]
    imgs = [render_scan(kitti, SEMANTIC_KITTI, "label", cam) for _, cam in cams]
    fig = panels(imgs, [c[0] for c in cams], legend=class_legend(SEMANTIC_KITTI, [kitti]))
    written.append(save_png(fig, out / "cameras.png"))
    img = render_scan(kitti, SEMANTIC_KITTI, "remission", chase)
    fig = panels([img], ["remission channel (material x incidence angle)"],
                 colorbar=scan_colors(kitti, SEMANTIC_KITTI, "remission")[1])
    written.append(save_png(fig, out / "remission.png"))
    return written


def experiment_figures(results: str | Path, out: str | Path = "renders",
                       device: str = "cpu") -> list[Path]:
    """Redraw the OSeg / IL figures of a ``real-mini reproduce`` folder from its checkpoints."""
    import json

    from real_mini.experiments.incremental import il_figures
    from real_mini.experiments.oseg import oseg_figures

    results, written = Path(results), []
    for path in sorted(results.glob("oseg_*.json")):
        oseg = json.loads(path.read_text())
        written += oseg_figures(oseg, Path(out), device)
        il_path = results / f"il_{oseg['world']}.json"
        if il_path.is_file():
            written += il_figures(json.loads(il_path.read_text()), oseg, Path(out), device)
    return written
