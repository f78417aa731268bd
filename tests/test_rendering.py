"""Cameras, colours, both renderers, figures and atomic PNG writing."""

from __future__ import annotations

import colorsys
import os
import signal
import threading
import warnings

import numpy as np
import pytest
from PIL import Image

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import KITTI_SPLIT, SEMANTIC_KITTI, UNKNOWN_RGB
from real_mini.errors import ConfigError, RenderError
from real_mini.rendering import (
    IGNORE_RGB,
    Camera,
    backend,
    highlight,
    label_colors,
    legend_for,
    panels,
    render_points,
    render_scan,
    save_png,
    scan_colors,
    score_colors,
)
from real_mini.rendering import renderer as renderer_mod
from real_mini.rendering import server as server_mod
from real_mini.rendering.renderer import fallback_reason

# Every Open3D render in this file uses one size, so the process-wide renderer
# is not resampled when this file runs alone.
W, H = 320, 240
GREY = (150, 150, 150)
BLOBS = {  # centre -> colour; dense cubes of 1.2 m in front of the chase camera
    (8.0, 3.0, -1.0): (255, 0, 0),
    (12.0, -3.0, -1.0): (0, 0, 255),
    (16.0, 1.0, 0.0): (245, 150, 100),  # a palette mid-tone: no sRGB drift allowed
}


def _scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = 8000
    ground = np.c_[rng.uniform(0, 30, n), rng.uniform(-10, 10, n), np.full(n, -1.7)]
    xyz, rgb = [ground], [np.tile(GREY, (n, 1))]
    for c, col in BLOBS.items():
        xyz.append(np.asarray(c) + rng.uniform(-0.6, 0.6, (3000, 3)))
        rgb.append(np.tile(col, (3000, 1)))
    return np.vstack(xyz), np.vstack(rgb).astype(np.uint8)


def _centroid(img: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    rows, cols = np.nonzero((img == np.asarray(rgb, np.uint8)).all(axis=2))
    assert len(rows) > 20, f"colour {rgb} is (almost) absent from the image"
    return np.array([cols.mean(), rows.mean()])


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


CAM = Camera.chase(distance=6.0, height=4.0, look_ahead=10.0)


@pytest.fixture(scope="module")
def o3d_ready() -> None:
    if backend() != "open3d":
        pytest.skip("Open3D offscreen rendering is not available here")


# ------------------------------------------------------------------ camera
def test_camera_projection_conventions() -> None:
    uv, z = CAM.project(np.array([CAM.center]), W, H)
    assert np.allclose(uv[0], [W / 2, H / 2]) and z[0] > 0
    # chase: +y (left of the car) lands left of the image centre
    uv, _ = CAM.project(np.array([[10.0, 5.0, -1.7], [10.0, -5.0, -1.7]]), W, H)
    assert uv[0, 0] < W / 2 < uv[1, 0]
    # bird's-eye: forward (+x) points up in the image, the scene fits
    xyz, _ = _scene()
    bev = Camera.birdseye(xyz, percentile=0)
    uv, _ = bev.project(xyz, W, H)
    assert (uv >= -1).all() and (uv[:, 0] <= W + 1).all() and (uv[:, 1] <= H + 1).all()
    uv, _ = bev.project(np.array([[25.0, 0.0, -1.7], [5.0, 0.0, -1.7]]), W, H)
    assert uv[0, 1] < uv[1, 1]
    # orbit: distance kept; straight down is still a valid view
    cam = Camera.orbit(180, 30, 20, center=(1, 2, 3))
    assert np.isclose(np.linalg.norm(np.subtract(cam.eye, cam.center)), 20)
    assert cam.eye[0] < 1  # azimuth 180 = behind
    s, u, f = Camera.orbit(0, 90, 10).basis()
    assert np.allclose([s @ u, s @ f, u @ f], 0, atol=1e-9)
    # behind the camera -> NaN
    uv, z = CAM.project(np.array([[-50.0, 0, 0]]), W, H)
    assert z[0] < 0 and np.isnan(uv).all()


# ------------------------------------------------------------------ colours
def test_colors() -> None:
    pal = SEMANTIC_KITTI.palette_array()
    c = label_colors(np.array([1, -1, 9, 99]), pal)
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    assert tuple(c[0]) == tuple(pal[1]) and tuple(c[2]) == tuple(pal[9])
    assert tuple(c[1]) == IGNORE_RGB == tuple(c[3])
    mp = KITTI_SPLIT.model_palette()
    assert tuple(label_colors(np.array([0]), mp)[0]) == UNKNOWN_RGB

    s = score_colors(np.array([0.0, 0.5, 1.0, np.nan]))
    assert s.dtype == np.uint8 and s.shape == (4, 3)
    assert tuple(s[3]) == IGNORE_RGB and tuple(s[0]) != tuple(s[2])
    # explicit limits clip
    assert np.array_equal(score_colors(np.array([-5.0, 5.0]), vmin=0, vmax=1),
                          score_colors(np.array([0.0, 1.0])))

    base = np.tile(np.array([[255, 0, 255]], np.uint8), (3, 1))
    h = highlight(base, np.array([True, False, False]), dim=1.0)
    assert tuple(h[0]) == UNKNOWN_RGB and tuple(h[1]) == (225, 225, 225)
    assert np.array_equal(highlight(base, np.zeros(3, bool)), base)
    with pytest.raises(ValueError):
        highlight(base, np.zeros(2, bool))


# ------------------------------------------------------------------ renderers
def _check_image(img: np.ndarray, width: int = W, height: int = H) -> None:
    assert img.shape == (height, width, 3) and img.dtype == np.uint8
    assert (img != 255).any(axis=2).mean() > 0.05, "image is (almost) blank"


def _expected_centroids() -> dict:
    out = {}
    for c, col in BLOBS.items():
        uv, _ = CAM.project(np.array([c]), W, H)
        out[col] = uv[0]
    return out


def test_fallback_render() -> None:
    xyz, rgb = _scene()
    img = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="fallback")
    _check_image(img)
    for col, uv in _expected_centroids().items():
        assert np.linalg.norm(_centroid(img, col) - uv) < 4
        assert tuple(img[int(uv[1]), int(uv[0])]) == col
    assert tuple(img[0, 0]) == (255, 255, 255)  # sky
    # nearer points win: the red cube hides the ground behind it
    assert tuple(img[int(_expected_centroids()[(255, 0, 0)][1]),
                     int(_expected_centroids()[(255, 0, 0)][0])]) == (255, 0, 0)
    # background colour and empty input
    empty = render_points(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), CAM, W, H,
                          background=(0, 0, 0), backend_name="fallback")
    assert not empty.any()
    with pytest.raises(ValueError):
        render_points(xyz, rgb.astype(np.float32), CAM, W, H, backend_name="fallback")


def test_open3d_render_matches_fallback(o3d_ready: None) -> None:
    xyz, rgb = _scene()
    img = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="open3d")
    _check_image(img)
    again = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="open3d")
    assert np.array_equal(img, again), "repeated Open3D renders differ"
    ref = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="fallback")
    for col in BLOBS.values():
        assert np.linalg.norm(_centroid(img, col) - _centroid(ref, col)) < 3
    assert tuple(img[0, 0]) == (255, 255, 255)


def test_open3d_other_size_reuses_renderer(o3d_ready: None) -> None:
    xyz, rgb = _scene()
    render_points(xyz, rgb, CAM, W, H, backend_name="open3d")
    img = render_points(xyz, rgb, CAM, 200, 100, backend_name="open3d")
    _check_image(img, 200, 100)
    ref = render_points(xyz, rgb, CAM, 200, 100, backend_name="fallback")
    for col in BLOBS.values():
        assert np.linalg.norm(_centroid(img, col) - _centroid(ref, col)) < 3
    assert server_mod.server().started == 1


def test_open3d_renders_from_any_thread(o3d_ready: None) -> None:
    """Filament aborts a process whose renderer is used from a thread that did not create
    it; a widget callback in Jupyter runs on such a thread."""
    xyz, rgb = _scene()
    main = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="open3d")
    out: dict = {}

    def work(i: int) -> None:
        out[i] = render_points(xyz, rgb, CAM, W, H, point_size=2, backend_name="open3d")

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(out) == [0, 1, 2]
    assert all(np.array_equal(img, main) for img in out.values())


def test_open3d_memory_stays_flat_over_300_renders(o3d_ready: None, monkeypatch) -> None:
    """render_to_image leaks in Open3D itself; the child is recycled before it grows far,
    and a recycled child draws the same pixels."""
    monkeypatch.setattr(server_mod, "RECYCLE_MB", 200.0)  # a few MB leak per frame
    xyz, rgb = _scene()
    srv = server_mod.RenderServer()
    try:
        first = srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))
        parent0, peak = _rss_mb(), 0.0
        for i in range(300):
            img = srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))
            peak = max(peak, srv.rss_mb - srv.base_rss_mb)
            if i % 50 == 0:
                assert np.array_equal(img, first), f"render {i} differs after recycling"
        parent_growth = _rss_mb() - parent0
    finally:
        srv.stop()
    assert srv.started >= 2, "the child was never recycled"
    # one frame past the limit, plus what the first frame allocates once
    assert peak < server_mod.RECYCLE_MB + 100, f"child grew by {peak:.0f} MB"
    assert parent_growth < 0.05 * 300, f"this process grew by {parent_growth:.0f} MB"


def test_a_dead_render_process_costs_no_image(o3d_ready: None) -> None:
    xyz, rgb = _scene()
    srv = server_mod.RenderServer()
    try:
        ref = srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))
        os.kill(srv._proc.pid, signal.SIGABRT)  # as a driver's abort would
        srv._proc.wait()
        with pytest.raises(RenderError, match="status -6"):
            srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))
        again = srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))  # a fresh child
        assert np.array_equal(again, ref) and srv.started == 2
    finally:
        srv.stop()


def test_open3d_failing_twice_falls_back_with_a_reason(monkeypatch) -> None:
    calls = []

    def broken(*args):
        calls.append(1)
        raise RenderError("Open3D rendering: the render process ended with status -6")

    monkeypatch.setattr(renderer_mod, "_backend", "open3d")
    monkeypatch.setattr(renderer_mod, "_warned", False)
    monkeypatch.setattr(renderer_mod, "_reason", None)
    monkeypatch.setattr(renderer_mod, "_render_open3d", broken)
    xyz, rgb = _scene()
    with pytest.warns(RuntimeWarning, match="status -6"):
        img = render_points(xyz, rgb, CAM, W, H)
    assert len(calls) == 2  # one retry with a fresh child, then the fallback
    _check_image(img)
    assert renderer_mod.backend() == "fallback" and "status -6" in fallback_reason()
    with pytest.raises(RenderError):  # asked for Open3D by name: no silent fallback
        render_points(xyz, rgb, CAM, W, H, backend_name="open3d")


def test_render_scan_colourings() -> None:
    xyz, _ = _scene()
    raw = np.full(len(xyz), 40)  # road
    raw[-3000:] = 10  # car
    raw[:100] = 300  # not in the learning map
    pts = np.c_[xyz, np.linspace(0, 1, len(xyz))].astype(np.float32)
    scan = Scan(pts, raw)
    rgb, bar = scan_colors(scan, SEMANTIC_KITTI)
    pal = SEMANTIC_KITTI.palette_array()
    assert bar is None and tuple(rgb[-1]) == tuple(pal[1]) and tuple(rgb[0]) == IGNORE_RGB
    assert tuple(rgb[200]) == tuple(pal[9])
    img = render_scan(scan, SEMANTIC_KITTI, camera=CAM, width=W, height=H,
                      backend_name="fallback")
    _check_image(img)
    assert ((img == pal[1]).all(axis=2)).sum() > 20
    for mode in ("remission", "height", "range"):
        rgb, bar = scan_colors(scan, None, mode)
        assert rgb.shape == (len(scan), 3) and bar["vmax"] > bar["vmin"]
    with pytest.raises(ConfigError):
        scan_colors(Scan(pts), SEMANTIC_KITTI, "label")
    with pytest.raises(ConfigError):
        scan_colors(scan, SEMANTIC_KITTI, "colour")


def test_backend_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(renderer_mod, "_backend", None)
    monkeypatch.setenv("REAL_MINI_RENDERER", "fallback")
    assert backend() == "fallback"
    monkeypatch.setattr(renderer_mod, "_backend", None)
    monkeypatch.setenv("REAL_MINI_RENDERER", "vulkan")
    with pytest.raises(ConfigError):
        backend()
    # a failed probe falls back and warns exactly once
    monkeypatch.delenv("REAL_MINI_RENDERER")
    monkeypatch.setattr(renderer_mod, "_backend", None)
    monkeypatch.setattr(renderer_mod, "_warned", False)
    monkeypatch.setattr(renderer_mod, "_probe_open3d", lambda: (False, "no Vulkan"))
    with pytest.warns(RuntimeWarning, match="no Vulkan"):
        assert backend() == "fallback"
    monkeypatch.setattr(renderer_mod, "_backend", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert backend() == "fallback"


# ------------------------------------------------------------------ figures
def test_data_palettes_tell_near_twin_classes_apart() -> None:
    """Data-view figures (labels, legends) keep each data set's palette, but no two classes
    share a colour: SemanticKITTI paints traffic-sign in person's red, nuScenes trailer in
    car's orange."""
    from itertools import combinations

    from real_mini.data.taxonomy import NUSCENES
    from real_mini.rendering.colors import TWIN_DIST, distinct_palette

    for tax, keep, twin, of in ((SEMANTIC_KITTI, "car", "traffic-sign", "person"),
                                (NUSCENES, "car", "trailer", "car")):
        raw, pal = tax.palette_array(), distinct_palette(tax.palette_array())
        k = tax.train_id
        assert np.linalg.norm(raw[k(twin)].astype(float) - raw[k(of)]) < TWIN_DIST
        assert tuple(pal[k(keep)]) == tuple(raw[k(keep)])  # the first of a pair keeps its own
        assert all(np.linalg.norm(pal[i].astype(float) - pal[j]) >= TWIN_DIST
                   for i, j in combinations(range(1, len(pal)), 2))
    scan = Scan(np.zeros((2, 4), np.float32), np.array([80, 81]))  # raw pole, traffic-sign
    rgb, _ = scan_colors(scan, SEMANTIC_KITTI)
    assert tuple(rgb[1]) == tuple(distinct_palette(SEMANTIC_KITTI.palette_array())[
        SEMANTIC_KITTI.train_id("traffic-sign")])


def test_panels_and_atomic_save(tmp_path) -> None:
    xyz, rgb = _scene()
    img = render_points(xyz, rgb, CAM, W, H, backend_name="fallback")
    names = ("car", "road")
    pal = SEMANTIC_KITTI.palette_array()
    leg = legend_for(names, pal[[SEMANTIC_KITTI.train_id(n) for n in names]])
    assert leg[0] == ("car", tuple(int(v) for v in pal[1]))
    fig = panels([img, img], ["a", "b"], legend=leg,
                 colorbar={"cmap": "viridis", "vmin": 0, "vmax": 1, "label": "score"})
    out = save_png(fig, tmp_path / "deep" / "er" / "fig.png")
    assert out.exists()
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 2 * W
    arr_path = save_png(img, tmp_path / "deep" / "img.png")
    assert np.array_equal(np.asarray(Image.open(arr_path).convert("RGB")), img)
    # overwrite in place; no temporary files left behind
    save_png(img[::2, ::2].copy(), arr_path)
    assert Image.open(arr_path).size == (W // 2, H // 2)
    leftovers = [p.name for p in tmp_path.rglob("*") if p.is_file()]
    assert sorted(leftovers) == ["fig.png", "img.png"]
    with pytest.raises(ValueError):
        save_png(img.astype(np.float32), tmp_path / "bad.png")
    assert not any(p.name.startswith(".bad") for p in tmp_path.iterdir())
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("world", ["kitti", "nuscenes"])
def test_figure_palette_keeps_pink_for_unknown_and_every_class_apart(world):
    from real_mini.data.taxonomy import UNKNOWN, UNKNOWN_RGB, get_split
    from real_mini.rendering.views import figure_palette

    split = get_split(world)
    raw = figure_palette(split)
    assert raw.dtype == np.uint8 and raw.shape == split.model_palette().shape
    pal = raw.astype(np.int64)
    assert tuple(pal[UNKNOWN]) == UNKNOWN_RGB
    known = np.delete(pal, UNKNOWN, axis=0)
    # the limits of the docs (decisions.md, Figures), not the module's constants
    assert (np.linalg.norm(known - np.asarray(UNKNOWN_RGB), axis=1) >= 112).all()
    pink_hue = colorsys.rgb_to_hls(*(np.asarray(UNKNOWN_RGB) / 255))[0] * 360
    for rgb in known:  # nor of the pink's hue while saturated and bright
        hue, light, sat = colorsys.rgb_to_hls(*(rgb / 255))
        gap = abs((hue * 360 - pink_hue + 180) % 360 - 180)
        assert gap >= 30 or sat < 0.5 or light < 0.4, tuple(rgb)
    gaps = np.linalg.norm(known[:, None] - known[None], axis=2)[np.triu_indices(len(known), 1)]
    assert gaps.min() >= 60
    # a class that is neither pinkish nor a twin keeps its data set's colour
    own = split.model_palette().astype(np.int64)
    car = split.model_classes.index("car")
    assert (pal[car] == own[car]).all()


def test_prediction_colours_dim_the_old_classes_only():
    """An IL figure is about the novel classes: they keep their full colour, as the unknown
    pink does, so the KITTI world's other-vehicle is not truck's lavender."""
    from real_mini.data.taxonomy import IGNORE, UNKNOWN, UNKNOWN_RGB, get_split
    from real_mini.rendering.views import figure_palette, prediction_colors

    split = get_split("kitti")
    truck, other = split.model_classes.index("truck"), split.model_classes.index("other-vehicle")
    pal = figure_palette(split)
    rgb = prediction_colors(np.array([UNKNOWN, truck, other, IGNORE]), split).astype(np.int64)
    assert tuple(rgb[0]) == UNKNOWN_RGB and (rgb[2] == pal[other]).all()
    assert not (rgb[1] == pal[truck]).all()  # the old class is blended toward grey
    assert np.linalg.norm(rgb[1] - rgb[2]) >= 100  # dimmed, both were within 60
    assert (prediction_colors(np.array([truck]), split, dim=0.0)[0] == pal[truck]).all()

def test_an_interrupted_request_never_leaves_a_stale_frame(o3d_ready: None, monkeypatch) -> None:
    """Ctrl-C / a notebook interrupt between sending points and reading the image: the reply
    of that request must not become the answer to the next one."""
    xyz, rgb = _scene()
    srv = server_mod.RenderServer()
    try:
        ref = srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255))
        other = Camera.chase(distance=12.0, height=6.0, look_ahead=6.0)
        real_receive = srv._receive

        def interrupted(what):
            monkeypatch.setattr(srv, "_receive", real_receive)
            raise KeyboardInterrupt

        monkeypatch.setattr(srv, "_receive", interrupted)
        with pytest.raises(KeyboardInterrupt):
            srv.render(xyz, rgb, other, W, H, 2, (255, 255, 255))
        assert np.array_equal(srv.render(xyz, rgb, CAM, W, H, 2, (255, 255, 255)), ref)
        assert srv.started == 2  # the child that was out of step was replaced
    finally:
        srv.stop()


def test_range_image_shows_the_nearest_point_of_each_pixel_and_counts_sharing() -> None:
    from real_mini.rendering.range_image import pixel_stats, range_image

    geometry = {"height": 8, "width": 16, "fov_up": 10.0, "fov_down": -10.0}
    # three points on one ray (one pixel), at 5, 10 and 20 m, and one elsewhere
    xyz = np.array([[5, 0, 0], [10, 0, 0], [20, 0, 0], [0, 7, 0]], np.float32)
    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]], np.uint8)
    image = range_image(xyz, rgb, geometry)
    assert image.shape == (8, 16, 3)
    colours = {tuple(int(v) for v in c) for c in image.reshape(-1, 3)}
    assert (255, 0, 0) in colours and (0, 255, 0) not in colours and (0, 0, 255) not in colours
    assert (9, 9, 9) in colours and (255, 255, 255) in colours  # other point; empty pixels
    s = pixel_stats(xyz, geometry)
    assert s["max_points_per_pixel"] == 3 and s["points_per_pixel"] == pytest.approx(2.0)
    assert s["hidden_share"] == pytest.approx(0.5) and s["width"] == 16
    assert pixel_stats(xyz, geometry, width=64)["width"] == 64


def test_object_callouts_box_the_projected_objects_and_name_the_largest() -> None:
    from real_mini.rendering.views import object_callouts

    cam = Camera.orbit(180, 20, 20, center=(0.0, 0.0, 0.0))
    r = np.random.default_rng(0)
    big = r.normal(0, 0.5, (200, 3))
    small = r.normal(0, 0.1, (20, 3)) + [0.0, 3.0, 0.0]
    behind = r.normal(0, 0.1, (10, 3)) + [-200.0, 0.0, 0.0]  # behind the camera: no box
    xyz = np.concatenate([big, small, behind]).astype(np.float32)
    idx = np.arange(len(xyz))
    boxes = object_callouts(xyz, {"cone": [idx[200:220], idx[:200], idx[220:]]}, cam, 320, 200)
    assert [t for t, _ in boxes] == ["cone", ""]  # the text on the largest object only
    (c0, r0, c1, r1) = boxes[0][1]
    uv, _ = cam.project(xyz[:200], 320, 200)
    assert c0 <= uv[:, 0].min() and uv[:, 0].max() <= c1 and r0 <= uv[:, 1].min()
    fig = panels([np.zeros((200, 320, 3), np.uint8)] * 2, ["a", "b"], callouts=boxes)
    assert sum(len(ax.patches) for ax in fig.axes) == 4  # two boxes on each panel


def test_panel_legends_put_one_legend_under_each_panel() -> None:
    img = np.zeros((20, 30, 3), np.uint8)
    fig = panels([img, img], ["a", "b"],
                 panel_legends=[[("car", (100, 150, 245))], [("car", (255, 158, 0))]])
    legends = [ax.get_legend() for ax in fig.axes]
    assert all(lg is not None for lg in legends)
    assert [lg.get_texts()[0].get_text() for lg in legends] == ["car", "car"]
    with pytest.raises(ValueError, match="one legend per panel"):
        panels([img, img], panel_legends=[[("car", (1, 2, 3))]])


def test_importing_the_package_in_a_jupyter_kernel_prints_no_open3d_banner():
    """Open3D enables its WebVisualizer, with a three-line banner, in any Jupyter kernel that
    imports it; the course renders off-screen, so the package switches that off."""
    import subprocess
    import sys

    kernel = ("import builtins\n"
              "class ZMQInteractiveShell: pass\n"
              "builtins.get_ipython = ZMQInteractiveShell\n"  # what open3d checks for Jupyter
              "import real_mini.rendering.renderer\n")
    env = {k: v for k, v in os.environ.items() if k != "OPEN3D_DISABLE_WEB_VISUALIZER"}
    out = subprocess.run([sys.executable, "-c", kernel], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "WebVisualizer" not in out.stdout + out.stderr
    # the check itself: without the switch, the same kernel prints the banner
    bare = subprocess.run([sys.executable, "-c", kernel.replace(
        "import real_mini.rendering.renderer", "import open3d")], capture_output=True,
        text=True, env=env, timeout=120)
    assert "WebVisualizer" in bare.stdout


def test_progress_bars_honour_tqdm_disable_even_when_asked_to_show(monkeypatch):
    """tqdm's notebook bar ignores TQDM_DISABLE (it passes disable=False itself); the package's
    bar reads it, so the course site (which sets it) shows no bar frozen at its first frame."""
    import io

    from real_mini.progress import tqdm

    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert tqdm(range(3), disable=False, file=io.StringIO()).disable
    monkeypatch.delenv("TQDM_DISABLE")  # (the tests set it for every other bar)
    out = io.StringIO()
    with tqdm(range(3), disable=False, file=out) as bar:
        assert not bar.disable
        list(bar)
    assert "3/3" in out.getvalue()
