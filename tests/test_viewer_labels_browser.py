"""The viewer's label toggle in a real browser (headless Chromium through Selenium): the page
lists the labels as chips, closing one hides that label in the next frame, and putting it back
restores the image. Skips without a browser, as tests/test_viewer_browser.py does."""

from __future__ import annotations

import select
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from test_viewer_browser import _browser_or_skip, _changed, _frames, _free_port, _settled, _view_pixels, _wait

pytestmark = pytest.mark.slow

SERVE = textwrap.dedent("""
    import numpy as np, warpvol as wv
    seg = np.zeros((16, 16, 16), np.uint8)
    seg[3:13, 3:13, 2:8] = 1
    seg[3:13, 3:13, 8:14] = 2
    lm = wv.LabelMap(seg, colors={1: (1.0, 0.2, 0.1), 2: (0.1, 0.4, 1.0)}, names={1: "red", 2: "blue"})
    v = wv.Viewer(lm, device="cpu", max_size=160)
    v.serve(port={port}, block=False)
    print("warpvol viewer:", v.url, flush=True)
    import time
    while True:
        time.sleep(1)
""")


@pytest.fixture(scope="module")
def label_page():
    _browser_or_skip()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    from test_viewer_browser import CHROMEDRIVER, CHROMIUM

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-c", SERVE.replace("{port}", str(port))], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    url, lines, deadline = None, [], time.monotonic() + 120
    while url is None and time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stdout], [], [], 1.0)[0]:
            line = proc.stdout.readline()
            lines.append(line)
            if line.startswith("warpvol viewer: http"):
                url = line.split()[2]
    if url is None:
        proc.kill()
        pytest.fail("the label viewer did not print its URL:\n" + "".join(lines))
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1100,760"):
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.set_page_load_timeout(60)
    d.get(url)
    yield d
    d.quit()
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_closing_a_label_chip_hides_the_label(label_page):
    d = label_page
    _wait(lambda: d.find_element("css selector", "#view img").is_displayed() and _frames(d) > 0, 120, "a first frame")
    chips = _wait(lambda: d.find_elements("css selector", ".labels-shown .v-chip"), 30, "the label chips")
    assert [c.text.strip() for c in chips] == ["1 red", "2 blue"]
    _wait(lambda: "full quality" in d.find_element("id", "readout").text, 120, "a full-quality frame")
    time.sleep(1.0)  # the <img> swaps its source asynchronously
    both = _view_pixels(d)
    reds = ((both[..., 0] > both[..., 2] + 40)).sum()
    assert reds > 20, "label 1 (red) faces the camera"
    closes = d.find_elements("css selector", ".labels-shown .v-chip .v-chip__close")
    assert len(closes) == 2
    closes[0].click()  # close the "1 red" chip
    _wait(lambda: d.execute_script("return window.trame.state.get('labels_visible')") == [2], 30,
          "the page's visible labels to lose label 1")
    blue = _settled(d, 120)
    assert _changed(both, blue) > 1.0
    assert ((blue[..., 0] > blue[..., 2] + 40)).sum() < 0.2 * reds, "label 1 hidden: the red is gone"
    d.execute_script("window.trame.state.set('labels_visible', [1, 2])")
    back = _settled(d, 120)
    assert np.abs(back - both).mean() < 1.0
