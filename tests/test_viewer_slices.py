"""The viewer's slice panes (no browser): three PNGs in the state, equal to ``wv.slice`` through
the camera's focal point in the session's transfer function, redrawn after a pan or a TF change
on still frames only, and not computed at all with the "slices" switch off."""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest

import warpvol as wv

pytest.importorskip("trame")
PIL = pytest.importorskip("PIL.Image")

# (nz, ny, nx) = (12, 16, 20) voxels of (x, y, z) = (1, 1.5, 2) mm: extents 19, 22.5, 22 mm.
SPACING = (1.0, 1.5, 2.0)


def _volume():
    z, y, x = np.meshgrid(np.arange(12), np.arange(16), np.arange(20), indexing="ij")
    data = (-1000.0 + 60.0 * x + 40.0 * y + 90.0 * z).astype(np.float32)  # varies along every axis
    return wv.Volume(data, spacing=SPACING, origin=(-5.0, 3.0, 7.0))


def _decode(url: str) -> np.ndarray:
    head, b64 = url.split(",", 1)
    assert head == "data:image/png;base64"
    img = PIL.open(io.BytesIO(base64.b64decode(b64)))
    assert img.mode == "RGBA"
    return np.asarray(img).astype(int)


def _expected(volume, tf, focal_point, name, spacing):
    axis = {"axial": 2, "coronal": 1, "sagittal": 0}[name]
    rgba = wv.slice(volume, name, position=focal_point[axis], tf=tf, spacing=spacing)
    return np.round(np.clip(rgba, 0, 1) * 255).astype(int)


def _still(app):
    app._on_frame({"quality": "still", "size": (32, 32)})


@pytest.fixture
def app():
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    return ViewerApp(Session(_volume(), "ct-bone", device="cpu", size=(32, 32)))


def _images(app):
    return {n: _decode(app.state[f"slice_{n}"]) for n in ("axial", "coronal", "sagittal")}


def _check_against_slice(app):
    fp = app.session.camera.focal_point
    # Pixel sizes by hand: the finer of the plane's two voxel spacings (all images are < 192 px).
    for name, sp in (("axial", 1.0), ("coronal", 1.0), ("sagittal", 1.5)):
        got = _images(app)[name]
        want = _expected(app.session.volume, app.session.tf, fp, name, sp)
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1, name


def test_panes_are_wv_slice_through_the_focal_point(app):
    assert app.state.slices is True and app.state.slice_axial == ""  # nothing before a still frame
    _still(app)
    imgs = _images(app)
    # (rows, cols): axial y × x, coronal z × x, sagittal z × y (at 1.5 mm: 22/1.5 → 15, 22.5/1.5 → 16)
    assert imgs["axial"].shape == (23, 20, 4) and imgs["coronal"].shape == (23, 20, 4)
    assert imgs["sagittal"].shape == (15, 16, 4)
    # Orientation: values grow with x (patient left: image right), y (back: down), z (head: up).
    ax, co, sa = (imgs[n][..., :3].sum(-1) for n in ("axial", "coronal", "sagittal"))
    assert ax[10, -1] != ax[10, 0] and ax[-1, 10] != ax[0, 10] and co[0, 10] != co[-1, 10]
    assert np.all(imgs["axial"][..., 3] == 255) and sa.std() > 0
    _check_against_slice(app)


def test_panes_follow_a_pan_and_a_tf_change_on_still_frames_only(app):
    _still(app)
    old = {n: app.state[f"slice_{n}"] for n in ("axial", "coronal", "sagittal")}
    n0 = app.panes.computed
    _still(app)  # the same view again: nothing recomputed
    assert app.panes.computed == n0
    cam = app.session.camera
    shift = np.array([3.0, -4.5, 6.0])
    app.session.camera = wv.Camera(position=tuple(np.add(cam.position, shift)),
                                   focal_point=tuple(np.add(cam.focal_point, shift)), view_up=cam.view_up,
                                   view_angle=cam.view_angle)
    app._on_frame({"quality": "interactive"})  # a moving frame: the panes wait
    assert app.panes.computed == n0 and app.state.slice_axial == old["axial"]
    _still(app)
    assert app.panes.computed == n0 + 1
    for n in ("axial", "coronal", "sagittal"):
        assert app.state[f"slice_{n}"] != old[n], n
    _check_against_slice(app)
    moved = {n: app.state[f"slice_{n}"] for n in ("axial", "coronal", "sagittal")}
    # A TF change from the page's editor: other colours.
    color, opacity = app.state.color_nodes, app.state.opacity_nodes
    app._on_nodes(color_nodes=[[x, [b, g, r]] for x, (r, g, b) in color], opacity_nodes=opacity)
    assert not app.state.error
    _still(app)
    assert app.panes.computed == n0 + 2 and app.state.slice_axial != moved["axial"]
    _check_against_slice(app)


def test_nothing_is_computed_with_the_switch_off(app, monkeypatch):
    from warpvol.viewer import slicepanes

    calls = []
    real = slicepanes.slices.slice
    monkeypatch.setattr(slicepanes.slices, "slice", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    app.state.slices = False
    app._on_slices(slices=False)
    cam = app.session.camera
    app.session.camera = wv.Camera(position=tuple(np.add(cam.position, 2.0)),
                                   focal_point=tuple(np.add(cam.focal_point, 2.0)), view_up=cam.view_up)
    _still(app)
    app._on_frame({"quality": "full"})
    assert calls == [] and app.panes.computed == 0 and app.state.slice_axial == ""
    app.state.slices = True
    app._on_slices(slices=True)  # back on: drawn at once, for the current focal point
    assert len(calls) == 3 and app.state.slice_axial
    _check_against_slice(app)


def test_large_volume_panes_are_at_most_192_pixels():
    from warpvol.viewer import slicepanes

    vol = wv.Volume(np.zeros((6, 8, 300), np.float32), spacing=(0.5, 1.0, 1.0))
    imgs = slicepanes.pane_images(vol, wv.TransferFunction.preset("ct-bone"), vol.center)
    assert 185 <= imgs["axial"].shape[1] <= 192 and imgs["axial"].shape[0] < 10
    assert max(imgs["sagittal"].shape[:2]) <= 192
    # isotropic pixels: the axial image keeps the box's aspect (149.5 mm by 7 mm)
    rows, cols = imgs["axial"].shape[:2]
    assert abs(cols / rows - 149.5 / 7) / (149.5 / 7) < 0.2
