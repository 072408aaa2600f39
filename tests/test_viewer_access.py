"""Who may use the viewer (issue #16, section 1), without a browser: the token, Origin and Host
checks, which files the page may open, the checks on trame-rca's messages, and a live server
answered by a raw WebSocket client speaking wslink. The browser tests (test_viewer_browser.py)
check the same from real pages."""

from __future__ import annotations

import asyncio
import math
import os

import numpy as np
import pytest

pytest.importorskip("trame")

import warpvol as wv  # noqa: E402
from warpvol.cli import sample_path  # noqa: E402
from warpvol.viewer import interaction as ia  # noqa: E402
from warpvol.viewer.access import Access, AccessDenied, normalize_origin  # noqa: E402
from warpvol.viewer.messages import MAX_EDGE, BadMessage, check_event, check_size  # noqa: E402

PORT = 8123


def _headers(host=f"127.0.0.1:{PORT}", origin=None, cookie=None):
    h = {"Host": host}
    if origin is not None:
        h["Origin"] = origin
    if cookie is not None:
        h["Cookie"] = cookie
    return h


# -- the token, Origin and Host ------------------------------------------------------------------
def test_each_viewer_has_its_own_random_token_and_the_url_carries_it():
    a, b = Access(), Access()
    assert a.token != b.token and len(a.token) >= 32
    assert a.url(PORT) == f"http://127.0.0.1:{PORT}/?secret={a.token}"
    assert a.token not in repr(a)  # never printed by accident in a traceback
    with pytest.raises(ValueError, match="16 characters"):
        Access(token="wslink-secret")


def test_the_page_needs_the_token_or_its_cookie():
    acc = Access()
    with pytest.raises(AccessDenied, match=r"\?secret="):
        acc.check_request("/", _headers(), None, PORT)
    with pytest.raises(AccessDenied):
        acc.check_request("/index.html", _headers(), "wslink-secret", PORT)  # wslink's public default
    assert acc.check_request("/", _headers(), acc.token, PORT) is True  # proves it: the cookie is set
    cookie = acc.set_cookie_header(PORT).split(";")[0]
    assert acc.token not in cookie  # the cookie holds an HMAC, not the token
    assert acc.check_request("/index.html", _headers(cookie=cookie), None, PORT) is False  # a reload
    with pytest.raises(AccessDenied):
        acc.check_request("/", _headers(cookie=cookie), None, PORT + 1)  # another server's cookie
    with pytest.raises(AccessDenied):
        Access().check_request("/", _headers(cookie=cookie), None, PORT)  # another viewer's cookie
    # trame's public JavaScript is served as it is; everything that matters goes over the WebSocket
    assert acc.check_request("/assets/index.js", _headers(), None, PORT) is False


@pytest.mark.parametrize("origin", ["http://evil.example", f"http://evil.example:{PORT}", "null",
                                    f"http://127.0.0.1:{PORT + 1}", "file://", "http://127.0.0.1"])
def test_pages_from_other_origins_are_refused_even_with_the_token(origin):
    acc = Access()
    with pytest.raises(AccessDenied, match="not allowed"):
        acc.check_request("/ws", _headers(origin=origin), acc.token, PORT)


def test_own_origin_and_allowed_origins_pass():
    acc = Access(allow_origins=("https://Proxy.example:8443/",))
    assert acc.allow_origins == ("https://proxy.example:8443",)
    for origin in (f"http://127.0.0.1:{PORT}", "https://proxy.example:8443"):
        acc.check_request("/ws", _headers(origin=origin), None, PORT)
    acc.check_request("/ws", _headers(host=f"localhost:{PORT}", origin=f"http://localhost:{PORT}"), None, PORT)
    with pytest.raises(ValueError, match="origin looks like"):
        normalize_origin("proxy.example")


@pytest.mark.parametrize("host", [f"evil.example:{PORT}", f"10.0.0.5:{PORT}", "127.0.0.1:9", "", "[::1"])
def test_dns_rebinding_and_other_host_names_are_refused_on_loopback(host):
    acc = Access()
    with pytest.raises(AccessDenied):
        acc.check_request("/", _headers(host=host), acc.token, PORT)


def test_a_network_listener_takes_any_host_name_but_still_checks_token_and_origin():
    acc = Access(host="0.0.0.0")
    acc.check_request("/", _headers(host=f"gpu-server.lan:{PORT}"), acc.token, PORT)
    with pytest.raises(AccessDenied):
        acc.check_request("/", _headers(host=f"gpu-server.lan:{PORT}"), None, PORT)
    with pytest.raises(AccessDenied):
        acc.check_request("/ws", _headers(host=f"gpu-server.lan:{PORT}", origin="http://evil.example"),
                          acc.token, PORT)
    assert acc.url(PORT).startswith(f"http://127.0.0.1:{PORT}/?secret=")


# -- files the page may open ---------------------------------------------------------------------
def test_opening_files_is_off_by_default():
    with pytest.raises(AccessDenied, match="--allow-open"):
        Access().resolve_open(str(sample_path()))


def test_only_paths_inside_the_allowed_folder_open(tmp_path):
    root = tmp_path / "scans"
    (root / "ct").mkdir(parents=True)
    (root / "ct" / "a.npy").write_bytes(b"")
    outside = tmp_path / "private.txt"
    outside.write_text("secret")
    acc = Access(allow_open=root)
    assert acc.resolve_open("ct/a.npy") == (root / "ct" / "a.npy").resolve()
    assert acc.resolve_open(str(root / "ct")) == (root / "ct").resolve()
    (root / "link").symlink_to(outside)  # a link inside pointing outside: refused, as the target is
    messages = set()
    for p in ("../private.txt", str(outside), "link", "/etc/passwd", "/no/such/file", "ct/../../private.txt"):
        with pytest.raises(AccessDenied) as e:
            acc.resolve_open(p)
        messages.add(str(e.value))
    assert len(messages) == 1, messages  # the same words whether or not the path exists
    for bad in ("", "   ", "a\x00b", None, 3):
        with pytest.raises(AccessDenied):
            acc.resolve_open(bad)
    with pytest.raises(ValueError, match="existing folder"):
        Access(allow_open=tmp_path / "missing")


def test_page_messages_carry_no_file_contents(tmp_path):
    acc = Access(allow_open=tmp_path)
    msg = acc.page_message(tmp_path / "x.raw", ValueError("bad magic b'root:x:0:0:' in header\nline 2"))
    assert "root:x" not in msg and "line 2" not in msg and msg.startswith("could not open x.raw:")
    assert len(acc.page_message(tmp_path / "y", ValueError("z" * 5000))) < 300


# -- trame-rca's messages --------------------------------------------------------------------------
@pytest.mark.parametrize("size", [{"w": math.nan, "h": 300}, {"w": 0, "h": 300}, {"w": -5, "h": 300},
                                  {"w": 300, "h": 300, "p": math.nan}, {"w": 300, "h": 300, "p": 0},
                                  {"w": "300", "h": 300}, {"w": True, "h": 300}, [300, 300], None,
                                  {"w": math.inf, "h": 300}])
def test_bad_resizes_are_refused(size):
    with pytest.raises(BadMessage):
        check_size(size)


def test_huge_resizes_are_capped():
    assert check_size({"w": 40000, "h": 40000, "p": 2}) == {"w": MAX_EDGE, "h": MAX_EDGE, "p": 2.0}


@pytest.mark.parametrize("event", [{"type": "MouseMove", "x": math.nan, "y": 1}, {"type": "Explode"},
                                   {"x": 1}, {"type": "MouseWheel", "spinY": math.inf}, "MouseMove",
                                   {"type": "MouseMove", "x": [1], "y": 2}])
def test_bad_events_are_refused(event):
    with pytest.raises(BadMessage):
        check_event(event)


def _app(volume):
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    return ViewerApp(Session(volume, device="cpu", size=(32, 32)))


@pytest.fixture(scope="module")
def volume():
    return wv.load(sample_path(), progress=False)


def test_one_bad_message_does_not_break_the_view(volume):
    app = _app(volume)
    session = app.session
    rendered = []
    app.adapter._scheduler.schedule_render = lambda: rendered.append(1)  # no event loop here
    app.adapter.update_size("self", {"w": 200, "h": 100, "p": 1})
    size = session.size
    app.adapter.update_size("self", {"w": math.nan, "h": 100, "p": 1})  # dropped
    app.adapter.update_size("self", {"w": 200, "h": 100, "p": math.nan})  # dropped
    app.adapter.on_interaction("self", {"type": "MouseMove", "x": math.nan, "y": 3})  # dropped
    assert session.size == size
    cam0 = session.camera
    app.adapter.on_interaction("self", {"type": "LeftButtonPress", "x": 100, "y": 50})
    app.adapter.on_interaction("self", {"type": "MouseMove", "x": 140, "y": 50})
    app.adapter.on_interaction("self", {"type": "LeftButtonRelease", "x": 140, "y": 50})
    assert session.camera.position != cam0.position  # the drag still turns the camera
    assert session.screenshot().std() > 1


def test_wheel_zoom_never_reaches_the_focal_point(volume):
    cam = wv.Camera.orbit(volume)
    tb = ia.Trackball(cam, (100, 100))
    for _ in range(5000):
        tb.scroll(-5.0)  # zoom in as far as it goes
    near = tb.camera.distance
    assert near == pytest.approx(cam.distance * ia.Trackball.ZOOM_RANGE[0], rel=1e-6)
    assert all(math.isfinite(x) for x in (*tb.camera.position, *tb.camera.basis()[2]))
    for _ in range(5000):
        tb.scroll(5.0)
    assert tb.camera.distance == pytest.approx(cam.distance * ia.Trackball.ZOOM_RANGE[1], rel=1e-6)
    tb.press("right", 0, 0)
    for k in range(1, 6):
        tb.move(0, k * 1e6)  # wild right-drags up: no overflow, and clamped too
    assert tb.camera.distance == pytest.approx(near, rel=1e-6)
    par = ia.Trackball(wv.Camera.orbit(volume, parallel_projection=True), (100, 100))
    for _ in range(5000):
        par.scroll(-5.0)
    assert par.camera.effective_parallel_scale > 0 and np.isfinite(par.camera.effective_parallel_scale)


# -- a live server, spoken to as a script or another page would ------------------------------------
def _wslink_client():
    import msgpack
    from wslink.chunking import UnChunker, generate_chunks

    class Client:
        def __init__(self, ws):
            self.ws, self.unchunker, self.n = ws, UnChunker(), 0
            self.unchunker.set_max_message_size(1 << 26)

        async def call(self, method, args=(), rpc_id=None):
            self.n += 1
            rpc_id = rpc_id or f"rpc:c0:{self.n}"
            msg = msgpack.packb({"wslink": "1.0", "id": rpc_id, "method": method, "args": list(args), "kwargs": {}})
            for chunk in generate_chunks(msg, 0):
                await self.ws.send_bytes(chunk)
            while True:  # skip publications, wait for the answer to this call
                reply = self.unchunker.process_chunk((await self.ws.receive(timeout=60)).data)
                if reply is not None and reply.get("id") == rpc_id:
                    return reply

    return Client


@pytest.fixture(scope="module")
def served(volume):
    v = wv.Viewer(volume, device="cpu", max_size=32)
    url = v.serve(block=False)
    yield v, url
    v.stop()


def _run(coro):
    return asyncio.run(asyncio.wait_for(coro, 120))


def test_live_server_refuses_pages_and_sockets_without_the_token(served):
    import aiohttp

    v, url = served
    base = url.split("?")[0]
    ws_url = base.replace("http://", "ws://") + "ws"
    Client = _wslink_client()

    async def scenario():
        async with aiohttp.ClientSession() as http:
            async with http.get(base) as r:
                assert r.status == 403 and "access token" in await r.text()
            async with http.get(url) as r:
                assert r.status == 200 and "warpvol-viewer-" in " ".join(r.headers.getall("Set-Cookie", []))
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:  # a page of another site
                await http.ws_connect(ws_url, headers={"Origin": "http://evil.example"})
            assert e.value.status == 403
        async with aiohttp.ClientSession() as fresh:  # no cookie: what a script or another user has
            async with fresh.ws_connect(ws_url) as ws:
                c = Client(ws)
                hello = await c.call("wslink.hello", [{"secret": "wslink-secret"}], "system:c0:0")
                assert "error" in hello and "Authentication" in hello["error"]["message"]
                state = await c.call("trame.state.get")
                assert "error" in state and "result" not in state  # nothing of the viewer's state
                trig = await c.call("trame.trigger", ["load_path", ["/etc/passwd"], {}])
                assert "error" in trig
            async with fresh.ws_connect(ws_url) as ws:  # the token works
                c = Client(ws)
                hello = await c.call("wslink.hello", [{"secret": v.app.access.token}], "system:c0:0")
                assert "result" in hello
                state = await c.call("trame.state.get")
                assert "volume_info" in state["result"]["state"]
                # even an authenticated page opens no file unless the viewer was started with --allow-open
                await c.call("trame.trigger", ["load_path", [os.devnull], {}])
                assert "--allow-open" in v.app.state.error

    _run(scenario())


def test_cli_access_options(capsys, tmp_path):
    from warpvol.cli import main

    assert main(["view", "--no-browser", "--allow-open", str(tmp_path / "nope")]) == 2
    assert "--allow-open must name an existing folder" in capsys.readouterr().err
    assert main(["view", "--no-browser", "--allow-origin", "evil.example"]) == 2
    assert "origin looks like" in capsys.readouterr().err


# -- issue #29 item 9: every spelling of the page, framing, tracebacks, the browser's command line ---
@pytest.mark.parametrize("path", ["/index.html/", "//index.html", "/./index.html", "/index.html/.", "/x/../index.html",
                                  "/assets/../index.html", "/index.html%2f", "/%69ndex.html", "/no-such-page",
                                  "/index.htm", "/index.html\\", "/ws/"])
def test_every_spelling_of_the_page_needs_the_token(path):
    acc = Access()
    with pytest.raises(AccessDenied, match=r"\?secret="):
        acc.check_request(path, _headers(), None, PORT)
    assert acc.check_request(path, _headers(), acc.token, PORT) is True


@pytest.mark.parametrize("path", ["/assets/index.js", "/assets/vue.css", "/fonts/mdi.woff2", "/favicon.ico", "/ws"])
def test_public_files_and_the_websocket_need_no_token(path):
    assert Access().check_request(path, _headers(), None, PORT) is False  # the WebSocket checks `hello`


def _get(http, url, **kw):
    return http.get(url, allow_redirects=False, **kw)


def test_live_server_every_reply_forbids_framing_and_every_page_path_needs_the_token(served):
    import aiohttp

    v, url = served
    base = url.split("?")[0]
    token = f"?secret={v.app.access.token}"

    async def scenario():
        replies = {}
        async with aiohttp.ClientSession() as http:
            for name, u in [("page", base + "index.html" + token), ("root", base + token), ("no token", base),
                            ("asset", None), ("slash variant", base + "index.html/"),
                            ("double slash", base + "/index.html"),
                            ("missing", base + "no/such/file")]:
                if u is None:  # one of trame's public scripts, named in the page
                    async with _get(http, base + "index.html" + token) as r:
                        html = await r.text()
                    src = html.split('<script src="', 1)[1].split('"', 1)[0].lstrip("./")
                    u = base + src
                async with _get(http, u) as r:
                    replies[name] = (r.status, dict(r.headers), await r.text())
        return replies

    replies = _run(scenario())
    assert replies["page"][0] == 200 and replies["asset"][0] == 200 and replies["root"][0] in (301, 302)
    for name in ("no token", "slash variant", "double slash", "missing"):
        status, _, text = replies[name]
        assert status == 403 and "access token" in text and "<html" not in text.lower(), (name, status, text[:200])
    for name, (status, headers, _) in replies.items():
        assert headers.get("X-Frame-Options") == "DENY", (name, status, headers)
        assert headers.get("Content-Security-Policy") == "frame-ancestors 'none'", (name, status, headers)


def test_jupyter_iframe_may_be_framed_by_local_notebooks_only():
    from warpvol.viewer import JUPYTER_FRAME_ANCESTORS
    from warpvol.viewer.access import frame_headers

    h = frame_headers(JUPYTER_FRAME_ANCESTORS + ("https://hub.example",))
    assert "X-Frame-Options" not in h and h["Content-Security-Policy"].startswith("frame-ancestors 'self' ")
    assert "https://hub.example" in h["Content-Security-Policy"] and "*" not in h["Content-Security-Policy"].split(
        "frame-ancestors", 1)[1].replace(":*", "")  # no wildcard host: only loopback pages and the named ones


def test_live_server_rpc_errors_carry_no_traceback(served, caplog):
    import logging

    import aiohttp

    v, url = served
    ws_url = url.split("?")[0].replace("http://", "ws://") + "ws"
    Client = _wslink_client()

    async def scenario():
        async with aiohttp.ClientSession() as http, http.ws_connect(ws_url) as ws:
            c = Client(ws)
            await c.call("wslink.hello", [{"secret": v.app.access.token}], "system:c0:0")
            # a trigger called with arguments it does not take: it raises inside the server
            return await c.call("trame.trigger", ["snapshot_png", ["/etc/passwd", 1, 2], {"bad": True}])

    with caplog.at_level(logging.ERROR, logger="warpvol"):
        reply = _run(scenario())
    err = reply["error"]
    text = repr(err)
    assert "Traceback" not in text and "File \"" not in text and ".py" not in text and "TypeError" not in text, err
    assert "data" not in err and "log" in err["message"] and len(err["message"]) < 200
    logged = "\n".join(r.getMessage() for r in caplog.records if r.name.startswith("warpvol"))
    assert "Traceback" in logged and "TypeError" in logged  # the server keeps the whole story


def test_the_browser_is_opened_on_a_private_file_not_on_the_url(volume, monkeypatch):
    import stat
    import webbrowser
    from pathlib import Path
    from urllib.parse import unquote, urlsplit

    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda u, *a, **k: opened.append(u) or True)
    v = wv.Viewer(volume, device="cpu", max_size=32)
    try:
        url = v.show()  # outside Jupyter: a browser tab
        assert len(opened) == 1 and v.app.access.token not in opened[0], opened  # not on its command line
        path = Path(unquote(urlsplit(opened[0]).path))
        assert opened[0].startswith("file://") and path.is_file()
        assert stat.S_IMODE(path.stat().st_mode) == 0o600 and stat.S_IMODE(path.parent.stat().st_mode) == 0o700
        assert url in path.read_text().replace("&amp;", "&")  # the file sends the browser on to the URL
    finally:
        v.stop()
    assert not path.exists()  # removed with the server


def test_cli_opens_the_browser_on_a_private_file(volume, monkeypatch, capsys):
    import webbrowser

    from warpvol.cli import main
    from warpvol.viewer import Viewer

    from trame_server.core import Server

    from warpvol.viewer.app import ViewerApp

    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda u, *a, **k: opened.append(u) or True)

    def start(self, port=None, **_):  # "listens" at once and returns: what warpvol view does once it listens
        self._running_port = port
        self.controller.on_server_ready()

    monkeypatch.setattr(Server, "start", start)
    monkeypatch.setattr(ViewerApp, "_on_ready", lambda self, **_: None)  # trame-rca's view needs a real start
    monkeypatch.setattr(Server, "protocol_call", lambda self, *a, **k: None)  # ... and so do its widgets
    assert main(["view", str(sample_path()), "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    assert "?secret=" in printed  # the user still gets the URL on the terminal
    assert len(opened) == 1 and "secret" not in opened[0] and opened[0].startswith("file://"), opened


# -- issue #29 item 11: errors that name the problem; page messages without file contents -----------
@pytest.fixture
def no_serving(monkeypatch):
    """``warpvol view`` returns as soon as it would listen (an option accepted by mistake must not
    serve for ever in a test)."""
    from trame_server.core import Server

    monkeypatch.setattr(Server, "start", lambda self, **_: None)


@pytest.mark.parametrize("host", ["8.8.8.8", "no-such-host.invalid"])
def test_cli_host_this_machine_cannot_listen_on(capsys, no_serving, host):
    from warpvol.cli import main

    assert main(["view", "--no-browser", "--device", "cpu", "--host", host]) == 2
    err = capsys.readouterr().err
    assert f"--host {host}" in err.replace("'", "") and "127.0.0.1" in err and "ssh -L" in err, err
    with pytest.raises(ValueError, match=f"host '?{host}"):
        wv.Viewer(np.zeros((4, 4, 4), np.float32), device="cpu").serve(host=host, block=False)


@pytest.mark.parametrize("value", ["-5", "0", "3", "100000"])
def test_cli_max_size_out_of_range_is_refused(capsys, no_serving, value):
    from warpvol.cli import main

    assert main(["view", "--no-browser", "--device", "cpu", "--max-size", value]) == 2
    err = capsys.readouterr().err
    assert "--max-size" in err and "16 to 8192" in err and value in err, err
    with pytest.raises(ValueError, match="max_size must be a whole number of pixels from 16 to 8192"):
        wv.Viewer(np.zeros((4, 4, 4), np.float32), device="cpu", max_size=int(value))


def test_page_messages_echo_no_header_values(tmp_path, caplog):
    import logging

    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    secret = "hunter2-private-words"
    (tmp_path / "bad.nrrd").write_bytes(f"NRRD0004\ntype: {secret}\ndimension: 3\nsizes: 2 2 2\n"
                                        "encoding: raw\n\n12345678".encode())
    (tmp_path / "bad.raw").write_bytes(b"root:x:0:0:" + secret.encode())
    app = ViewerApp(Session(wv.Volume(np.zeros((4, 4, 4), np.float32)), device="cpu", size=(16, 16)),
                    access=Access(allow_open=tmp_path))
    for name in ("bad.nrrd", "bad.raw"):
        with caplog.at_level(logging.WARNING, logger="warpvol"):
            asyncio.run(app._load(name))
        assert app.state.error.startswith(f"could not open {name}:"), app.state.error
        assert secret not in app.state.error and "root:x" not in app.state.error, app.state.error
        assert str(tmp_path) not in app.state.error  # nor where the folder is
    assert secret in caplog.text  # the server's log keeps the reader's message
