"""The viewer in a real browser: system headless Chromium driven by Selenium.

Starts ``warpvol view --no-browser --device cpu`` and checks, from the page alone, that a frame
arrives, that a drag turns the camera and changes the image, that a preset change and a new
opacity point change the image, and that a bad path shows a message while the old volume keeps
rendering. Skips (with how to install a browser) when chromium or chromedriver is missing,
unless WARPVOL_REQUIRE_BROWSER=1 (CI), where a missing browser fails.
"""

from __future__ import annotations

import io
import json
import os
import re
import select
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
HOW = "install a browser with: apt-get install -y chromium chromium-driver"


def _browser_or_skip():
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package (pip install '.[test]')")
    if missing:
        msg = f"no browser for the viewer test ({', '.join(missing)} missing); {HOW}"
        if os.environ.get("WARPVOL_REQUIRE_BROWSER"):
            pytest.fail(msg)
        pytest.skip(msg)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    _browser_or_skip()
    port = _free_port()
    scans = tmp_path_factory.mktemp("scans")  # the only folder the page may open scans from
    cmd = [sys.executable, "-m", "warpvol.cli", "view", "--no-browser", "--device", "cpu", "--port", str(port),
           "--max-size", "160", "--allow-open", str(scans)]
    # An empty kernel cache, as on a first-time user's machine: the page must say when it compiles.
    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path_factory.mktemp("warp-cache")))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    deadline = time.monotonic() + 120
    lines = []
    while time.monotonic() < deadline:
        # select: a server that hangs silently must not block readline past the deadline
        if not select.select([proc.stdout], [], [], 1.0)[0]:
            continue
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        lines.append(line)
        if line.startswith("warpvol viewer: http"):
            url = line.split()[2]  # the printed URL, with the access token
            break
    else:
        proc.kill()
        pytest.fail("warpvol view did not print its URL within 120 s:\n" + "".join(lines))
    if proc.poll() is not None:
        pytest.fail(f"warpvol view exited with {proc.returncode}:\n" + "".join(lines))
    # Keep reading the server's output so a full pipe never blocks it.
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    assert url.startswith(f"http://127.0.0.1:{port}/?secret="), url
    yield url
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="module")
def downloads(tmp_path_factory):
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def driver(server, downloads):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    opts.add_experimental_option("prefs", {"download.default_directory": str(downloads),
                                           "download.prompt_for_download": False})
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1100,760"):
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.set_page_load_timeout(60)
    d.get(server)
    yield d
    d.quit()


def _wait(pred, timeout=60.0, what="condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            v = pred()
        except Exception:  # noqa: BLE001  (element not there yet)
            v = None
        if v:
            return v
        time.sleep(0.25)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _frames(d) -> int:
    return int(d.execute_script("return window.trame && window.trame.state.get('frames') || 0"))


def _view_pixels(d) -> np.ndarray:
    from PIL import Image

    img = d.find_element("css selector", "#view img")
    return np.asarray(Image.open(io.BytesIO(img.screenshot_as_png)).convert("RGB"), dtype=np.float32)


def _view_frame(d):
    """The view's pixels and the URL of the image they came from, or None for the URL when a new
    frame replaced the image while its screenshot was taken."""
    src = lambda: d.find_element("css selector", "#view img").get_attribute("src")  # noqa: E731
    before = src()
    px = _view_pixels(d)
    return px, (before if src() == before else None)


def _chip_box(d, px):
    """The compiling chip's box in the view image ``px``'s pixels (y0, y1, x0, x1), or None: the chip
    lies over the view, and its text changes while a kernel builds (building ahead → first use)."""
    chips = d.find_elements("id", "compiling")
    if not chips:
        return None
    v = d.find_element("css selector", "#view img").rect
    c = chips[0].rect
    k = px.shape[1] / max(v["width"], 1.0)  # screenshot pixels per CSS pixel
    return tuple(max(int(round(t * k)), 0) for t in (c["y"] - v["y"] - 4, c["y"] - v["y"] + c["height"] + 4,
                                                     c["x"] - v["x"] - 4, c["x"] - v["x"] + c["width"] + 4))


def _without(img, *boxes):
    """``img`` with the given boxes blanked."""
    out = img.copy()
    for b in boxes:
        if b is not None:
            y0, y1, x0, x1 = b
            out[y0:y1, x0:x1] = 0
    return out


def _at_rest(d, timeout=60.0):
    """The view's pixels once its last frame is a full-quality one and no other follows for 0.8 s
    (it may already be there: a page left alone gets no newer frame, so this waits for the state,
    not for another frame)."""
    end = time.monotonic() + timeout
    while True:
        _wait(lambda: "full quality" in d.find_element("id", "readout").text, max(end - time.monotonic(), 1.0),
              "a full-quality frame")
        n = _frames(d)
        time.sleep(0.8)  # the <img> swaps its source asynchronously; a later frame would be counted
        if _frames(d) == n and "full quality" in d.find_element("id", "readout").text:
            return _view_pixels(d)
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for the frames to stop")


def _settled(d, timeout=60.0):
    """Wait for a full-quality frame newer than now, then for the frames to stop (the readout's
    "full quality" can still be the last frame's while a newer, coarser one is counted), then
    return the view's pixels."""
    n = _frames(d)
    _wait(lambda: _frames(d) > n and "full quality" in d.find_element("id", "readout").text, timeout,
          "a new full-quality frame")
    return _at_rest(d, timeout)


def _frame_size(d) -> tuple[int, int]:
    """(w, h) of the last frame pushed, as the readout shows it (from the state, not the text)."""
    return tuple(int(v) for v in d.execute_script("return window.trame.state.get('frame_size')").split("×"))


def _url(d, handle) -> str:
    here = d.current_window_handle
    d.switch_to.window(handle)
    url = d.current_url
    d.switch_to.window(here)
    return url


def _camera(d) -> dict:
    return json.loads(d.find_element("id", "camera").text)


def _changed(a, b) -> float:
    return float(np.abs(a - b).mean())


def _drag(d, element, button, dx, dy, shift=False):
    """Press ``button`` in the middle of ``element``, move by (dx, dy) in two steps, release."""
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.common.keys import Keys

    r = element.rect
    x, y = int(r["x"] + r["width"] / 2), int(r["y"] + r["height"] / 2)
    ab = ActionBuilder(d)
    if shift:
        ab.key_action.key_down(Keys.SHIFT)
    ab.pointer_action.move_to_location(x, y).pointer_down(button).move_to_location(x + dx, y + dy).pause(0.2) \
        .move_to_location(x + 2 * dx, y + 2 * dy).pointer_up(button)
    if shift:
        ab.key_action.key_up(Keys.SHIFT)
    ab.perform()


def test_viewer_in_browser(driver, downloads):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.keys import Keys

    d = driver
    _wait(lambda: d.find_element("css selector", "#view img").is_displayed() and _frames(d) > 0, 90,
          "the first rendered frame")
    d.execute_script("window.trame.trigger('reset_camera')")
    first = _settled(d)
    assert first.std() > 1.0, "the first frame is blank"
    cam0 = _camera(d)
    assert d.title == "warpvol — ct_head_phantom_128px"

    # the still frame at rest reaches the widget's resolution, past the 160² cap of frames in motion
    w, h = _frame_size(d)
    img = d.find_element("css selector", "#view img").rect
    assert w * h > 160 * 160 and abs(w - img["width"]) <= 2 and abs(h - img["height"]) <= 2, (w, h, img)

    # kernels not built yet (the cache was empty, and the idle warm-up builds no euclidean-skip
    # variant): the page says it is compiling, keeps the last frame meanwhile, and the chip goes
    # once the new frame is there
    n0 = _frames(d)
    d.execute_script("window.trame.state.update({skip: 'euclidean', blending: 'isosurface'})")
    chip = _wait(lambda: d.find_element("id", "compiling").text, 60, "the compiling chip")
    assert "compiling" in chip
    shown, shown_src = _view_frame(d)
    box = _chip_box(d, shown)
    time.sleep(1.0)
    during = None
    if d.find_elements("id", "compiling"):  # still compiling: what the page shows meanwhile
        during, during_src = _view_frame(d)
        box2 = _chip_box(d, during)
    _wait(lambda: not d.find_elements("id", "compiling") and _frames(d) > n0, 180, "the chip to go and a frame")
    final = _at_rest(d)  # its full-quality frame may have come with the chip's going
    assert _changed(final, first) > 1.0
    if during is not None:
        # The last frame stays until a new one is there, never a blank picture. Each frame is a new
        # image (blob URL) on the page: the same image must show the same pixels, the chip's box left
        # out. A new one (the new view's first, capped-resolution frame can arrive while the
        # full-resolution kernel still builds: CI saw that) must be a picture, not a blank.
        def off(a, b):
            return _changed(_without(a, box, box2), _without(b, box, box2))
        if during_src is not None and during_src == shown_src:
            assert off(during, shown) < 1.0, off(during, shown)
        assert _without(during, box, box2).std() > 1.0, "the view went blank while compiling"
    d.execute_script("window.trame.state.update({blending: 'composite', skip: 'auto'})")
    _settled(d)

    # drag across the view: the camera turns, the picture changes
    view = d.find_element("id", "view")
    ActionChains(d).move_to_element(view).click_and_hold().move_by_offset(60, 0).pause(0.2) \
        .move_by_offset(60, 20).pause(0.2).release().perform()
    dragged = _settled(d)
    cam1 = _camera(d)
    assert np.linalg.norm(np.subtract(cam1["position"], cam0["position"])) > 1.0, (cam0, cam1)
    assert _changed(first, dragged) > 1.0

    # the wheel (a touchpad scroll arrives the same way) zooms: the eye moves towards the focal point
    ActionChains(d).scroll_from_origin(ScrollOrigin.from_element(view), 0, -120).perform()
    _settled(d)
    cam2 = _camera(d)
    assert np.linalg.norm(cam2["position"]) != pytest.approx(np.linalg.norm(cam1["position"]), rel=1e-3), (cam1, cam2)

    # right-drag up zooms in; middle-drag and shift+left-drag pan (eye and focal point move sideways)
    from selenium.webdriver.common.actions.mouse_button import MouseButton

    for button, dx, dy, shift in ((MouseButton.RIGHT, 0, -30, False), (MouseButton.MIDDLE, 30, 0, False),
                                  (MouseButton.LEFT, 30, 0, True)):
        before = _camera(d)
        _drag(d, view, button, dx, dy, shift)
        _settled(d)
        after = _camera(d)
        moved = np.subtract(after["position"], before["position"])
        assert np.linalg.norm(moved) > 1.0, (button, shift, before, after)
        if button == MouseButton.RIGHT:
            assert np.linalg.norm(after["position"]) < np.linalg.norm(before["position"])  # closer

    # 'r' resets the view
    ActionChains(d).click(view).send_keys("r").perform()  # a click focuses the view, as a user would
    reset = _settled(d)
    assert np.allclose(_camera(d)["position"], cam0["position"], atol=1e-2)
    assert _changed(reset, first) < 1.0

    # the annotations: patient axes (face on: L to the right, S up), a scale bar, the colour bar
    arms = {e.text: e.rect for e in d.find_elements("css selector", "#triad .triad-label")}
    assert set(arms) == {"L", "P", "S"} and arms["L"]["x"] > arms["S"]["x"] and arms["S"]["y"] < arms["L"]["y"], arms
    assert re.fullmatch(r"\d+(\.\d+)? (mm|cm)", d.find_element("id", "scale-label").text)
    line = d.find_element("id", "scale-line").rect
    assert 0.05 * img["width"] < line["width"] <= 0.21 * img["width"], (line, img)
    assert d.find_element("id", "color-bar").is_displayed()

    # the crop box: the x range cut to its lower half takes the patient's left (the image's right)
    # away; the whole range again is the first picture
    assert d.find_element("id", "crop-x").is_displayed()
    b = d.execute_script("return window.trame.state.get('crop_range')")
    d.execute_script(f"window.trame.state.set('crop_x', [{b[0]}, {(b[0] + b[1]) / 2}])")
    cropped = _settled(d, timeout=240)  # the first cropped frame builds the crop-box kernels
    half = cropped.shape[1] // 2
    assert cropped[:, half + 8:].mean() < 0.5 * reset[:, half + 8:].mean(), "the cropped half still shows"
    assert _changed(cropped[:, :half - 8], reset[:, :half - 8]) < 2.0  # the kept half is unchanged
    d.execute_script(f"window.trame.state.set('crop_x', [{b[0]}, {b[1]}])")
    assert _changed(_settled(d), reset) < 1.0

    # a new opacity point, by double-clicking the editor's opacity canvas high up in the middle
    canvas = d.find_elements("css selector", "#tf-editor canvas.controls-canvas")[0]
    n_opacity = len(d.execute_script("return window.trame.state.get('opacity_nodes')"))
    ActionChains(d).move_to_element_with_offset(canvas, -canvas.size["width"] // 6, -canvas.size["height"] // 3) \
        .double_click().perform()
    _wait(lambda: len(d.execute_script("return window.trame.state.get('opacity_nodes')")) > n_opacity, 30,
          "the new opacity point to reach the state")
    edited = _settled(d)
    assert _changed(reset, edited) > 1.0

    # another preset
    d.execute_script("window.trame.state.set('preset', 'ct-skin')")
    skin = _settled(d)
    assert _changed(edited, skin) > 1.0

    # a bad path: message in the page, the old volume still renders
    field = d.find_element("id", "load-path")
    if field.tag_name != "input":
        field = field.find_element("css selector", "input")
    field.send_keys("no/such/scan", Keys.ENTER)
    err = _wait(lambda: d.find_element("id", "error").text, 30, "the error message")
    assert "no/such/scan" in err
    d.execute_script("window.trame.state.set('error', '')")
    field.send_keys(Keys.CONTROL, "a")
    field.send_keys(Keys.DELETE)
    field.send_keys("/etc/passwd", Keys.ENTER)  # outside the folder: refused, nothing read
    err = _wait(lambda: d.find_element("id", "error").text, 30, "the refusal")
    assert "only scans under" in err and "x:0:0" not in err
    d.execute_script("window.trame.state.set('blending', 'maximum')")
    mip = _settled(d)
    assert mip.std() > 1.0 and _changed(skin, mip) > 1.0
    assert float(d.execute_script("return window.trame.state.get('transport_ms')")) >= 0

    # an out-of-range value from the client: a message, and the control goes back
    d.execute_script("window.trame.state.set('error', ''); window.trame.state.set('ambient', 5)")
    err = _wait(lambda: d.find_element("id", "error").text, 30, "the out-of-range message")
    assert "ambient" in err
    _wait(lambda: d.execute_script("return window.trame.state.get('ambient')") == pytest.approx(0.1), 30,
          "the ambient control to go back to 0.1")

    # the background colour picker (a native colour input)
    d.execute_script("window.trame.state.set('error', '')")  # the message would cover the corner
    d.execute_script("const e = document.querySelector('input[type=color]'); e.value = '#ffffff';"
                     "e.dispatchEvent(new Event('input', {bubbles: true}))")
    white = _settled(d)
    corner = white[10:20, 10:20].reshape(-1, 3)  # a corner of the view, below the app bar's shadow
    assert np.all(corner >= 250), corner.min(axis=0)

    # the snapshot button downloads the full-quality frame as a PNG
    from PIL import Image

    d.find_element("id", "snapshot").click()
    png = _wait(lambda: next(iter(downloads.glob("*.png")), None), 30, "the snapshot download")
    time.sleep(0.5)
    w, h = _frame_size(d)
    snap = Image.open(png)
    assert snap.format == "PNG" and snap.size == (w, h) and np.asarray(snap).std() > 1.0

    # a second tab on the same server gets frames too
    first_tab = d.current_window_handle
    d.switch_to.new_window("tab")
    d.get(_url(d, first_tab))
    _wait(lambda: d.find_element("css selector", "#view img").is_displayed(), 60, "a frame in the second tab")
    assert _view_pixels(d).std() > 1.0
    d.close()
    d.switch_to.window(first_tab)


def _evil_site(tmp_path, viewer_url):
    """A page served from another origin (another port of the same machine) that tries the viewer's
    WebSocket, with and without the token in hand, and records what happened."""
    import functools
    import http.server

    ws = viewer_url.split("?")[0].replace("http://", "ws://") + "ws"
    (tmp_path / "evil.html").write_text(f"""<html><body><script>
window.result = [];
for (const name of ["plain", "again"]) {{
  const ws = new WebSocket("{ws}");
  ws.onopen = () => window.result.push(name + ":open");
  ws.onmessage = () => window.result.push(name + ":message");
  ws.onerror = () => window.result.push(name + ":error");
  ws.onclose = () => window.result.push(name + ":close");
}}
fetch("{viewer_url}", {{mode: "cors"}}).then(r => r.text()).then(t => window.result.push("fetch:" + t.slice(0, 40)))
  .catch(() => window.result.push("fetch:blocked"));
</script></body></html>""")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"http://127.0.0.1:{httpd.server_address[1]}/evil.html"


def test_viewer_refuses_other_pages_and_clients_without_the_token(server, driver, tmp_path):
    """Issue #16: a page of another origin gets no socket (even knowing the token), a browser without
    the token gets no page, and a NaN resize from the real page leaves the view working."""
    d = driver
    main_tab = d.current_window_handle
    httpd, evil = _evil_site(tmp_path, server)
    try:
        d.switch_to.new_window("tab")
        d.get(evil)
        result = _wait(lambda: (r := d.execute_script("return window.result")) and
                       sum(x.endswith(":close") for x in r) == 2 and any(x.startswith("fetch:") for x in r) and r,
                       30, "the other origin's sockets to close")
        assert not any(x.endswith((":open", ":message")) for x in result), result
        assert "fetch:blocked" in result, result  # no CORS: the page cannot read the viewer's answer
        d.close()
    finally:
        httpd.shutdown()
    d.switch_to.window(main_tab)

    # without the token (a browser that never had the URL: no cookie) there is no page
    base = server.split("?")[0]
    d.switch_to.new_window("tab")
    d.execute_cdp_cmd("Network.clearBrowserCookies", {})
    d.get(base)
    assert "access token" in d.find_element("tag name", "body").text
    assert not d.find_elements("id", "view")
    d.get(server)  # the printed URL works again, and sets the cookie a reload needs
    _wait(lambda: d.find_element("css selector", "#view img").is_displayed() and _frames(d) > 0, 90,
          "a frame after opening the printed URL")
    d.refresh()
    _wait(lambda: d.find_element("css selector", "#view img").is_displayed() and _frames(d) > 0, 90,
          "a frame after a reload (the URL no longer holds the token)")

    # a NaN resize sent by the page itself: dropped, and the mouse still turns the camera
    d.execute_script("window.trame.client.getConnection().getSession().call('trame.rca.size', "
                     "['view', 'self', {w: NaN, h: NaN, p: NaN}])")
    d.execute_script("window.trame.client.getConnection().getSession().call('trame.rca.size', "
                     "['view', 'self', {w: 40000, h: 40000, p: 1}])")
    _settled(d, 120)
    w, h = _frame_size(d)
    assert 0 < w * h <= 1920 * 1200  # the CPU's cap on frames at rest, whatever size the page claims
    r = d.find_element("css selector", "#view img").rect  # the real size again (the page sends it on resizes)
    d.execute_script("window.trame.client.getConnection().getSession().call('trame.rca.size', "
                     f"['view', 'self', {{w: {int(r['width'])}, h: {int(r['height'])}, p: 1}}])")
    _settled(d)
    before = _camera(d)
    view = d.find_element("id", "view")
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(d).move_to_element(view).click_and_hold().move_by_offset(50, 0).pause(0.2).release().perform()
    _settled(d)
    assert np.linalg.norm(np.subtract(_camera(d)["position"], before["position"])) > 1.0
    d.close()
    d.switch_to.window(main_tab)


def test_an_array_opened_directly_in_the_browser(driver):
    """Issue #19: ``wv.Viewer(ndarray, spacing=...)`` serves a page that shows the array (a bright cube)."""
    import warpvol as wv

    data = np.zeros((24, 32, 40), np.float32)
    data[6:18, 8:24, 10:30] = 1.0
    v = wv.Viewer(data, tf="mr-default", device="cpu", max_size=64, spacing=(1.0, 1.0, 2.0))
    url = v.serve(block=False)
    d = driver
    main_tab = d.current_window_handle
    try:
        d.switch_to.new_window("tab")
        d.get(url)
        # the still may already be at full quality when the tab is looked at: wait for that state,
        # not for a frame newer than now (none comes to a page that is left alone)
        _wait(lambda: d.find_element("css selector", "#view img").is_displayed()
              and "full quality" in d.find_element("id", "readout").text, 120, "a full-quality frame of the array")
        time.sleep(0.5)  # the <img> swaps its source asynchronously
        px = _view_pixels(d)
        assert px.std() > 1.0 and px.max() > 50, "the cube is not on screen"
        assert "24" in d.execute_script("return window.trame.state.get('volume_info')")  # (40, 32, 24) dims
        d.close()
    finally:
        d.switch_to.window(main_tab)
        v.stop()


NOTEBOOK_CELLS = [
    "import asyncio, urllib.request\nimport warpvol as wv\nfrom warpvol.cli import sample_path\n"
    "v = wv.Viewer(sample_path(), device='cpu', max_size=48)",
    "await v.show()",
    # fetched from a thread: the kernel's event loop is the one serving the page
    "r = await asyncio.to_thread(urllib.request.urlopen, v.app.ui.url)\nprint('status', r.status)\n"
    "import urllib.error\ntry:\n    await asyncio.to_thread(urllib.request.urlopen, v.app.ui.url.split('?')[0])\n"
    "except urllib.error.HTTPError as e:\n    print('tokenless', e.code)",
    "v.update(blending='maximum')\nv.camera = wv.Camera.orbit(v.volume, azimuth=40)\n"
    "print('frame', v.settings.blending, v.screenshot(size=(40, 30)).shape)",
]


def test_viewer_in_a_notebook():
    """``await Viewer.show()`` in a Jupyter kernel shows an iframe in its cell whose server answers."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(c) for c in NOTEBOOK_CELLS]
    nbclient.NotebookClient(nb, timeout=180, kernel_name="python3").execute()
    html = [o["data"].get("text/html", "") for o in nb.cells[1].outputs if o.get("output_type") == "display_data"]
    assert any("<iframe" in h and "trame__template" in h for h in html), nb.cells[1].outputs
    text = "".join(o.get("text", "") for c in nb.cells[2:] for o in c.outputs if o.get("output_type") == "stream")
    assert "status 200" in text and "tokenless 403" in text and "frame maximum (30, 40, 3)" in text, text
    assert any("secret=" in h for h in html)  # the iframe carries the token


def test_missing_browser_skips_with_how_to_install_or_fails_in_ci(monkeypatch):
    monkeypatch.setitem(globals(), "CHROMIUM", "/nonexistent/chromium")
    monkeypatch.delenv("WARPVOL_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="apt-get install -y chromium chromium-driver"):
        _browser_or_skip()
    monkeypatch.setenv("WARPVOL_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="/nonexistent/chromium"):
        _browser_or_skip()
