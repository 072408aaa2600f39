"""The viewer without a browser: trackball math against VTK's own camera, settings mapping,
refusals of bad input, frames through the session on the CPU, and the scheduler's frame dropping."""

from __future__ import annotations

import asyncio
import io
import math
import time

import numpy as np
import pytest

import warpvol as wv
from warpvol.cli import sample_path
from warpvol.viewer import interaction as ia
from warpvol.viewer.state import ViewSettings, frame_settings, nodes_to_tf, parse_color, tf_to_nodes

vtk = pytest.importorskip("vtkmodules.vtkRenderingCore")

W, H = 400, 300


def _cam(**kw):
    base = dict(position=(10.0, -500.0, 40.0), focal_point=(5.0, 0.0, -3.0), view_up=(0.1, 0.0, 1.0), view_angle=30.0)
    base.update(kw)
    return wv.Camera(**base)


def _vtk_cam(cam: wv.Camera):
    c = vtk.vtkCamera()
    c.SetPosition(*cam.position)
    c.SetFocalPoint(*cam.focal_point)
    c.SetViewUp(*cam.view_up)
    c.OrthogonalizeViewUp()
    c.SetViewAngle(cam.view_angle)
    return c


def _same(cam: wv.Camera, c, atol=1e-6):
    np.testing.assert_allclose(cam.position, c.GetPosition(), atol=atol * 500)
    np.testing.assert_allclose(cam.focal_point, c.GetFocalPoint(), atol=atol * 500)
    np.testing.assert_allclose(cam.basis()[2], c.GetViewUp(), atol=1e-6)


def _project(cam: wv.Camera, point, width, height):
    """Pixel (col, row from the top) where a world point lands, perspective."""
    forward, right, up = cam.basis()
    v = np.subtract(point, cam.position)
    z = v @ forward
    half_h = math.tan(math.radians(cam.view_angle) / 2)
    x = (v @ right) / z / (half_h * width / height)
    y = (v @ up) / z / half_h
    return (x + 1) * width / 2, (1 - y) * height / 2


# -- trackball math: the same numbers as vtkInteractorStyleTrackballCamera --------------------------
def test_rotate_matches_vtk_azimuth_elevation():
    cam = _cam()
    dx, dy = 37.0, -21.0
    got = ia.rotate(cam, dx, dy, W, H)
    c = _vtk_cam(cam)  # what TrackballCamera::Rotate does, step by step
    c.Azimuth(dx * (-20.0 / W) * 10.0)
    c.Elevation(dy * (-20.0 / H) * 10.0)
    c.OrthogonalizeViewUp()
    _same(got, c)


def test_rotate_right_drag_turns_camera_left_by_hand():
    # Camera on -y looking at the origin, z up: a drag of W/20 px to the right is -10 deg azimuth,
    # which moves the eye towards -x (the scene turns with the mouse).
    d = 500.0
    cam = wv.Camera(position=(0, -d, 0), focal_point=(0, 0, 0), view_up=(0, 0, 1))
    got = ia.rotate(cam, W / 20, 0, W, H)
    np.testing.assert_allclose(got.position, (-d * math.sin(math.radians(10)), -d * math.cos(math.radians(10)), 0),
                               atol=1e-9)
    np.testing.assert_allclose(got.view_up, (0, 0, 1), atol=1e-12)


def test_rotate_over_the_pole_keeps_a_valid_frame():
    cam = _cam()
    for _ in range(40):  # 40 drags of 10 degrees elevation: over the top and beyond
        cam = ia.rotate(cam, 0.0, -H / 20, W, H)
    f, r, u = cam.basis()
    assert abs(f @ u) < 1e-9 and abs(np.linalg.norm(u) - 1) < 1e-9
    assert cam.distance == pytest.approx(_cam().distance)


def test_dolly_matches_vtk():
    cam = _cam()
    got = ia.drag_dolly(cam, 30.0, H)
    c = _vtk_cam(cam)
    c.Dolly(1.1 ** (10.0 * 30.0 / (H / 2)))
    _same(got, c)
    assert got.distance < cam.distance  # dragging up zooms in


def test_wheel_one_notch_is_vtks_factor_and_fractions_are_smooth():
    cam = _cam()
    assert ia.wheel(cam, -1).distance == pytest.approx(cam.distance / 1.1**2)
    assert ia.wheel(cam, 1).distance == pytest.approx(cam.distance * 1.1**2)
    half = ia.wheel(cam, -0.5).distance  # a touchpad sends fractions
    assert cam.distance > half > ia.wheel(cam, -1).distance
    assert ia.wheel(cam, -1000).distance == pytest.approx(cam.distance / 1.1 ** (2 * ia.MAX_SPIN))


def test_parallel_dolly_changes_scale_not_position():
    cam = _cam(parallel_projection=True, parallel_scale=100.0)
    got = ia.dolly(cam, 2.0)
    assert got.parallel_scale == pytest.approx(50.0) and got.position == cam.position


def test_pan_keeps_the_point_under_the_mouse():
    cam = _cam()
    fp = np.asarray(cam.focal_point)
    c0, r0 = _project(cam, fp, W, H)
    got = ia.pan(cam, 25.0, 10.0, H)  # mouse right 25 px and up 10 px (display y is up)
    c1, r1 = _project(got, fp, W, H)
    assert c1 - c0 == pytest.approx(25.0, abs=1e-6)
    assert r1 - r0 == pytest.approx(-10.0, abs=1e-6)
    np.testing.assert_allclose(np.subtract(got.position, cam.position), np.subtract(got.focal_point, fp))


def test_spin_rolls_about_the_view_direction():
    cam = _cam()
    got = ia.spin(cam, W, H / 2, W / 2, H, W, H)  # from 3 o'clock to 12 o'clock: +90 degrees
    c = _vtk_cam(cam)
    c.Roll(90.0)
    _same(got, c)


def test_trackball_buttons_and_modifiers():
    cam = _cam()
    tb = ia.Trackball(cam, (W, H))
    tb.handle({"type": "LeftButtonPress", "x": 100, "y": 100})
    assert tb.active and tb.motion == "rotate"
    assert tb.handle({"type": "MouseMove", "x": 130, "y": 90})
    _same(tb.camera, _vtk_rotate(cam, 30, -10))
    tb.handle({"type": "LeftButtonRelease", "x": 130, "y": 90})
    assert not tb.active
    assert not tb.handle({"type": "MouseMove", "x": 200, "y": 200})  # no button: nothing moves
    for event, motion in ((dict(type="LeftButtonPress", shiftKey=1), "pan"),
                          (dict(type="MiddleButtonPress"), "pan"),
                          (dict(type="RightButtonPress"), "dolly"),
                          (dict(type="LeftButtonPress", ctrlKey=1), "spin")):
        tb.handle({"x": 0, "y": 0, **event})
        assert tb.motion == motion
        tb.release()
    before = tb.camera
    tb.handle({"type": "StartMouseWheel", "spinY": -1, "x": 0, "y": 0})  # vtk-js repeats it as MouseWheel
    assert tb.camera is before
    tb.handle({"type": "MouseWheel", "spinY": -1, "x": 0, "y": 0})
    assert tb.camera.distance == pytest.approx(before.distance / 1.21)


def _vtk_rotate(cam, dx, dy):
    c = _vtk_cam(cam)
    c.Azimuth(dx * (-20.0 / W) * 10.0)
    c.Elevation(dy * (-20.0 / H) * 10.0)
    c.OrthogonalizeViewUp()
    return c


@pytest.mark.parametrize("event", [{"type": "MouseMove", "x": "a", "y": 0}, {"type": "MouseMove", "x": float("nan")},
                                   {"x": 1}, {"type": "MouseWheel", "spinY": None}])
def test_trackball_refuses_malformed_events(event):
    tb = ia.Trackball(_cam(), (W, H))
    tb.press("left", 0, 0)
    with pytest.raises(ValueError):
        tb.handle(event)


# -- settings -------------------------------------------------------------------------------------
def test_frame_settings_are_the_render_settings_at_the_frame_size():
    s = ViewSettings().replace(shade=True, ambient=0.3, background=(0.1, 0.2, 0.3), blending="isosurface",
                               isovalue=1000.0)
    full = frame_settings(s, 320, 200, step=0.5)
    assert isinstance(full, wv.RenderSettings) and (full.width, full.height) == (320, 200)
    assert full.step == pytest.approx(0.5) and full.pixel == "uint8" and full.background == (0.1, 0.2, 0.3)
    assert full.lighting == wv.Lighting(ambient=0.3) and full.resolved_shade and full.isovalue == (1000.0,)
    coarse = frame_settings(s, 320, 200, step=0.5, interactive=True)
    assert (coarse.width, coarse.height) == (160, 100) and coarse.step == pytest.approx(1.0)


def test_view_settings_keep_no_defaults_of_their_own():
    """Issue #18: the viewer's settings are the library's RenderSettings (its defaults, its checks)."""
    v = ViewSettings()
    assert v.render == wv.RenderSettings(pixel="uint8")
    lighting = wv.Lighting()
    assert (v.ambient, v.diffuse, v.specular, v.specular_power) == (lighting.ambient, lighting.diffuse,
                                                                     lighting.specular, lighting.specular_power)
    r = wv.RenderSettings()
    assert (v.blending, v.interpolation, v.skip, v.block_size, v.background) == (
        r.blending, r.interpolation, r.skip, r.block_size, r.background)


def test_every_page_control_reaches_the_frame(session):
    """Each control the page sends changes the RenderSettings of the next frame (none dropped)."""
    from warpvol.viewer.app import SETTING_KEYS

    changes = dict(blending="isosurface", isovalue=123.0, shade=False, ambient=0.35, diffuse=0.45, specular=0.55,
                   specular_power=33.0, step_factor=1.5, interpolation="exact", skip="block", block_size=8,
                   background="#336699", cmap="gray", preset="ct-skin")
    b = session.volume.bounds
    crop = {f"crop_{a}": [b[2 * i] + 1.0, b[2 * i + 1] - 1.0] for i, a in enumerate("xyz")}
    changes.update(crop)
    assert set(changes) >= set(SETTING_KEYS), set(SETTING_KEYS) - set(changes)
    for key, value in changes.items():
        session.update(**{key: value})
    f = session.frame_settings("still")
    assert (f.blending, f.isovalue, f.resolved_shade, f.interpolation, f.skip, f.block_size) == (
        "isosurface", (123.0,), False, "exact", "block", 8)
    assert f.lighting == wv.Lighting(ambient=0.35, diffuse=0.45, specular=0.55, specular_power=33.0)
    assert f.step == pytest.approx(1.5 * min(session.volume.spacing)) and session.control("step_factor") == 1.5
    assert f.background == pytest.approx((0x33 / 255, 0x66 / 255, 0x99 / 255))
    assert session.settings.cmap == "gray" and session.tf.name == "ct-skin"
    assert f.crop_box.bounds == pytest.approx(tuple(v for k in ("crop_x", "crop_y", "crop_z") for v in crop[k]))


def test_viewer_takes_the_librarys_render_settings(volume):
    pytest.importorskip("trame")
    v = wv.Viewer(volume, device="cpu", settings=wv.RenderSettings(blending="maximum", step=0.7))
    assert v.settings.render.blending == "maximum" and v.session.frame_settings("still").step == pytest.approx(0.7)
    v.settings = wv.RenderSettings(blending="minimum")
    assert v.settings.blending == "minimum" and v.session.frame_settings("still").pixel == "uint8"


@pytest.mark.parametrize("change", [dict(blending="bogus"), dict(ambient=2.0), dict(ambient="x"), dict(block_size=3.5),
                                    dict(block_size=40), dict(shade="yes"), dict(background="#zzzzzz"),
                                    dict(background=(2, 0, 0)), dict(step_factor=float("inf")), dict(isovalue="nan"),
                                    dict(preset="nope"), dict(nonsense=1)])
def test_settings_refuse_bad_values(change):
    s = ViewSettings()
    with pytest.raises(ValueError):
        s.replace(**change)


def test_parse_color():
    assert parse_color("#ff8000") == (1.0, 128 / 255, 0.0)
    assert parse_color([0, 0.5, 1]) == (0.0, 0.5, 1.0)


def test_tf_nodes_round_trip_and_refusals():
    tf = wv.TransferFunction.preset("ct-skin")
    color, opacity = tf_to_nodes(tf)
    back = nodes_to_tf(color, opacity)
    np.testing.assert_allclose(back.lut(), tf.lut())
    for bad in ([[0, 1.5], [1, 0.2]], [[0, 0.1], [0, 0.2]], [["a", 0.1]], [], "x"):
        with pytest.raises(ValueError):
            nodes_to_tf(color, bad)


def test_device_composite_matches_the_host_one(volume):
    from warpvol.viewer import frames
    from warpvol.viewer.session import Session

    s = Session(volume, device="cpu", size=(40, 30))
    st = s.frame_settings("still").replace(background=(0.2, 0.4, 0.6))
    float_frame = s.renderer.render(s.camera, st.replace(pixel="float32"))
    ref = wv.to_uint8(wv.composite(float_frame, st.background))
    got = frames.render_frame(s.renderer, s.camera, st)
    assert got.dtype == np.uint8 and got.shape == (30, 40, 3)
    assert np.abs(got.astype(int) - ref).max() <= 1  # rounding half up vs NumPy's half to even


# -- the session on the CPU -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def volume():
    return wv.load(sample_path(), progress=False)


@pytest.fixture
def session(volume):
    from warpvol.viewer.session import Session

    return Session(volume, device="cpu", size=(48, 40))


def _decode(content):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(content)).convert("RGB"), dtype=np.float32)


def test_session_frames_coarse_and_fine(session):
    content, meta = session.frame("interactive")
    assert meta["type"] == "image/jpeg" and (meta["w"], meta["h"]) == (24, 20)
    assert _decode(content).shape == (20, 24, 3)
    content, meta = session.frame("still")
    assert meta["type"] == "image/jpeg" and (meta["w"], meta["h"]) == (48, 40)
    assert np.abs(_decode(content) - session.screenshot()).mean() < 3  # quality 95
    session.still_format = "png"
    content, meta = session.frame("still")
    assert meta["type"] == "image/png" and (meta["w"], meta["h"]) == (48, 40)
    still = _decode(content)
    np.testing.assert_array_equal(still, session.screenshot().astype(np.float32))  # PNG is lossless
    assert still.std() > 1 and session.timings["render_ms"] > 0 and session.timings["encode_ms"] > 0


def test_session_camera_tf_and_settings_change_the_image(session):
    base = session.screenshot().astype(np.float32)
    session.process_interaction_event({"type": "LeftButtonPress", "x": 10, "y": 10})
    session.process_interaction_event({"type": "MouseMove", "x": 25, "y": 10})
    assert session.interactive()
    session.process_interaction_event({"type": "LeftButtonRelease", "x": 25, "y": 10})
    turned = session.screenshot().astype(np.float32)
    assert np.abs(turned - base).mean() > 1
    session.reset_camera()
    np.testing.assert_array_equal(session.screenshot(), base)
    session.update(preset="ct-skin")
    assert session.tf.name == "ct-skin" and np.abs(session.screenshot() - base).mean() > 1
    assert session.timings.get("tf_ms") is not None  # LUT + skip maps rebuilt, timed
    session.update(blending="maximum", background="#ffffff")
    assert session.settings.background == (1.0, 1.0, 1.0)
    assert session.screenshot()[0, 0].tolist() == [255, 255, 255]


def test_session_keeps_state_on_bad_input(session, volume):
    old = session.settings
    with pytest.raises(ValueError):
        session.update(ambient=-1)
    assert session.settings is old
    with pytest.raises(TypeError):
        session.swap_volume("not a volume")
    assert session.volume is volume and session.screenshot().std() > 1


# -- the page's handlers without a browser ------------------------------------------------------------
@pytest.fixture
def app(volume):
    pytest.importorskip("trame")
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    return ViewerApp(Session(volume, device="cpu", size=(32, 32)))


def test_app_refuses_out_of_range_values_and_puts_the_control_back(app):
    app._make_setter("ambient")(ambient=7.0)
    assert "ambient" in app.state.error and app.state.ambient == pytest.approx(0.1)
    assert app.session.settings.ambient == pytest.approx(0.1)
    app.state.value_range = [-1e12, 1e12]  # a page's copy of the range is not what the check trusts
    app._make_setter("isovalue")(isovalue=1e9)
    assert "isovalue" in app.state.error
    app._on_nodes(color_nodes=app.state.color_nodes, opacity_nodes=[[0, 3.0], [1, 0.0]])
    assert "transfer function" in app.state.error and app.session.tf.name == "ct-bone"


@pytest.mark.parametrize("name", ["no/such/scan", "LICENSE"])
def test_app_load_bad_path_keeps_the_volume(app, name, tmp_path):
    from warpvol.viewer.access import Access

    (tmp_path / "LICENSE").write_text("root:x:0:0:secret contents\n")
    app.access = Access(allow_open=tmp_path)
    before = app.session.volume
    asyncio.run(app._load(name))
    assert name in app.state.error and not app.state.loading
    assert "secret contents" not in app.state.error and "root:x" not in app.state.error
    assert app.session.volume is before and app.session.screenshot().std() > 1


def test_app_load_good_path(app, tmp_path):
    from warpvol.viewer.access import Access

    data = np.zeros((6, 8, 10), np.float32)
    data[2:4, 3:5, 4:6] = 1.0
    np.save(tmp_path / "cube.npy", data)
    app.access = Access(allow_open=tmp_path)
    asyncio.run(app._load(str(tmp_path / "cube.npy")))  # absolute paths inside the folder work too
    assert not app.state.error and app.session.volume.dims == (10, 8, 6)
    assert app.state.preset == "mr-default" and app.state.value_range == [0.0, 1.0]


@pytest.mark.parametrize("streamed", [False, True])
def test_app_opens_an_ome_zarr_in_core_or_streamed(app, tmp_path, monkeypatch, streamed):
    """Issue #29 item 11: an OME-Zarr from the open box is shown as wv.Viewer(path) shows it:
    level 0 in core when it fits, streamed otherwise (it used to fail with an internal TypeError)."""
    from warpvol.streaming.dispatch import StreamedVolume
    from warpvol.viewer.access import Access

    z, y, x = np.mgrid[:24, :24, :24]
    ball = wv.Volume((((x - 12) ** 2 + (y - 12) ** 2 + (z - 12) ** 2) < 64).astype(np.uint16) * 1000,
                     spacing=(1.0, 1.0, 1.0))
    wv.save_ome_zarr(ball, tmp_path / "ball.ome.zarr", chunks=8, progress=False)
    if streamed:  # as if level 0 did not fit in memory
        monkeypatch.setattr("warpvol.limits.fits_in_memory", lambda nbytes, *a, **k: False)
    app.access = Access(allow_open=tmp_path)
    asyncio.run(app._load("ball.ome.zarr"))
    assert not app.state.error, app.state.error
    assert isinstance(app.session.volume, StreamedVolume) == streamed
    assert app.session.volume.dims == (24, 24, 24)
    assert app.session.screenshot().std() > 1  # the ball is drawn


def test_app_opens_no_file_without_allow_open(app):
    before = app.session.volume
    asyncio.run(app._load(str(sample_path())))
    assert "--allow-open" in app.state.error and app.session.volume is before


# -- the scheduler: newest state only, coarse then fine ----------------------------------------------
class _SlowSession:
    def __init__(self):
        self.rendered = []
        self.version = 0
        self.timings = {}
        self.moving = True

    def interactive(self):
        return self.moving

    def frame(self, quality):
        v = self.version
        time.sleep(0.05)
        self.rendered.append((v, quality == "interactive"))
        return b"x", {"type": "image/jpeg"}


def test_scheduler_drops_stale_frames_and_finishes_at_full_quality():
    from warpvol.viewer.scheduler import FrameScheduler

    async def scenario():
        s = _SlowSession()
        pushed = []
        sched = FrameScheduler(s, settle_s=0.1)
        sched.set_push_callback(lambda c, m: pushed.append(m))
        for i in range(20):  # 20 requests in 0.2 s while each frame takes 0.05 s
            s.version = i
            sched.schedule_render()
            await asyncio.sleep(0.01)
        s.moving = False
        await asyncio.sleep(0.6)
        await sched.close()
        return s, pushed

    s, pushed = asyncio.run(scenario())
    assert len(s.rendered) <= 8, s.rendered  # not 20: requests made during a frame coalesce
    assert len(pushed) == len(s.rendered)
    last_version, last_interactive = s.rendered[-1]
    assert last_version == 19 and last_interactive is False  # newest state, then the still frame
    assert any(i for _, i in s.rendered[:-1])


def test_render_error_is_reported_and_the_next_frame_works(app, monkeypatch):
    from warpvol.viewer import frames

    real = frames.render_frame
    calls = []

    def flaky(*a, **kw):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("device lost")
        return real(*a, **kw)

    monkeypatch.setattr(frames, "render_frame", flaky)
    pushed = []

    async def until(condition, seconds=60.0):  # a busy 2-core machine renders slowly: wait for the event
        t0 = time.monotonic()
        while not condition() and time.monotonic() - t0 < seconds:
            await asyncio.sleep(0.05)

    async def scenario():
        app.scheduler.set_push_callback(lambda c, m: pushed.append(m))
        app.scheduler.schedule_render()
        await until(lambda: "render failed" in app.state.error)
        assert "render failed: device lost" in app.state.error and not pushed
        app.scheduler.schedule_render()
        await until(lambda: any(m.get("quality") == 100 for m in pushed))
        await app.scheduler.close()

    asyncio.run(scenario())
    assert pushed and pushed[-1]["type"] == "image/jpeg" and pushed[-1]["quality"] == 100


def test_viewer_serves_in_a_thread_and_scripts_drive_it(volume):
    pytest.importorskip("trame")
    import urllib.request

    v = wv.Viewer(volume, device="cpu", max_size=32)
    url = v.serve(block=False)
    try:
        assert url.startswith("http://127.0.0.1:")
        assert urllib.request.urlopen(url, timeout=30).status == 200
        v.update(blending="maximum")
        v.camera = wv.Camera.orbit(volume, azimuth=90)
        assert v.settings.blending == "maximum" and v.camera.position != wv.Camera.orbit(volume).position
        assert v.screenshot(size=(20, 16)).shape == (16, 20, 3)
        with pytest.raises(ValueError):
            v.update(diffuse=3)
    finally:
        v.stop()
    assert not v.server.running


def test_app_load_dicom_reports_progress(app, monkeypatch):
    from warpvol.viewer.access import Access

    seen = []
    monkeypatch.setattr(type(app), "_set_progress", lambda self, p, text: seen.append((p, text)))
    app.access = Access(allow_open=sample_path().parent)  # the page opens files only with --allow-open
    asyncio.run(app._load(sample_path().name))
    assert not app.state.error and app.session.volume.dims == (128, 128, 28)
    assert seen[-1] == (100, "Reading DICOM slices 28/28")
    assert any(text.startswith("Reading DICOM headers") for _, text in seen)


def test_load_progress_callback():
    calls = []
    wv.load(sample_path(), progress=lambda done, total, stage: calls.append((done, total, stage)))
    stages = {c[2] for c in calls}
    assert stages == {"Reading DICOM headers", "Reading DICOM slices"}
    assert (28, 28, "Reading DICOM slices") in calls and all(0 <= d <= t for d, t, _ in calls)


def test_scheduler_does_not_redraw_an_unchanged_still():
    from warpvol.viewer.scheduler import FrameScheduler

    async def scenario():
        s = _SlowSession()
        s.moving = False
        sched = FrameScheduler(s, settle_s=0.05)
        for _ in range(3):  # e.g. clicks without a drag: same view, nothing new to draw
            sched.schedule_render()
            await asyncio.sleep(0.15)
        s.version += 1
        sched.schedule_render()
        await asyncio.sleep(0.15)
        await sched.close()
        return s.rendered

    assert asyncio.run(scenario()) == [(0, False), (1, False)]


def test_view_without_the_viewer_extra_says_how_to_install(monkeypatch, capsys):
    import importlib.util

    from warpvol.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "trame_rca" else real(name, *a))
    assert main(["view", "--no-browser"]) == 2
    assert "pip install 'warpvol[viewer]'" in capsys.readouterr().err


def test_view_bad_input_is_an_error_not_a_traceback(capsys):
    from warpvol.cli import main

    assert main(["view", "/no/such/scan", "--no-browser"]) == 2
    assert "warpvol: error:" in capsys.readouterr().err


def test_isosurface_and_shading_controls_render(session):
    base = session.screenshot().astype(np.float32)
    session.update(blending="isosurface", isovalue=300.0)
    assert session.settings.shade is True  # an isosurface starts shaded (issue #19)
    session.update(shade=False)
    iso = session.screenshot().astype(np.float32)
    assert iso.std() > 1 and np.abs(iso - base).mean() > 1
    session.update(shade=True, specular=0.8, specular_power=40)
    shaded = session.screenshot().astype(np.float32)
    assert np.abs(shaded - iso).mean() > 1
    session.update(isovalue=-500.0)  # the skin instead of the bone
    assert np.abs(session.screenshot() - shaded).mean() > 1
    session.update(skip="none")
    plain = session.screenshot()
    for skip in (s for s, m in wv.march.SKIP_MODES.items() if m.build):  # the skip menu never changes the picture
        session.update(skip=skip)
        assert np.abs(session.screenshot().astype(int) - plain).max() <= 1, skip


def test_block_size_and_interpolation_controls(session):
    before = session.screenshot()
    session.update(block_size=8)
    after = session.screenshot()
    assert 8 in session.renderer._skipmaps  # skip maps built with the new block edge
    assert np.abs(after.astype(int) - before).max() <= 1
    session.update(interpolation="exact")
    assert np.abs(session.screenshot().astype(int) - before).mean() < 2  # same picture, other sampler


# -- issue #19: full-resolution stills, snapshots, kernels built ahead, page polish ------------------
class _RefiningSession(_SlowSession):
    """A session whose capped still frame is smaller than the widget, and whose first frame compiles."""

    def __init__(self):
        super().__init__()
        self.moving = False
        self.compiled = False
        self.warm = ["maximum", "isosurface"]
        self.warmed = []

    def refines(self):
        return True

    def frame(self, quality):
        self.rendered.append((self.version, quality))
        time.sleep(0.02)
        self.compiled = True
        return b"x", {"type": "image/jpeg"}

    def needs_compile(self, quality):
        return "" if self.compiled else "composite"

    def warm_up_pending(self):
        return bool(self.warm)

    def warm_up_one(self):
        time.sleep(0.05)
        self.warmed.append(self.warm.pop(0))


def test_scheduler_refines_to_full_resolution_says_when_it_compiles_and_builds_ahead_when_idle():
    from warpvol.viewer.scheduler import FrameScheduler

    notes = []

    async def scenario():
        s = _RefiningSession()
        sched = FrameScheduler(s, settle_s=0.05, on_compiling=notes.append)
        sched.schedule_render()
        await asyncio.sleep(0.5)
        sched.schedule_render()  # the same view again: nothing new to draw
        await asyncio.sleep(0.2)
        s.version += 1
        sched.schedule_render()
        await asyncio.sleep(0.3)
        await sched.close()
        return s

    s = asyncio.run(scenario())
    assert s.rendered[:2] == [(0, "still"), (0, "full")]  # the capped still, then the widget's size
    assert s.rendered[2:] == [(1, "still"), (1, "full")]  # no redraw of an unchanged view
    assert notes[:2] == ["composite (first use)", ""]  # the page said what it compiled, then stopped saying it
    assert s.warmed == ["maximum", "isosurface"]  # built while idle


def test_snapshot_and_screenshot_are_full_resolution_while_stills_respect_the_cap(volume):
    from PIL import Image

    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    app = ViewerApp(Session(volume, device="cpu", size=(32, 32)), max_size=24)
    app.session.process_resize_event(120, 90)  # the widget, in device pixels
    assert app.session.frame_size("still") == (27, 20) and app.session.refines()
    _, meta = app.session.frame("still")
    assert (meta["w"], meta["h"]) == (27, 20)
    _, meta = app.session.frame("full")
    assert (meta["w"], meta["h"]) == (120, 90)
    assert app.session.screenshot().shape == (90, 120, 3)
    png = Image.open(io.BytesIO(encode_png(app)))
    assert png.size == (120, 90)


def encode_png(app):
    from warpvol.viewer.session import encode

    return encode(app.session.screenshot(), interactive=False, still_format="png")[0]


def test_kernels_built_ahead_are_not_compiled_again(volume):
    from warpvol.viewer.session import Session

    s = Session(volume, device="cpu", size=(16, 16))
    s.frame("still")
    assert s.needs_compile("still") == ""
    s.update(blending="maximum")
    while s.warm_up_pending():
        s.warm_up_one()
    assert s.needs_compile("still") == "" and s.needs_compile("interactive") == ""
    s.update(blending="isosurface", shade=True)
    assert s.needs_compile("still") == ""


def _launched_modules(monkeypatch):
    """(modules loaded ahead by wp.load_module, modules of every kernel launched), recorded from now."""
    import warp as wp

    loaded, launched = set(), []
    load, launch = wp.load_module, wp.launch

    def load_module(module=None, *a, **k):
        loaded.add(module)
        return load(module, *a, **k)

    def spy_launch(kernel, *a, **k):
        launched.append(kernel.module)
        return launch(kernel, *a, **k)

    monkeypatch.setattr(wp, "load_module", load_module)
    monkeypatch.setattr(wp, "launch", spy_launch)
    return loaded, launched


def test_after_the_idle_warm_up_no_menu_choice_compiles(volume, monkeypatch):
    """Issue #29 item 13: once the viewer has built ahead what its menus offer (every blending,
    shading on for the lit ones, a crop box, the samples-per-ray counters), switching to any of them
    launches only kernels that were already built: no first-use compile, readout included."""
    from warpvol.viewer.session import Session

    loaded, launched = _launched_modules(monkeypatch)
    s = Session(volume, device="cpu", size=(24, 24))
    s.frame("interactive"), s.frame("still")
    while s.warm_up_pending():
        s.warm_up_one()
    ready = loaded | set(launched)
    for change in (dict(blending="maximum"), dict(blending="isosurface", shade=True), dict(blending="minimum"),
                   dict(blending="composite", shade=True), dict(shade=False, crop_x=[-50.0, 50.0])):
        launched.clear()
        s.update(**change)
        assert s.needs_compile("interactive") == "" and s.needs_compile("still") == "", change
        s.frame("interactive"), s.frame("still"), s.frame("full")
        n = s.samples_per_ray()
        assert n is not None and n > 0, change  # the readout's counter kernel was built ahead too
        new = [m for m in launched if m not in ready]
        assert not new, (change, [getattr(m, "name", m) for m in new])


def test_the_samples_readout_never_waits_for_a_compile(volume):
    """The readout's counter kernel is built next while idle instead of in front of the view; the
    readout (from at most 128² rays) then matches the still frame's own count."""
    from warpvol.viewer import frames
    from warpvol.viewer.session import Session

    s = Session(volume, device="cpu", size=(200, 160))
    s.frame("still")
    assert s.samples_per_ray() is None  # not built in this viewer yet: no compile now
    assert s.warm_up_next() == "the samples-per-ray counter of composite"
    assert s.warm_up_one() == "the samples-per-ray counter of composite"
    n = s.samples_per_ray()
    whole = frames.mean_samples(s.renderer, s.camera, s.frame_settings("still"))
    assert n == pytest.approx(whole, rel=0.1) and n > 0


def test_the_chip_names_the_kernel_a_frame_waits_for():
    """A frame asked for while a kernel is built ahead says which one ("isosurface, shaded
    (building ahead)"), not "the viewer's other kernels"."""
    from warpvol.viewer.scheduler import FrameScheduler

    notes = []

    class Slow(_RefiningSession):
        def warm_up_next(self):
            return self.warm[0] if self.warm else ""

        def warm_up_one(self):
            time.sleep(0.4)
            self.warmed.append(self.warm.pop(0))

    async def scenario():
        s = Slow()
        s.warm = ["isosurface, shaded", "maximum"]
        sched = FrameScheduler(s, settle_s=0.01, on_compiling=notes.append)
        sched.schedule_render()
        await asyncio.sleep(0.3)  # the first frames are out, the first build ahead has begun
        s.version += 1
        sched.schedule_render()  # waits for that build
        await asyncio.sleep(1.5)
        await sched.close()

    asyncio.run(scenario())
    assert "composite (first use)" in notes and "isosurface, shaded (building ahead)" in notes, notes


def test_page_polish_state(app):
    from warpvol.march.registry import BLEND_MODES

    assert app.state.trame__title == "warpvol — ct_head_phantom_128px"
    assert set(app.state.lit_blendings) == {b for b, m in BLEND_MODES.items() if m.lit}
    assert "maximum" not in app.state.lit_blendings and "composite" in app.state.lit_blendings
    assert "same picture" in app.state.interpolation_hint  # on the CPU both samplers are float32


def test_annotations_follow_the_camera_and_the_transfer_function(app):
    """Orientation marker and scale bar move with the camera; the colour bar with the editor."""
    from warpvol.scene.annotations import mm_per_pixel

    st, session = app.state, app.session
    front = {a["label"]: a for a in st.triad}
    assert front["L"]["dx"] == pytest.approx(1.0) and front["S"]["dy"] == pytest.approx(-1.0)  # face on, head up
    w, h = session.size
    assert st.scale_fraction * w * mm_per_pixel(session.camera, h) == pytest.approx(float(st.scale_label.split()[0])
                                                                                   * (10 if "cm" in st.scale_label else 1),
                                                                                   rel=1e-4)  # rounded for the page
    session.camera = wv.Camera.orbit(session.volume, azimuth=90)
    on_loop(app._on_frame, {})
    side = {a["label"]: a for a in st.triad}
    assert abs(side["L"]["dx"]) < 1e-6 and abs(abs(side["P"]["dx"]) - 1) < 1e-6  # turned: P now across
    before = st.cbar_color
    from warpvol.viewer.state import tf_to_nodes

    color, opacity = tf_to_nodes(_over_data_for(app))
    on_loop(app._on_nodes, [[color[0][0], [1.0, 0.0, 0.0]], *color[1:]], opacity)
    assert st.cbar_color != before and st.cbar_color.startswith("linear-gradient(to right, rgba(255,0,0,")


def on_loop(fn, *args, **kwargs):
    """Call a page handler as the server does, on a running event loop (it schedules a frame)."""
    async def call():
        fn(*args, **kwargs)

    asyncio.run(call())


def _over_data_for(app):
    from warpvol.viewer.app import _over_data

    return _over_data(app.session.tf, app.session.volume)


def test_crop_sliders_set_the_crop_box_and_the_whole_range_is_no_crop(app):
    """The page's three crop ranges become RenderSettings.crop_box (world mm); the whole volume
    again is None (no clipping code); a bad range is refused and the control goes back."""
    session = app.session
    (x0, x1, y0, y1, z0, z1) = session.volume.bounds
    before = session.render("still")
    xmid = (x0 + x1) / 2
    on_loop(app._make_setter("crop_x"), crop_x=[x0, xmid])
    box = session.settings.render.crop_box
    assert box is not None and box.bounds == pytest.approx((x0, xmid, y0, y1, z0, z1))
    assert session.settings.render.config().crop_box
    cut = session.render("still")
    assert np.abs(cut.astype(int) - before).mean() > 1.0
    on_loop(app._make_setter("crop_x"), crop_x=[x0 - 50, x1 + 50])  # past the volume: clamped, so the whole range
    assert session.settings.render.crop_box is None and not session.settings.render.config().crop_box
    assert np.array_equal(session.render("still"), before)
    for bad in ([xmid, x0], [float("nan"), x1], "left", [x1 + 10, x1 + 20]):
        app.state.error = ""
        on_loop(app._make_setter("crop_x"), crop_x=bad)
        assert "crop_x" in app.state.error and session.settings.render.crop_box is None, bad
        assert app.state.crop_x == [x0, x1]
