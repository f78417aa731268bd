"""The explorer, driven from code as nbval drives it: callbacks, caching, image, metrics."""

import numpy as np
import pytest
import torch

pytest.importorskip("ipywidgets")

from real_mini.data.dataset import open_dataset  # noqa: E402
from real_mini.data.taxonomy import get_split  # noqa: E402
from real_mini.data.worlds import get_world  # noqa: E402
from real_mini.model.network import ModelConfig, RealNet  # noqa: E402
from real_mini.widgets.explorer import (  # noqa: E402
    COLORINGS,
    Explorer,
    explore,
    threshold_metrics,
)
from real_mini.widgets.live import png_bytes  # noqa: E402


def _model(split, r: int) -> RealNet:
    torch.manual_seed(r)
    cfg = ModelConfig(num_classes=split.num_old, num_redundant=r, widths=(8, 16, 32),
                      feat_dim=16, **get_world("kitti").geometry)
    return RealNet(cfg).eval()


@pytest.fixture(scope="module")
def explorer(tiny_world) -> Explorer:
    split = get_split("kitti")
    data = open_dataset(tiny_world, "test")
    models = {"M_c": _model(split, 0), "M_o": _model(split, 3)}
    # the numpy renderer keeps these tests fast; Open3D from widget threads is tested in
    # test_rendering and, driven by a person's slider, in test_browser
    return explore(data, models, split, width=160, height=100, point_size=2,
                   backend_name="fallback")


def test_threshold_changes_image_and_metrics(explorer):
    explorer.set(stage="M_o", coloring="open-set", threshold=0.0)
    img0, text0 = explorer.image.value, explorer.text.value
    assert explorer.metrics()["recall"] == pytest.approx(1.0)  # everything flagged
    explorer.set(threshold=1.0)
    assert explorer.image.value != img0
    assert explorer.text.value != text0
    assert "λ_th = 1.00" in explorer.text.value
    assert explorer.metrics()["recall"] < 1.0


def test_observers_fire_on_widget_changes(explorer):
    n = explorer.renders
    explorer.threshold.value = 0.37  # as a slider move would
    assert explorer.wait()
    assert explorer.renders == n + 1
    assert "0.37" in explorer.text.value
    explorer.on_change({"name": "value"})
    assert explorer.wait()
    assert explorer.renders == n + 2


def test_a_drag_renders_the_latest_value_without_a_backlog(explorer, monkeypatch):
    import threading
    import time

    slow = explorer.render
    started = threading.Event()

    def render():
        started.set()
        time.sleep(0.2)  # a slow frame: the drag outruns it
        return slow()

    monkeypatch.setattr(explorer, "render", render)
    explorer.set(stage="M_o", coloring="open-set", threshold=0.5)
    started.clear()
    n = explorer.renders
    explorer.threshold.value = 0.01
    assert started.wait(5)
    for v in np.linspace(0.02, 0.9, 30):  # 30 values while the first frame draws
        explorer.threshold.value = round(float(v), 2)
    assert explorer.wait()
    assert explorer.renders - n <= 3, "stale slider values were rendered one by one"
    assert "λ_th = 0.90" in explorer.text.value
    shown = explorer.image.value
    monkeypatch.setattr(explorer, "render", slow)
    explorer.set(threshold=0.9)
    assert explorer.image.value == shown  # the last frame is the state the slider ended at


def test_a_failing_render_is_shown_in_the_widget_not_raised(explorer, monkeypatch):
    def broken():
        raise RuntimeError("driver lost")

    monkeypatch.setattr(explorer, "render", broken)
    explorer.azimuth.value = explorer.azimuth.value + 5
    assert explorer.wait()
    assert "driver lost" in explorer.text.value and "could not draw" in explorer.text.value
    assert explorer.error and "driver lost" in explorer.error
    monkeypatch.undo()
    explorer.azimuth.value = explorer.azimuth.value + 5  # the next move draws again
    assert explorer.wait()
    assert explorer.error is None and "precision" in explorer.text.value


def test_predictions_cached_per_scan_and_stage(explorer):
    explorer.set(scan=0, stage="M_c")
    n = len(explorer.cache)
    explorer.set(threshold=0.2, azimuth=30, elevation=60, distance=40)
    assert len(explorer.cache) == n  # sliders never re-run the model
    explorer.set(scan=1, stage="M_o")
    assert (1, "M_o") in explorer.cache._store


def test_every_coloring_renders(explorer):
    for c in COLORINGS:
        explorer.set(coloring=c)
        assert explorer.image.value[:8] == png_bytes(np.zeros((2, 2, 3), np.uint8))[:8]
        assert explorer.legend.value
    with pytest.raises(ValueError):
        explorer.set(zoom=3)


def test_threshold_metrics_match_unknown_prf(explorer):
    p = explorer.prediction
    m = threshold_metrics(p, 0.5)
    keep = p.gt >= 0
    flagged, unk = p.score[keep] >= 0.5, p.gt[keep] == 0
    tp = np.sum(flagged & unk)
    assert m["iou"] == pytest.approx(tp / max(np.sum(flagged | unk), 1))


def test_the_drawing_thread_ends_when_idle_and_comes_back(explorer, monkeypatch):
    import time

    from real_mini.widgets import live

    monkeypatch.setattr(live, "IDLE_EXIT_S", 0.2)
    explorer.elevation.value = 40  # the next wait of the drawing thread is a short one
    assert explorer.wait()
    deadline = time.monotonic() + 60
    while explorer._thread is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert explorer._thread is None, "an idle drawing thread keeps its explorer alive"
    n = explorer.renders
    explorer.elevation.value = 45  # a later move starts a new one
    assert explorer.wait() and explorer.renders == n + 1 and explorer._thread is not None


@pytest.fixture(scope="module")
def synthesis(tiny_world):
    from real_mini.widgets.synthesis import synthesis_view

    return synthesis_view(open_dataset(tiny_world, "train"), get_split("kitti"), width=160,
                          height=100, point_size=2, backend_name="fallback")


def test_synthesis_view_follows_p_syn_ranges_and_mode(synthesis):
    none = synthesis.set(p_syn=0.0).summary()
    assert none["resized"] == 0 and none["unknown_points"] == 0
    image0 = synthesis.image.value
    every = synthesis.set(p_syn=1.0, shrink=(0.3, 0.35), grow=(2.0, 2.2)).summary()
    assert every["resized"] == every["candidates"] > 0
    assert all(0.3 <= s <= 0.35 or 2.0 <= s <= 2.2 for s in every["scales"])
    assert synthesis.image.value != image0 and "resized" in synthesis.text.value
    assert every["grown_shift_m"] < 0 < every["shrunk_shift_m"]  # plain: sink and float
    ground = synthesis.set(mode="ground").summary()
    assert ground["grown_shift_m"] == pytest.approx(0, abs=1e-4)
    assert ground["shrunk_shift_m"] == pytest.approx(0, abs=1e-4)
    assert "ground" in synthesis.text.value
    with pytest.raises(ValueError, match="unknown controls"):
        synthesis.set(p_sin=0.5)


def test_synthesis_view_draws_on_its_thread_and_shows_failures(synthesis, monkeypatch):
    n = synthesis.renders
    synthesis.seed.value = synthesis.seed.value + 1  # an observer, as a slider move
    assert synthesis.wait() and synthesis.renders == n + 1 and synthesis.error is None

    def broken(*a, **k):
        raise RuntimeError("no renderer")

    monkeypatch.setattr(synthesis, "render", broken)
    synthesis.seed.value = synthesis.seed.value + 1
    assert synthesis.wait()
    assert "no renderer" in synthesis.error and "could not draw" in synthesis.text.value


def test_range_view_follows_width_channel_and_crop(tiny_world):
    from real_mini.data.worlds import get_world
    from real_mini.widgets.range_view import range_view

    rv = range_view(open_dataset(tiny_world, "test"), get_world("kitti").geometry)
    narrow = rv.stats()
    image0 = rv.image.value
    rv.set(width=2048)
    assert rv.stats()["points_per_pixel"] < narrow["points_per_pixel"]
    assert rv.image.value != image0 and "2048" in rv.text.value
    image1 = rv.image.value
    rv.set(channel="range", crop=(0.4, 0.6))
    assert rv.image.value != image1
    n = rv.renders
    rv.channel.value = "remission"  # an observer, as a person's change
    assert rv.wait() and rv.renders == n + 1 and rv.error is None


def test_discovery_view_follows_threshold_eps_and_min_points(tiny_world):
    from real_mini.widgets.discovery import discovery_view

    split = get_split("kitti")
    dv = discovery_view(open_dataset(tiny_world, "test"), _model(split, 3), split, step=1,
                        threshold=0.0)
    everything = dv.summary()
    assert everything["flagged"] == len(dv.dataset[0]) and everything["objects"] >= 1
    image0 = dv.image.value
    high = dv.set(threshold=float(np.quantile(dv.score(), 0.9))).summary()
    assert high["flagged"] < everything["flagged"] and dv.image.value != image0
    assert f"{high['objects']} objects" in dv.text.value
    strict = dv.set(min_points=60).summary()
    assert strict["objects"] <= high["objects"]
    n = dv.renders
    dv.eps.value = 2.0  # an observer, as a slider move
    assert dv.wait() and dv.renders == n + 1 and dv.error is None


def test_compare_view_links_threshold_point_and_plots(tiny_world):
    from real_mini.widgets.compare import compare_view

    split = get_split("kitti")
    m_i = _model(split, 3)
    m_i.promote(1)
    models = {"M_c": _model(split, 0), "M_o": _model(split, 3), "M_i": m_i}
    cv = compare_view(open_dataset(tiny_world, "test"), models, split,
                      thresholds={"M_c": 0.5, "M_o": 0.4, "M_i": 0.5}, width=160, height=100,
                      active="M_o")
    assert cv.model.value == "M_o" and cv.threshold.value == 0.4  # the slider starts on M_o
    with pytest.raises(ValueError, match="none of the models"):
        compare_view(open_dataset(tiny_world, "test"), models, split, active="M_x")
    probs = cv.point_probabilities()
    assert set(probs) == set(models)
    assert all(0.0 <= v <= 1.0 for d in probs.values() for v in d.values())
    assert "other-vehicle" in split.model_classes  # M_i's promoted class has a name
    image_o, plots = cv.images["M_o"].value, cv.plots.value
    cv.set(model="M_o", threshold=0.0)  # M_o flags every point
    assert cv.thresholds["M_o"] == 0.0 and cv.metrics("M_o")["shares"] == {"unknown": 1.0}
    assert cv.images["M_o"].value != image_o and cv.plots.value != plots
    cv.set(model="M_c")  # the slider now shows M_c's λ_th, M_o keeps its own
    assert cv.threshold.value == 0.5 and cv.thresholds["M_o"] == 0.0
    before = cv.chosen_point()
    cv.set(point=cv.point.max)
    assert cv.chosen_point() != before or cv.point.max == 0
    n = cv.renders
    cv.threshold.value = 0.9  # an observer, as a person's slider move
    assert cv.wait() and cv.renders == n + 1 and cv.error is None
    assert cv.thresholds["M_c"] == 0.9


def test_a_page_without_a_kernel_shows_the_widget_as_it_is(explorer):
    """The course site's kernels display each view with its state as HTML, which nbconvert
    shows; elsewhere (JupyterLab) a view displays as the plain widget."""
    import base64

    from nbconvert.filters.widgetsdatatypefilter import WidgetsDataTypeFilter

    explorer.set(stage="M_o", coloring="open-set", threshold=0.42)
    bundle = explorer.static_bundle()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    page = bundle["text/html"]
    assert base64.b64encode(explorer.image.value).decode() in page  # the picture drawn now
    assert "λ_th = 0.42" in page and ": <b>0.42</b>" in page  # its text, the slider's value
    # with no widget state saved (no kernel), nbconvert picks the HTML, not the view
    assert WidgetsDataTypeFilter({})(bundle) == ["text/html"]
    explorer.set(threshold=0.9)
    assert explorer.static_bundle()["text/html"] != page
