"""The course in a real JupyterLab, driven by a real browser, as a student drives it.

nbval runs the notebooks' cells in one thread and calls widget callbacks from code, so it
cannot see what only a person's browser causes: widget messages handled on the kernel's
other threads, many slider values in a row. This test starts JupyterLab on loopback (a
free port, a token, temporary runtime, settings and workspace folders: no tab of an
earlier run is reopened), opens copies of the notebooks with widgets in headless Chromium
(Debian's chromium and chromium-driver, driven through Selenium) and runs every cell from
the Run menu. In notebook 3 it moves the explorer's λ_th and azimuth sliders with the
keyboard and drags the distance slider with the mouse; in notebook 4 it moves the
synthesis view's p_syn slider and clicks its resize toggle; in notebook 1 it picks another
width in the range-image viewer's dropdown; in notebook 5 it moves the compare view's λ_th
and novel-point sliders and picks another model in its "λ_th of" dropdown; in notebook 6
it moves the discovery playground's eps slider; notebooks 0, 2 and 7, which have no widget,
are run top to bottom. It checks that the kernel is alive with
the widget in its memory, that the image and the text beside it follow every move, and
that no cell shows an error. Screenshots of a failing run are kept in
``test-artifacts/browser/`` (and of the explorer, the synthesis view and the compare view
after the moves of a passing one).

It skips only where no Chromium can be installed; under CI (``CI`` set) a missing browser
is a failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK = "03_redundancy_classifiers.ipynb"  # the explorer
SYNTHESIS_NOTEBOOK = "04_unknown_synthesis.ipynb"  # the synthesis view
RANGE_NOTEBOOK = "01_lidar_scenes.ipynb"  # the range-image viewer
LOOP_NOTEBOOK = "06_open_world_loop.ipynb"  # the discovery playground
COMPARE_NOTEBOOK = "05_incremental_learning.ipynb"  # the M_c | M_o | M_i compare view
# the notebooks without a widget: each is run top to bottom, as a student opens it
PLAIN_NOTEBOOKS = ("00_start_here.ipynb", "02_closed_set_failure.ipynb", "07_real_lidar.ipynb")
ARTIFACTS = REPO / "test-artifacts" / "browser"
CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")

# past every wait inside a test (Run All: 900 s): a browser call that never returns fails
# its test after 20 minutes instead of holding CI until its limit
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]


def _need_browser() -> None:
    missing = [n for n, p in (("chromium", CHROMIUM), ("chromedriver", CHROMEDRIVER)) if not p]
    if missing:
        msg = (f"no {' / '.join(missing)} on PATH: install Debian's chromium and "
               f"chromium-driver (scripts/setup.sh does, as root)")
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    pytest.importorskip("selenium", reason="selenium is pinned in environment.txt")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server on loopback over a folder holding copies of the notebooks with
    widgets (they find the repository's samples and checkpoints through the package)."""
    _need_browser()
    root = tmp_path_factory.mktemp("lab")
    for name in (NOTEBOOK, SYNTHESIS_NOTEBOOK, RANGE_NOTEBOOK, LOOP_NOTEBOOK, COMPARE_NOTEBOOK,
                 *PLAIN_NOTEBOOKS):
        # copies: autosave stays out of the repo
        shutil.copy(REPO / "notebooks" / name, root / name)
    runtime, settings = root / ".runtime", root / ".settings"
    notify = settings / "@jupyterlab" / "apputils-extension"
    notify.mkdir(parents=True)
    (notify / "notification.jupyterlab-settings").write_text(
        json.dumps({"checkForUpdates": False, "fetchNews": "false"}))
    # every cell stays in the page: with windowing, the prompts of cells scrolled out of
    # view are not updated, and the test reads them
    tracker = settings / "@jupyterlab" / "notebook-extension"
    tracker.mkdir(parents=True)
    (tracker / "tracker.jupyterlab-settings").write_text(json.dumps({"windowingMode": "none"}))
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ, JUPYTER_RUNTIME_DIR=str(runtime),
               JUPYTERLAB_SETTINGS_DIR=str(settings), PYTHONUNBUFFERED="1")
    log = open(tmp_path_factory.mktemp("log") / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip", "127.0.0.1",
         "--port", str(port), "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
         f"--ServerApp.root_dir={root}", f"--LabApp.workspaces_dir={root / '.workspaces'}",
         "--allow-root"],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited ({proc.returncode}): see {log.name}")
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"JupyterLab did not answer in 120 s: see {log.name}")
                time.sleep(0.5)
        yield {"base": base, "token": token, "runtime": runtime, "root": root,
               "log": Path(log.name)}
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
        log.close()


@pytest.fixture(scope="module")
def browser(lab):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--no-first-run", "--disable-background-networking", "--disable-component-update",
              "--disable-sync", "--window-size=1400,1100",
              f"--user-data-dir={lab['root'] / '.chromium'}"):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    yield driver
    driver.quit()


def _wait(predicate, timeout: float, what: str, driver=None, poll: float = 0.5):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        if driver is not None:
            _no_dead_kernel(driver)
        time.sleep(poll)


def _no_dead_kernel(driver) -> None:
    dialogs = driver.execute_script(
        "return [...document.querySelectorAll('.jp-Dialog')].map(e => e.textContent)")
    for text in dialogs:
        assert "died" not in text and "Restarting" not in text, f"kernel dialog: {text}"


def _js(driver, script: str):
    return driver.execute_script(script)


# every query looks at the notebook on screen only: a notebook opened before stays in its
# (hidden) tab
SHOWN = "document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)')"
CELL_STATE = """
const cells = [...__SHOWN__.querySelectorAll('.jp-Notebook .jp-CodeCell')];
return cells.map(c => (c.querySelector('.jp-InputPrompt') || {}).textContent || '');
"""
ERRORS = """
return [...__SHOWN__.querySelectorAll('.jp-OutputArea-output')]
  .map(e => e.textContent).filter(t => /Traceback|\\w+Error: /.test(t));
"""
WIDGET = """
const box = [...__SHOWN__.querySelectorAll('.widget-vbox')].find(
  b => b.querySelector('.widget-image') && b.querySelector('.widget-slider'));
if (!box) return null;
const html = [...box.querySelectorAll('.widget-html-content')].map(e => e.textContent);
const sliders = {};
for (const s of box.querySelectorAll('.widget-slider')) {
  const label = (s.querySelector('.widget-label') || {}).textContent || '';
  sliders[label.trim()] = (s.querySelector('.widget-readout') || {}).textContent || '';
}
return {text: html.find(t => t.includes(arguments[0])) || '', sliders: sliders,
        src: box.querySelector('.widget-image').src};
"""
COMPARE = """
const box = [...__SHOWN__.querySelectorAll('.widget-vbox')].find(
  b => b.querySelectorAll('.widget-image').length > 2 && b.querySelector('.widget-slider'));
if (!box) return null;
const sliders = {};
for (const s of box.querySelectorAll('.widget-slider')) {
  const label = (s.querySelector('.widget-label') || {}).textContent || '';
  sliders[label.trim()] = (s.querySelector('.widget-readout') || {}).textContent || '';
}
const html = [...box.querySelectorAll('.widget-html-content')].map(e => e.textContent);
return {text: html.find(t => t.includes('unknown precision')) || '', sliders: sliders,
        srcs: [...box.querySelectorAll('.widget-image')].map(i => i.src)};
"""
CELL_STATE, ERRORS, WIDGET, COMPARE = (q.replace("__SHOWN__", SHOWN)
                                       for q in (CELL_STATE, ERRORS, WIDGET, COMPARE))


def _widget(driver, marker: str) -> dict | None:
    """The image widget's state: its text containing ``marker``, slider readouts, image."""
    return driver.execute_script(WIDGET, marker)


def _explorer(driver) -> dict | None:
    return _widget(driver, "precision")


def _handle(driver, label: str):
    from selenium.webdriver.common.by import By

    for s in driver.find_elements(By.CSS_SELECTOR, ".widget-slider"):
        if s.find_element(By.CSS_SELECTOR, ".widget-label").text.strip() == label:
            return s.find_element(By.CSS_SELECTOR, ".noUi-handle")
    raise AssertionError(f"no slider labelled {label!r}")


def _kernel_says(lab, code: str, notebook: str = NOTEBOOK) -> str:
    """Run ``code`` in the notebook's kernel through its connection file; its stdout."""
    from jupyter_client import BlockingKernelClient

    url = f"{lab['base']}/api/sessions?token={lab['token']}"

    def kernel_ids() -> list[str]:
        sessions = json.load(urllib.request.urlopen(url, timeout=10))
        return [s["kernel"]["id"] for s in sessions if s["path"].endswith(notebook)]

    (kernel_id,) = _wait(kernel_ids, 120, f"the kernel session of {notebook}")
    client = BlockingKernelClient(connection_file=str(lab["runtime"] / f"kernel-{kernel_id}.json"))
    client.load_connection_file()
    client.start_channels()
    try:
        client.wait_for_ready(timeout=300)  # a loaded machine imports torch slowly
        out: list[str] = []
        reply = client.execute_interactive(
            code, timeout=900, output_hook=lambda m: out.append(m["content"].get("text", "")))
        assert reply["content"]["status"] == "ok", reply["content"]
        return "".join(out)
    finally:
        client.stop_channels()


def _move(driver, label: str, key: str, presses: int) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    handle = _handle(driver, label)
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", handle)
    ActionChains(driver).click(handle).perform()
    # a handle at the end of its track is half outside it, and the click may miss it
    driver.execute_script("arguments[0].focus()", handle)
    for _ in range(presses):
        ActionChains(driver).send_keys(key).perform()
        time.sleep(0.15)


def _run_all(d, lab, notebook: str) -> None:
    """Open ``notebook`` in JupyterLab, run every cell from the Run menu, wait for the last
    one, and check that every cell ran and none shows an error."""
    from selenium.webdriver.common.by import By

    # ?reset: a fresh workspace, so the tabs of the previous tests' notebooks are not
    # restored beside this one (their prompts and kernels made Run All look started)
    cells = json.loads((REPO / "notebooks" / notebook).read_text())["cells"]
    code_cells = sum(c["cell_type"] == "code" for c in cells)
    d.get(f"{lab['base']}/lab/tree/{notebook}?reset&token={lab['token']}")
    _wait(lambda: _js(d, f"const p = {SHOWN}; return !!p && p.querySelectorAll('.jp-CodeCell')"
                         f".length >= {code_cells} && "
                         f"p.textContent.includes('{int(notebook[:2])}. ')"),
          90, "the notebook to open")
    _wait(lambda: "Idle" in _js(d, "return document.body.textContent"), 120,
          "the kernel to start", d)
    # checked cells keep their stored prompt numbers: a run shows as '*' or as more numbered
    # prompts than the committed notebook holds (JupyterLab autosaves its copy)
    stored = sum(c["cell_type"] == "code" and c.get("execution_count") is not None
                 for c in cells)

    def started() -> bool:
        now = _js(d, CELL_STATE)
        return any("*" in p for p in now) or sum(bool(re.search(r"\d", p)) for p in now) > stored

    # a Run All chosen while the kernel is still connecting does nothing: choose it again
    for attempt in range(3):
        _accept_kernel_choice(d)
        run_menu = [e for e in d.find_elements(By.CSS_SELECTOR, ".lm-MenuBar-item")
                    if e.text.strip() == "Run"][0]
        run_menu.click()
        (run_all,) = [e for e in d.find_elements(By.CSS_SELECTOR, ".lm-Menu-item")
                      if e.text.strip().startswith("Run All Cells")]
        run_all.click()
        try:
            _wait(started, 30, "the first cell to start", d)
            break
        except AssertionError:
            if attempt == 2:
                raise
    # JupyterLab sends the cells of Run All one at a time: wait until every prompt has its
    # number (a failing cell stops Run All: say which error instead of timing out)
    _kernel_says(lab, "pass", notebook)

    def finished() -> list[str] | None:
        errors = _js(d, ERRORS)
        if errors:
            raise AssertionError(f"{notebook}: a cell failed: {errors[0][-800:]}")
        p = _js(d, CELL_STATE)
        return p if p and all(re.search(r"\d", x) and "*" not in x for x in p) else None

    _wait(finished, 900, f"every cell of {notebook} to run", d)


def _accept_kernel_choice(d) -> None:
    """On a loaded machine JupyterLab may open its "Select Kernel" dialog over a notebook
    whose kernel is still starting, and the menus stay blocked behind it: click its
    preselected choice (the notebook's own kernel), as a student would."""
    from selenium.webdriver.common.by import By

    for dialog in d.find_elements(By.CSS_SELECTOR, ".jp-Dialog"):
        if "Select Kernel" in dialog.text:
            dialog.find_element(By.CSS_SELECTOR, ".jp-mod-accept").click()
            _wait(lambda: "Select Kernel" not in _js(d, "return document.body.textContent"),
                  30, "the kernel dialog to close")


@contextlib.contextmanager
def _kept_on_failure(d, lab, request, diagnose=None):
    """The body of a browser test; when it fails, print what ``diagnose`` finds, then keep a
    screenshot of the page and JupyterLab's log in ``test-artifacts/browser/``."""
    try:
        yield
    except BaseException:
        if diagnose is not None:
            diagnose()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shot = ARTIFACTS / f"{request.node.name}.png"
        d.save_screenshot(str(shot))
        shutil.copy(lab["log"], ARTIFACTS / "lab.log")
        print(f"screenshot of the failing page: {shot}")
        raise


def test_sliders_of_the_explorer_in_a_real_jupyterlab(lab, browser, request):
    from selenium.webdriver.common.keys import Keys

    d = browser
    with _kept_on_failure(d, lab, request):
        _run_all(d, lab, NOTEBOOK)
        before = _wait(lambda: _explorer(d), 30, "the explorer to appear")
        assert "precision" in before["text"], before
        renders0 = int(_kernel_says(lab, "print(ex.renders)"))

        # λ_th: five key presses, one value each (a short drag)
        _move(d, "λ_th", Keys.ARROW_LEFT, 5)
        after = _wait(lambda: (e := _explorer(d))["text"] != before["text"] and e, 60,
                      "the precision / recall text to follow λ_th", d)
        assert after["sliders"]["λ_th"] != before["sliders"]["λ_th"]
        _wait(lambda: _explorer(d)["src"] != before["src"], 60, "a new image", d)
        shown = _wait(lambda: (e := _explorer(d))["sliders"]["λ_th"] in e["text"] and e, 60,
                      "the text of the last λ_th value", d)

        # azimuth: the camera turns, the image changes, the metrics stay
        _move(d, "azimuth", Keys.ARROW_RIGHT, 6)
        turned = _wait(lambda: (e := _explorer(d))["src"] != shown["src"] and e, 60,
                       "the image to follow the azimuth", d)
        assert turned["sliders"]["azimuth"] != shown["sliders"]["azimuth"]
        # distance: a mouse drag, as a hand does it
        from selenium.webdriver.common.action_chains import ActionChains

        handle = _handle(d, "distance")
        drag = ActionChains(d).click_and_hold(handle)
        for _ in range(6):
            drag.move_by_offset(10, 0).pause(0.05)
        drag.release().perform()
        _wait(lambda: (e := _explorer(d))["sliders"]["distance"] != turned["sliders"]["distance"]
              and e["src"] != turned["src"], 60, "the image to follow the dragged distance", d)
        time.sleep(3)  # let the last frames land: the kernel must survive all of them
        _no_dead_kernel(d)

        # the same kernel, with the explorer it made, is alive and drew the moves
        said = _kernel_says(lab, "ex.wait(); print(ex.renders, ex.error, "
                                 "f'{ex.threshold.value:.2f}', ex.azimuth.value)")
        renders, error, th, az = said.split()
        assert int(renders) > renders0 and error == "None", said
        assert th in _explorer(d)["text"], (th, _explorer(d))
        assert _explorer(d)["sliders"]["azimuth"].startswith(str(int(float(az)))), said
        assert _js(d, ERRORS) == []
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        d.save_screenshot(str(ARTIFACTS / "explorer_after_moves.png"))  # to look at


def test_synthesis_view_in_a_real_jupyterlab(lab, browser, request):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    d = browser

    def diagnose() -> None:
        print("widget on the page:", _widget(d, ""))
        try:
            print("in the kernel:", _kernel_says(
                lab, "print(sv.error, sv.renders, sv.p_syn.value, sv.mode.value)",
                SYNTHESIS_NOTEBOOK))
        except Exception as exc:  # the kernel is gone: that is the failure
            print("kernel did not answer:", exc)

    with _kept_on_failure(d, lab, request, diagnose):
        _run_all(d, lab, SYNTHESIS_NOTEBOOK)
        before = _wait(lambda: _widget(d, "resized"), 30, "the synthesis view to appear")
        assert "resized" in before["text"], before
        renders0 = int(_kernel_says(lab, "print(sv.renders)", SYNTHESIS_NOTEBOOK))

        # p_syn: five key presses down from 1.0; fewer cars are resized
        _move(d, "p_syn", Keys.ARROW_LEFT, 5)
        fewer = _wait(lambda: (e := _widget(d, "resized"))["text"] != before["text"]
                      and e["src"] != before["src"] and e, 60,
                      "the text and the image to follow p_syn", d)
        assert fewer["sliders"]["p_syn"] != before["sliders"]["p_syn"]
        _wait(lambda: f"p_syn = {(e := _widget(d, 'resized'))['sliders']['p_syn']}" in e["text"],
              60, "the text of the last p_syn value", d)
        shown = _widget(d, "resized")

        # the resize toggle: a click on "ground"
        (ground,) = [b for b in d.find_elements(By.CSS_SELECTOR, ".widget-toggle-button")
                     if b.text.strip() == "ground"]
        d.execute_script("arguments[0].scrollIntoView({block: 'center'})", ground)
        ground.click()
        _wait(lambda: (e := _widget(d, "resized"))["src"] != shown["src"]
              and "ground)" in e["text"], 60, "the image and text to follow the toggle", d)
        time.sleep(2)
        _no_dead_kernel(d)

        said = _kernel_says(lab, "sv.wait(); print(sv.renders, sv.error, "
                                 "f'{sv.p_syn.value:.2f}', sv.mode.value)", SYNTHESIS_NOTEBOOK)
        renders, error, p_syn, mode = said.split()
        assert int(renders) > renders0 and error == "None" and mode == "ground", said
        assert f"p_syn = {p_syn}" in _widget(d, "resized")["text"], said
        assert _js(d, ERRORS) == []
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        d.save_screenshot(str(ARTIFACTS / "synthesis_after_moves.png"))


def test_range_image_viewer_in_a_real_jupyterlab(lab, browser, request):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    d = browser
    with _kept_on_failure(d, lab, request):
        _run_all(d, lab, RANGE_NOTEBOOK)
        before = _wait(lambda: _widget(d, "pixels for"), 30, "the range-image viewer")
        (columns,) = [b for b in d.find_elements(By.CSS_SELECTOR, ".widget-dropdown")
                      if b.text.strip().startswith("columns")]
        d.execute_script("arguments[0].scrollIntoView({block: 'center'})", columns)
        Select(columns.find_element(By.TAG_NAME, "select")).select_by_visible_text("2048")
        _wait(lambda: (e := _widget(d, "pixels for"))["text"] != before["text"]
              and "2048" in e["text"] and e["src"] != before["src"], 60,
              "the text and the image to follow the width", d)
        said = _kernel_says(lab, "rv.wait(); print(rv.width.value, rv.error)", RANGE_NOTEBOOK)
        assert said.split() == ["2048", "None"], said
        assert _js(d, ERRORS) == []


def test_discovery_playground_in_a_real_jupyterlab(lab, browser, request):
    from selenium.webdriver.common.keys import Keys

    d = browser
    with _kept_on_failure(d, lab, request):
        _run_all(d, lab, LOOP_NOTEBOOK)
        before = _wait(lambda: _widget(d, "flagged points"), 30, "the discovery playground")
        _move(d, "eps (m)", Keys.ARROW_RIGHT, 8)
        after = _wait(lambda: (e := _widget(d, "flagged points"))["src"] != before["src"]
                      and e, 60, "the picture to follow eps", d)
        assert after["sliders"]["eps (m)"] != before["sliders"]["eps (m)"]
        said = _kernel_says(lab, "dv.wait(); print(f'{dv.eps.value:.1f}', dv.error)",
                            LOOP_NOTEBOOK)
        eps, error = said.split()
        assert error == "None" and eps == after["sliders"]["eps (m)"][:len(eps)], said
        assert _js(d, ERRORS) == []


def test_compare_view_in_a_real_jupyterlab(lab, browser, request):
    """Notebook 5's M_c | M_o | M_i view: λ_th moves the chosen model's panel, its text and
    the histogram / PR plot; the novel-point slider moves the star in every panel and the
    class-probability bars; the "λ_th of" dropdown hands the slider to another model."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    d = browser
    with _kept_on_failure(d, lab, request):
        _run_all(d, lab, COMPARE_NOTEBOOK)
        view = lambda: _js(d, COMPARE)  # noqa: E731
        before = _wait(view, 30, "the compare view")
        assert "M_o" in before["text"] and len(before["srcs"]) == 4, before  # 3 panels + plots
        renders0 = int(_kernel_says(lab, "print(cv.renders)", COMPARE_NOTEBOOK))

        _move(d, "λ_th", Keys.ARROW_LEFT, 5)  # the slider starts on M_o's λ_th (active="M_o")
        moved = _wait(lambda: (e := view())["text"] != before["text"] and e, 60,
                      "the text to follow λ_th", d)
        assert moved["sliders"]["λ_th"] != before["sliders"]["λ_th"]
        moved = _wait(lambda: (e := view())["srcs"][1] != before["srcs"][1]
                      and e["srcs"][3] != before["srcs"][3] and e, 60,
                      "M_o's panel and the plots to follow λ_th", d)
        # M_c and M_i keep their λ_th
        assert [moved["srcs"][k] for k in (0, 2)] == [before["srcs"][k] for k in (0, 2)]
        _wait(lambda: f"(λ_th {view()['sliders']['λ_th']})" in view()["text"], 60,
              "the text of the last λ_th value", d)
        shown = view()

        _move(d, "novel point", Keys.ARROW_RIGHT, 3)
        _wait(lambda: all(a != b for a, b in zip(view()["srcs"], shown["srcs"], strict=True)),
              60, "every panel (the star) and the probability bars to follow the point", d)

        (which,) = [b for b in d.find_elements(By.CSS_SELECTOR, ".widget-dropdown")
                    if b.text.strip().startswith("λ_th of")]
        d.execute_script("arguments[0].scrollIntoView({block: 'center'})", which)
        Select(which.find_element(By.TAG_NAME, "select")).select_by_visible_text("M_c")
        m_c = float(_kernel_says(lab, "print(f\"{cv.thresholds['M_c']:.2f}\")",
                                 COMPARE_NOTEBOOK))
        _wait(lambda: view()["sliders"]["λ_th"] == f"{m_c:.2f}", 60,
              "the slider to show M_c's λ_th", d)
        time.sleep(2)
        _no_dead_kernel(d)

        said = _kernel_says(lab, "cv.wait(); print(cv.renders, cv.error, cv.model.value, "
                                 "f\"{cv.thresholds['M_o']:.2f}\", cv.point.value)",
                            COMPARE_NOTEBOOK)
        renders, error, model, th_o, point = said.split()
        assert int(renders) > renders0 and error == "None" and model == "M_c", said
        assert f"(λ_th {th_o})" in view()["text"] and point == "3", (said, view())
        assert _js(d, ERRORS) == []
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        d.save_screenshot(str(ARTIFACTS / "compare_after_moves.png"))


@pytest.mark.parametrize("notebook", PLAIN_NOTEBOOKS)
def test_notebook_without_widgets_runs_in_a_real_jupyterlab(lab, browser, request, notebook):
    d = browser
    with _kept_on_failure(d, lab, request):
        _run_all(d, lab, notebook)
        assert _js(d, ERRORS) == []
