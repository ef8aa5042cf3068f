"""The real-browser test: JupyterLab 4 on a loopback port, headless Chromium (Debian's `chromium`) driven
by Playwright, every request that leaves the machine refused.

It opens notebooks/01_quickstart (a copy), runs all cells from the Run menu, waits for the StepExplorer,
moves its step slider with the keyboard and checks that the map image, the report text and the explorer's
3D view (its highlighted step, through meshcat's scene tree) changed; then
opens the standalone 3D page the notebook wrote (file://) and checks that meshcat drew into a WebGL
canvas. Screenshots are kept in tests/out/ (untracked).

Outside CI the test skips, with the reason, where Chromium or Playwright is missing; in CI (CI set) it
fails instead: the README's test command installs both.
"""
from __future__ import annotations

import io
import json
import re
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from conftest import REPO
from test_notebooks import install_kernel

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--headless=new", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
OUT = REPO / "tests" / "out"
#: user settings of the test's JupyterLab: every cell in the DOM (no windowing), no news or update checks
LAB_SETTINGS = {"@jupyterlab/notebook-extension/tracker": {"windowingMode": "none"},
                "@jupyterlab/apputils-extension/notification": {"fetchNews": "false", "checkForUpdates": False}}
LOCAL_SCHEMES = ("http://127.0.0.1:", "ws://127.0.0.1:", "file://", "data:", "blob:", "about:")


def _need(ok: bool, why: str) -> None:
    if not ok:
        if os.environ.get("CI"):
            pytest.fail(f"{why} (the README's test command installs it)")
        pytest.skip(why)


@pytest.fixture(scope="module")
def playwright_api():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _need(False, "playwright is not installed (pip install -r environment.txt)")
    _need(CHROMIUM.exists(), f"{CHROMIUM} not found (apt-get install chromium)")
    return sync_playwright


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """JupyterLab serving a copy of notebooks/ on 127.0.0.1; yields its base URL; stopped at the end."""
    root = tmp_path / "lab"
    shutil.copytree(REPO / "notebooks", root)
    home = tmp_path / "home"
    for plugin, settings in LAB_SETTINGS.items():
        f = home / "settings" / f"{plugin}.jupyterlab-settings"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(json.dumps(settings))
    env = dict(os.environ, JUPYTER_PATH=str(install_kernel(tmp_path / "kernel")),
               JUPYTER_CONFIG_DIR=str(home / "config"), JUPYTER_RUNTIME_DIR=str(home / "runtime"),
               JUPYTERLAB_SETTINGS_DIR=str(home / "settings"), JUPYTERLAB_WORKSPACES_DIR=str(home / "workspaces"),
               MPLBACKEND="module://matplotlib_inline.backend_inline", TMPDIR=str(tmp_path))
    port = _free_port()
    log = open(tmp_path / "jupyterlab.log", "wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", "--IdentityProvider.token=",
         "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
         f"--ServerApp.root_dir={root}", "--LabApp.news_url=None", "--LabApp.extension_manager=readonly",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{url}/api/status", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.time() > deadline:
                log.flush()
                raise AssertionError("JupyterLab did not start:\n" + (tmp_path / "jupyterlab.log").read_text()[-3000:])
            time.sleep(0.5)
        yield url, root
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        log.close()


def _guard_network(page, refused: list[str]) -> None:
    """Refuse (and record) every request that is not to the loopback server or a local resource."""
    def handle(route):
        u = route.request.url
        if u.startswith(LOCAL_SCHEMES):
            route.continue_()
        else:
            refused.append(u)
            route.abort()

    page.route("**/*", handle)


def _distinct_colours(png: bytes) -> int:
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    return len(img.getcolors(maxcolors=img.width * img.height))


def _assert_webgl_drawn(frame, element, shot_name: str, what: str) -> None:
    """The first canvas of `frame` (a page or an iframe) has a WebGL context, and `element`'s screenshot
    (saved as OUT/shot_name) shows more than 50 colours within 30 s."""
    gl = frame.evaluate("""() => { const c = document.querySelector('canvas');
        const g = c.getContext('webgl2') || c.getContext('webgl');
        return g ? {version: g.getParameter(g.VERSION), w: c.width, h: c.height} : null; }""")
    assert gl is not None and "WebGL" in gl["version"] and gl["w"] > 100 and gl["h"] > 100, (what, gl)
    deadline, colours = time.time() + 30, 0
    while time.time() < deadline:
        shot = element.screenshot()
        colours = _distinct_colours(shot)
        if colours > 50:
            break
        time.sleep(1)
    (OUT / shot_name).write_bytes(shot)
    assert colours > 50, f"{what} looks empty ({colours} colours)"


def _shown_steps(frame) -> tuple[int, list[int]]:
    """The step the 3D page's legend names, and the steps whose agent group meshcat shows (`visible`)."""
    return tuple(frame.evaluate("""() => {
        const label = Number(document.getElementById('lana-step').textContent);
        const steps = viewer.scene_tree.find(['meshcat', 'steps']).children;
        const shown = Object.keys(steps).filter(k => steps[k].object.visible).map(Number).sort((a, b) => a - b);
        return [label, shown]; }"""))


def test_quickstart_in_jupyterlab_and_the_3d_page(playwright_api, lab):
    url, root = lab
    OUT.mkdir(parents=True, exist_ok=True)
    refused: list[str] = []
    errors: list[str] = []
    with playwright_api() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1800})
            _guard_network(page, refused)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{url}/lab/tree/01_quickstart.ipynb")
            page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=120_000)
            # the kernel (this interpreter, through the test's kernelspec) has started and is idle
            page.locator(".jp-StatusBar-Item", has_text="Python 3 (lana_explain tests) | Idle").wait_for(
                timeout=120_000)

            # Run > Run All Cells
            page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
            page.locator(".lm-Menu-item:not(.lm-mod-disabled) .lm-Menu-itemLabel").get_by_text(
                "Run All Cells", exact=True).click()
            summary = page.locator(".jp-OutputArea-output", has_text='{"notebook": "01_quickstart"')
            summary.wait_for(timeout=240_000)
            stderr = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
            assert not [t for t in stderr.all_inner_texts() if "Traceback" in t or "Error" in t]

            # the StepExplorer: a widget with a step slider, rendered by the widget manager
            explorer = page.locator(".jp-OutputArea-output .widget-vbox").filter(
                has=page.locator(".widget-slider")).first
            explorer.wait_for(timeout=60_000)
            explorer.scroll_into_view_if_needed()
            slider = explorer.locator(".widget-slider").first
            handle = slider.locator(".noUi-handle").first
            readout = slider.locator(".widget-readout").first
            map_img = explorer.locator("img").nth(0)                  # map, candidates, instruction, ...
            instruction_img = explorer.locator("img").nth(2)
            report = explorer.locator(".widget-html", has_text="report of steps").first
            page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=map_img.element_handle())
            assert readout.inner_text().strip() == "0"
            src0, report0 = map_img.get_attribute("src"), report.inner_text()
            instruction0 = instruction_img.get_attribute("src")
            assert src0.startswith(("blob:", "data:image/png"))
            assert "report of steps 0–0" in report0
            # the explorer's 3D view (show_3d=True): meshcat in an iframe below the panels, at step 0
            scene_frame = explorer.locator("iframe").first
            scene_frame.wait_for(timeout=60_000)
            frame3d = scene_frame.element_handle().content_frame()
            frame3d.wait_for_selector("canvas", timeout=60_000)
            assert _shown_steps(frame3d) == (0, [0])
            explorer.screenshot(path=str(OUT / "browser_step0.png"))

            handle.focus()
            page.keyboard.press("ArrowRight")
            changed = "([img, src]) => img.src !== src && img.complete && img.naturalWidth > 0"
            page.wait_for_function(changed, arg=[map_img.element_handle(), src0], timeout=60_000)
            page.wait_for_function(changed, arg=[instruction_img.element_handle(), instruction0], timeout=60_000)
            page.wait_for_function("([el, text]) => el.innerText !== text", arg=[report.element_handle(), report0],
                                   timeout=60_000)
            assert readout.inner_text().strip() == "1"
            assert "report of steps 0–1" in report.inner_text()
            # every panel shows step 1: the step text and the map's title agree with the slider
            step_text = explorer.locator(".widget-html").filter(has_text=re.compile(r"^step \d+ at")).first
            assert step_text.inner_text().startswith("step 1 at"), step_text.inner_text()
            # the 3D view followed the slider in the page: step 1's agent alone is visible, its legend says 1
            frame3d.wait_for_function("() => document.getElementById('lana-step').textContent === '1'",
                                      timeout=10_000)
            assert _shown_steps(frame3d) == (1, [1])
            scene_frame.scroll_into_view_if_needed()
            _assert_webgl_drawn(frame3d, scene_frame, "browser_3d_explorer_step1.png", "the explorer's 3D view")
            explorer.screenshot(path=str(OUT / "browser_step1.png"))
            page.screenshot(path=str(OUT / "browser_quickstart.png"))

            line = summary.inner_text().strip().splitlines()[-1]
            page_3d = Path(json.loads(line)["page_3d"])
            assert page_3d.is_file() and page_3d.resolve().is_relative_to(root.parent.resolve())

            # the 3D scene inside the notebook: meshcat's viewer in an output iframe draws into a WebGL canvas
            inline = page.locator(".jp-OutputArea-output iframe").last           # the cell that shows `scene`
            inline.wait_for(timeout=60_000)
            inline.scroll_into_view_if_needed()
            frame = inline.element_handle().content_frame()
            frame.wait_for_selector("canvas", timeout=60_000)
            frame.wait_for_selector("#lana-legend", timeout=10_000)
            assert "reference path" in frame.inner_text("#lana-legend")
            _assert_webgl_drawn(frame, inline, "browser_3d_inline.png", "the notebook's 3D view")

            # the standalone 3D page, opened from disk: meshcat draws into a WebGL canvas
            page3 = browser.new_page(viewport={"width": 900, "height": 700})
            _guard_network(page3, refused)
            page3.on("pageerror", lambda e: errors.append(f"3D page: {e}"))
            page3.goto(page_3d.as_uri())
            canvas = page3.locator("canvas").first
            canvas.wait_for(timeout=60_000)
            _assert_webgl_drawn(page3, canvas, "browser_3d.png", "the 3D page")
        except BaseException:
            for n, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                pg.screenshot(path=str(OUT / f"browser_failure_{n}.png"))
            raise
        finally:
            browser.close()
    assert not refused, f"requests that left the machine: {refused[:5]}"
    assert not errors, errors
