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
