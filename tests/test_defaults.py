"""Defaults from the data (issue #19, item 5): the preset from the values as well as the modality,
the editor over the data's range, isosurfaces shaded, the default camera facing the patient."""

import numpy as np
import pytest

import warpvol as wv
from warpvol.reference import render_reference
from warpvol.transfer import default_preset, hounsfield_evidence

W, H = 24, 20


@pytest.fixture(scope="module")
def sample():
    return wv.load(wv.sample_path(), progress=False)


def _mha(path, vol):
    """``vol`` as a MetaImage with no Modality field (what a conversion tool writes)."""
    nz, ny, nx = vol.shape
    header = (f"ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
              f"TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = {' '.join(map(str, vol.origin))}\n"
              f"ElementSpacing = {' '.join(map(str, vol.spacing))}\nDimSize = {nx} {ny} {nz}\n"
              "ElementType = MET_SHORT\nElementDataFile = LOCAL\n")
    path.write_bytes(header.encode() + vol.data.astype("<i2").tobytes())
    return path


# -- the preset ---------------------------------------------------------------------------------
def test_a_ct_without_modality_opens_in_ct_bone(sample, tmp_path):
    vol = wv.load(_mha(tmp_path / "head.mha", sample))
    assert vol.modality is None and vol.value_range == (-1024.0, 772.0)  # the file
    assert default_preset(vol) == "ct-bone"
    assert wv.TransferFunction.default_for(vol).name == "ct-bone"
    assert wv.Renderer(vol, device="cpu").tf.name == "ct-bone"
    assert hounsfield_evidence(vol).startswith("HU-like values -1024…772")
    array = wv.Volume(np.asarray(sample.data))  # an array of HU, as wv.render(ndarray) gets it
    assert default_preset(array) == "ct-bone"


def test_data_that_is_not_hu_keeps_mr_default(sample):
    rng = np.random.default_rng(0)
    for data in (rng.integers(0, 256, (8, 9, 10)).astype(np.uint8),  # MR-like uint8
                 rng.random((8, 9, 10), dtype=np.float32),  # normalised
                 rng.normal(0, 300, (20, 20, 20)).astype(np.float32),  # signed, but no air at -1000
                 np.full((4, 4, 4), -1000, np.int16)):  # air only: no tissue
        vol = wv.Volume(data)
        assert default_preset(vol) == "mr-default", hounsfield_evidence(vol)
    # the modality is believed over the values, both ways
    assert default_preset(wv.Volume(np.asarray(sample.data), modality="MR")) == "mr-default"
    assert default_preset(wv.Volume(np.zeros((2, 2, 2), np.uint8), modality="CT")) == "ct-bone"
    assert default_preset(wv.Volume(np.asarray(sample.data), modality="OT")) == "ct-bone"  # "other": no modality


def test_the_viewer_opens_a_ct_without_modality_in_ct_bone(sample):
    pytest.importorskip("trame")
    from warpvol.viewer.session import Session

    vol = wv.Volume(np.asarray(sample.data), spacing=sample.spacing)
    session = Session(vol, device="cpu", size=(W, H))
    assert session.settings.preset == "ct-bone" and session.tf.name == "ct-bone"


# -- the editor's range ---------------------------------------------------------------------------
def test_adjust_range_keeps_the_function_inside_the_range():
    tf = wv.TransferFunction.preset("ct-bone")
    cut = tf.adjust_range((-1024.0, 772.0))
    assert cut.domain == (-1024.0, 772.0) and cut.name == "ct-bone"
    v = np.linspace(-1024.0, 772.0, 1001)
    np.testing.assert_allclose(cut.evaluate(v), tf.evaluate(v), rtol=0, atol=1e-15)
    assert list(cut.opacity_values) == [-1024.0, 150.0, 400.0, 772.0]
    wide = tf.adjust_range((-3024.0, 4000.0))  # wider than the preset: its end values, clamped
    np.testing.assert_array_equal(wide.evaluate([-3024.0, 4000.0]), tf.evaluate([-1024.0, 3071.0]))
    with pytest.raises(ValueError, match="lo < hi"):
        tf.adjust_range((5.0, 5.0))


def test_the_editor_spans_the_data_not_the_preset(sample):
    pytest.importorskip("trame")
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session
    from warpvol.viewer.state import nodes_to_tf

    app = ViewerApp(Session(sample, device="cpu", size=(W, H)))
    assert app.state.tf_range == [-1024.0, 772.0] == app.state.value_range  # was the preset's -1024…3071
    centres = [h[0] for h in app.state.histogram]
    assert -1024.0 < centres[0] < centres[-1] < 772.0
    shown = nodes_to_tf(app.state.color_nodes, app.state.opacity_nodes)
    v = np.linspace(-1024.0, 772.0, 777)
    np.testing.assert_allclose(shown.evaluate(v), app.session.tf.evaluate(v), rtol=0, atol=1e-12)
    tf = app.session.tf
    app._on_nodes(color_nodes=app.state.color_nodes, opacity_nodes=app.state.opacity_nodes)  # the page's echo
    assert app.session.tf is tf and not app.state.error
    opacity = [list(n) for n in app.state.opacity_nodes]
    opacity[2][1] = 0.9  # the user raises the 400 HU point
    app._on_nodes(color_nodes=app.state.color_nodes, opacity_nodes=opacity)
    assert app.session.tf is not tf and app.session.tf.evaluate([400.0])[0, 3] == pytest.approx(0.9)


# -- isosurfaces shaded ---------------------------------------------------------------------------
def test_isosurface_is_shaded_by_default():
    iso = wv.RenderSettings(blending="isosurface", isovalue=0.5)
    assert iso.shade is None and iso.resolved_shade and iso.config().shade
    assert not wv.RenderSettings().resolved_shade  # composite: off, as PyVista
    assert not iso.replace(shade=False).resolved_shade  # asked for: kept
    assert wv.RenderSettings().replace(blending="isosurface", isovalue=1).resolved_shade  # follows the blending


def test_default_isosurface_render_is_the_shaded_one(sample):
    kw = dict(device="cpu", width=W, height=H, blending="isosurface", isovalue=300.0)
    cam = wv.Camera.orbit(sample, azimuth=20)
    default = wv.render(sample, "ct-bone", cam, **kw)
    np.testing.assert_array_equal(default, wv.render(sample, "ct-bone", cam, shade=True, **kw))
    assert np.abs(default - wv.render(sample, "ct-bone", cam, shade=False, **kw)).max() > 0.1
    tf = wv.TransferFunction.preset("ct-bone")
    small = dict(width=8, height=8, blending="isosurface", isovalue=300.0)
    np.testing.assert_array_equal(render_reference(sample, tf, cam, **small),
                                  render_reference(sample, tf, cam, shade=True, **small))


def test_the_cli_isosurface_is_shaded_unless_told(tmp_path):
    from warpvol.cli import _parser

    args = _parser().parse_args(["render", "--blending", "isosurface", "--isovalue", "300"])
    assert args.shade is None  # left to RenderSettings: shaded
    assert _parser().parse_args(["render", "--no-shade"]).shade is False
    assert _parser().parse_args(["orbit", "--shade"]).shade is True


def test_the_viewer_shades_an_isosurface(sample):
    pytest.importorskip("trame")
    from warpvol.viewer.app import ViewerApp
    from warpvol.viewer.session import Session

    app = ViewerApp(Session(sample, device="cpu", size=(W, H)))
    assert app.state.shade is False
    app._make_setter("blending")(blending="isosurface")
    assert app.session.settings.shade is True and app.state.shade is True  # the switch shows it
    app._make_setter("shade")(shade=False)  # and it can be turned off
    assert app.session.settings.shade is False


# -- the default camera faces the patient ---------------------------------------------------------
def _hits_y(vol, tf, camera, isovalue):
    """World y (LPS: + is posterior) of the isosurface points the camera sees."""
    r = wv.Renderer(vol, tf, device="cpu")
    r.render(camera, width=32, height=32, blending="isosurface", isovalue=isovalue, depth=True)
    origins, dirs = camera.rays(32, 32)
    hit = np.isfinite(r.depth) & (r.depth > 0)
    return (origins + dirs * np.where(hit, r.depth, 0)[..., None])[hit][:, 1]


def test_the_default_camera_shows_the_face_of_the_bundled_ct(sample):
    """Its skull's front (the orbits, DICOM's -y) faces the default camera, head up."""
    cam = wv.Camera.orbit(sample)
    assert cam.position[1] < sample.center[1] and cam.view_up == (0.0, 0.0, 1.0)
    ys = _hits_y(sample, "ct-bone", cam, 300.0)
    bone = np.argwhere(sample.data >= 300)  # (k, j, i); y = origin + j * spacing (identity direction)
    y_front = sample.origin[1] + bone[:, 1].min() * sample.spacing[1]
    y_back = sample.origin[1] + bone[:, 1].max() * sample.spacing[1]
    assert ys.size > 50 and np.median(ys) < y_front + 0.35 * (y_back - y_front)  # the front of the skull
    back = _hits_y(sample, "ct-bone", wv.Camera.orbit(sample, azimuth=180), 300.0)
    assert np.median(back) > y_back - 0.35 * (y_back - y_front)  # and azimuth 180 the back of it


def _face_phantom(x, y, z, anterior_sign):
    """Head (0 HU) with a nose (1000 HU, 12–20 mm in front) and a bun (the same, behind); the
    face towards +y when ``anterior_sign`` is 1, towards -y when it is -1."""
    a = anterior_sign * y  # > 0 towards the face
    head = (np.abs(x) < 20) & (np.abs(y) < 20) & (np.abs(z) < 20)
    knob = (np.abs(x) < 6) & (np.abs(z) < 6) & (np.abs(a) > 12) & (np.abs(a) < 20)
    return np.where(knob, 1000.0, np.where(head, 0.0, -1000.0))


def _centre_hit_y(vol, azimuth=0.0):
    """World (LPS) y of the 500 HU surface at the image centre, seen from ``Camera.orbit``."""
    cam = wv.Camera.orbit(vol, azimuth=azimuth)
    r = wv.Renderer(vol, "ct-bone", device="cpu")
    r.render(cam, width=W, height=H, blending="isosurface", isovalue=500.0, depth=True)
    origins, dirs = cam.rays(W, H)
    t = r.depth[H // 2, W // 2]
    assert np.isfinite(t) and t > 0
    return float((origins + dirs * t)[H // 2, W // 2, 1])


def test_a_dicom_series_stored_back_to_front_still_shows_the_face(tmp_path):
    """Rows running posterior → anterior and columns right → left (ImageOrientationPatient
    -1 0 0 0 -1 0): the loader's LPS geometry puts the nose in front of the default camera."""
    from test_io import write_slice

    n, d = 48, 1.0
    c = (np.arange(n) - (n - 1) / 2) * d
    for k in range(n):
        z = c[k]
        # pixel (r, col) sits at position + col * d * (-x) + r * d * (-y): x and y fall from +c[-1]
        x = c[-1] - np.arange(n)[None, :] * d
        y = c[-1] - np.arange(n)[:, None] * d
        pixels = _face_phantom(x, y, np.full((n, n), z), anterior_sign=-1).astype(np.int16)  # LPS: front is -y
        write_slice(tmp_path / f"{k}.dcm", pixels, (c[-1], c[-1], z), orientation=(-1, 0, 0, 0, -1, 0),
                    pixel_spacing=(d, d))
    vol = wv.load(tmp_path)
    np.testing.assert_allclose(vol.direction, np.diag([-1.0, -1.0, 1.0]), atol=1e-9)
    assert _centre_hit_y(vol) == pytest.approx(-20.0, abs=1.5)  # the tip of the nose (LPS: front is -y)
    assert _centre_hit_y(vol, 180) == pytest.approx(20.0, abs=1.5)  # azimuth 180: the back of the head


def test_a_nifti_in_ras_shows_the_face(tmp_path):
    nib = pytest.importorskip("nibabel")
    n = 48
    c = np.arange(n) - (n - 1) / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")  # NIfTI array (i, j, k), RAS world, +y anterior
    affine = np.eye(4)
    affine[:3, 3] = c[0]
    nib.save(nib.Nifti1Image(_face_phantom(x, y, z, anterior_sign=+1).astype(np.int16), affine),
             tmp_path / "face.nii")
    vol = wv.load(tmp_path / "face.nii")
    assert _centre_hit_y(vol) == pytest.approx(-20.0, abs=1.5)  # RAS +y (the face) is LPS -y
    assert _centre_hit_y(vol, 180) == pytest.approx(20.0, abs=1.5)


def test_an_array_stacked_like_dicom_shows_the_face():
    """An array (z, y, x) is taken as an axial DICOM stack: row 0 anterior, slice 0 inferior."""
    n = 48
    c = np.arange(n) - (n - 1) / 2
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    vol = wv.as_volume(_face_phantom(x, y, z, anterior_sign=-1).astype(np.int16), origin=(c[0], c[0], c[0]))
    assert _centre_hit_y(vol) == pytest.approx(-20.0, abs=1.5)
