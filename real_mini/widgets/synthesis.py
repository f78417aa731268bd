"""Unknown-object synthesis (paper Sec. 4.2) under a student's hands, rendered off-screen.

Sliders for p_syn, the shrink and grow ranges of the factor, the seed of the
draw, plain vs ground-aware resizing and the camera; every change draws the
synthesis again with :func:`real_mini.training.synthesis.synthesize_unknowns`
(the trainer's own function) and re-renders the scan, unknown in pink. The
text beside the picture says what was resized and how far the lowest points
of the grown and of the shrunk objects moved (into the ground: < 0, floating: > 0).

Driven from code as nbval drives it::

    sv = synthesis_view(dataset, split)
    sv.set(p_syn=1.0, grow=(2.0, 3.0), mode="ground")
    sv.summary()      # {'resized': ..., 'candidates': ..., 'scales': [...], ...}
"""

from __future__ import annotations

import html
import math

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.taxonomy import Split
from real_mini.rendering.camera import Camera
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import prediction_colors, prediction_legend
from real_mini.training.synthesis import GROW, MODES, SHRINK, Synthesis, synthesize_unknowns
from real_mini.widgets.live import LiveView, fallback_note, png_bytes, swatches_html

#: the trainer's ``min_points``: smaller objects are never resized
MIN_POINTS = 20


class SynthesisView(LiveView):
    """The widget box; :meth:`set` and the observers drive it from code."""

    CONTROLS = ("scan", "p_syn", "shrink", "grow", "mode", "seed", "azimuth", "distance")

    def __init__(self, dataset: LidarDataset, split: Split, width: int = 960,
                 height: int = 600, point_size: float = 3.0,
                 backend_name: str | None = None) -> None:
        import ipywidgets as w

        super().__init__()
        self.dataset, self.split = dataset, split
        self.width, self.height, self.point_size = width, height, point_size
        self.backend_name = backend_name  # None: the process-wide renderer (Open3D if it works)
        self._labels: dict[int, np.ndarray] = {}
        self.scan = w.Dropdown(options=[(n, i) for i, n in enumerate(dataset.names())], value=0,
                               description="scan")
        self.p_syn = w.FloatSlider(value=0.5, min=0.0, max=1.0, step=0.05, description="p_syn",
                                   continuous_update=False)
        self.shrink = w.FloatRangeSlider(value=SHRINK, min=0.1, max=1.0, step=0.05,
                                         description="shrink", continuous_update=False)
        self.grow = w.FloatRangeSlider(value=GROW, min=1.0, max=4.0, step=0.1,
                                       description="grow", continuous_update=False)
        self.mode = w.ToggleButtons(options=list(MODES), value="plain", description="resize")
        self.seed = w.IntSlider(value=0, min=0, max=99, description="seed",
                                continuous_update=False)
        self.azimuth = w.FloatSlider(value=self._sensor_side(0), min=-180, max=180, step=5,
                                     description="azimuth", continuous_update=False)
        self.distance = w.FloatSlider(value=40, min=5, max=120, step=1, description="distance",
                                      continuous_update=False)
        self.image = w.Image(format="png", width=width, height=height)
        self.text = w.HTML()
        self.legend = w.HTML()
        for name in self.CONTROLS:
            getattr(self, name).observe(self.on_change, names="value")
        controls = w.HBox([w.VBox([self.scan, self.p_syn, self.shrink, self.grow]),
                           w.VBox([self.mode, self.seed, self.azimuth, self.distance])])
        self.widget = w.VBox([controls, self.text, self.image, self.legend])
        self.refresh()

    # ------------------------------------------------------------------ state
    def labels(self, scan_index: int) -> np.ndarray:
        """Training labels of a scan (model ids; the novel class is void)."""
        if scan_index not in self._labels:
            self._labels[scan_index] = model_labels(self.dataset[scan_index], self.split,
                                                    "closed")
        return self._labels[scan_index]

    def _syn_points(self, scan_index: int) -> np.ndarray:
        return np.isin(self.labels(scan_index), self.split.model_ids(self.split.k_syn))

    def _sensor_side(self, scan_index: int) -> float:
        """Azimuth that looks at the K_syn objects from the sensor's side."""
        m = self._syn_points(scan_index)
        if not m.any():
            return 180.0
        c = self.dataset[scan_index].xyz[m].mean(0)
        return float(round(math.degrees(math.atan2(-c[1], -c[0])) / 5) * 5)

    def synthesis(self) -> Synthesis:
        """The current draw: the trainer's synthesis with the sliders' values."""
        scan = self.dataset[self.scan.value]
        return synthesize_unknowns(
            scan.points, self.labels(self.scan.value), scan.instance,
            self.split.model_ids(self.split.k_syn), np.random.default_rng(self.seed.value),
            p_syn=self.p_syn.value, min_points=MIN_POINTS, mode=self.mode.value,
            shrink=tuple(self.shrink.value), grow=tuple(self.grow.value))

    def summary(self) -> dict:
        """What the current draw did: objects resized of the candidates (K_syn objects of at
        least ``MIN_POINTS`` points), their factors, and how far the lowest point of the
        grown and of the shrunk ones moved on average (m; 0 when there is none)."""
        scan, res = self.dataset[self.scan.value], self.synthesis()
        keep = self._syn_points(self.scan.value) & (scan.instance > 0)
        _, counts = np.unique(scan.instance[keep], return_counts=True)
        shift = np.array([res.points[scan.instance == i, 2].min()
                          - scan.xyz[scan.instance == i, 2].min() for i in res.instances])
        grown = res.scales > 1

        def mean(x: np.ndarray) -> float:
            return float(x.mean()) if x.size else 0.0

        return {"resized": int(res.scales.size),
                "candidates": int((counts >= MIN_POINTS).sum()),
                "scales": [round(float(s), 2) for s in res.scales],
                "unknown_points": int(res.mask.sum()),
                "grown_shift_m": mean(shift[grown]) if shift.size else 0.0,
                "shrunk_shift_m": mean(shift[~grown]) if shift.size else 0.0}

    def camera(self) -> Camera:
        m = self._syn_points(self.scan.value)
        xyz = self.dataset[self.scan.value].xyz
        c = xyz[m].mean(0) if m.any() else np.zeros(3)
        return Camera.orbit(self.azimuth.value, 30.0, self.distance.value,
                            center=(float(c[0]), float(c[1]), float(c[2])))

    def render(self, res: Synthesis | None = None) -> np.ndarray:
        """The current view as an (H, W, 3) uint8 image."""
        res = res or self.synthesis()
        return render_points(res.points[:, :3], prediction_colors(res.labels, self.split),
                             self.camera(), self.width, self.height, self.point_size,
                             backend_name=self.backend_name)

    def refresh(self) -> None:
        """Draw the synthesis again and re-render for the current controls."""
        with self._draw_lock:
            res = self.synthesis()
            s = self.summary()
            image = png_bytes(self.render(res))
            name = " / ".join(self.split.k_syn)
            factors = ", ".join(f"{x:g}" for x in s["scales"]) or "none"
            text = (f"<b>{s['resized']} of {s['candidates']} {html.escape(name)} objects "
                    f"resized</b> (p_syn = {self.p_syn.value:.2f}, {self.mode.value}) · "
                    f"factors: {factors} · {s['unknown_points']} points now unknown · lowest "
                    f"point moved {s['grown_shift_m']:+.2f} m (grown, on average), "
                    f"{s['shrunk_shift_m']:+.2f} m (shrunk): &lt; 0 sunk into the ground, "
                    f"&gt; 0 floating")
            text += fallback_note(self.backend_name)
            self.legend.value = swatches_html(prediction_legend([res.labels], self.split))
            self.image.value = image
            self.text.value = text
            self.renders += 1

    def snapshot(self):
        """The current view as a matplotlib figure with title and class legend (static)."""
        from real_mini.rendering.figures import panels

        res = self.synthesis()
        title = (f"p_syn = {self.p_syn.value:.2f}, shrink {tuple(self.shrink.value)}, "
                 f"grow {tuple(self.grow.value)}, {self.mode.value}: "
                 f"{res.scales.size} object(s) resized")
        return panels([self.render(res)], [title],
                      legend=prediction_legend([res.labels], self.split), panel_width=8.0)


def synthesis_view(dataset: LidarDataset, split: Split, **kwargs) -> SynthesisView:
    """Build a :class:`SynthesisView` (display it by leaving it last in a cell)."""
    return SynthesisView(dataset, split, **kwargs)
