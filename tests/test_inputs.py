"""Arrays, grids and paths in (issue #19, item 4): render, Renderer and Viewer take what napari's
view_image and PyVista's add_volume take, through one conversion (warpvol.as_volume)."""

import numpy as np
import pytest

import warpvol as wv

W, H = 20, 16


def blob(shape=(6, 7, 8)):
    """(z, y, x) float32: an off-centre block, so a wrong axis order or geometry shows."""
    a = np.zeros(shape, np.float32)
    a[1:4, 2:6, 1:4] = 1.0
    a[3:5, 1:3, 5:7] = 0.5
    return a


def frame(source, **kw):
    tf = wv.TransferFunction.preset("gray-ramp", value_range=(0, 1))
    vol = wv.as_volume(source, **{k: v for k, v in kw.items() if k in ("spacing", "origin", "scale", "translate")})
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20)
    return wv.render(source, tf, cam, device="cpu", width=W, height=H, **kw)


def test_render_takes_an_array_as_a_volume_of_it():
    a = blob()
    img = frame(a)
    np.testing.assert_array_equal(img, frame(wv.Volume(a)))
    assert img[..., 3].max() > 0.1  # something was drawn


def test_spacing_origin_and_napari_scale_translate():
    a = blob()
    vol = wv.as_volume(a, spacing=(1.0, 2.0, 3.0), origin=(10, 20, 30))
    np.testing.assert_allclose(vol.spacing, (1, 2, 3))
    np.testing.assert_allclose(vol.origin, (10, 20, 30))
    napari = wv.as_volume(a, scale=(3.0, 2.0, 1.0), translate=(30, 20, 10))  # (z, y, x), as napari's
    np.testing.assert_allclose(napari.spacing, vol.spacing)
    np.testing.assert_allclose(napari.origin, vol.origin)
    np.testing.assert_array_equal(frame(a, scale=(3.0, 2.0, 1.0)), frame(wv.Volume(a, spacing=(1, 2, 3))))
    assert not np.array_equal(frame(a, scale=(3.0, 2.0, 1.0)), frame(a, spacing=(3.0, 2.0, 1.0)))
    with pytest.raises(ValueError, match=r"spacing= \(x, y, z\) or scale= \(z, y, x\), not both"):
        wv.render(a, spacing=(1, 1, 1), scale=(1, 1, 1))
    with pytest.raises(ValueError, match="translate must have 3 components"):
        wv.as_volume(a, translate=(1, 2))


def test_renderer_takes_an_array_and_keeps_it_unchanged():
    a = blob()
    r = wv.Renderer(a, device="cpu", spacing=(0.5, 0.5, 2.0))
    np.testing.assert_allclose(r.volume.spacing, (0.5, 0.5, 2.0))
    np.testing.assert_array_equal(r.volume.data, a)
    a[0, 0, 0] = 7.0  # the renderer's copy is its own
    assert r.volume.data[0, 0, 0] == 0.0


def test_pyvista_image_data_in():
    pv = pytest.importorskip("pyvista")
    vol = wv.Volume(blob(), spacing=(1.0, 2.0, 0.5), origin=(3, 4, 5))
    grid = vol.to_pyvista()
    assert isinstance(grid, pv.ImageData)
    np.testing.assert_array_equal(frame(grid), frame(vol))
    from vtkmodules.vtkCommonDataModel import vtkImageData  # a bare VTK object, as a VTK reader gives

    bare = vtkImageData()
    bare.DeepCopy(grid)
    np.testing.assert_array_equal(frame(bare), frame(vol))
    with pytest.raises(ValueError, match="spacing cannot be given with a pyvista.ImageData"):
        wv.render(grid, spacing=(1, 1, 1))
    with pytest.raises(TypeError, match=r"got pyvista\.\S*PolyData, which is not a regular grid"):
        wv.render(pv.Sphere())
    with pytest.raises(TypeError, match=r"got pyvista\.\S*MultiBlock, which is not a regular grid"):
        wv.render(pv.MultiBlock([grid]))


def test_a_path_is_loaded():
    vol = wv.load(wv.sample_path(), progress=False)
    kw = dict(device="cpu", width=W, height=H)
    np.testing.assert_array_equal(wv.render(wv.sample_path(), **kw), wv.render(vol, **kw))
    np.testing.assert_array_equal(wv.render(str(wv.sample_path()), **kw), wv.render(vol, **kw))
    with pytest.raises(FileNotFoundError, match="no/such"):
        wv.render("/no/such/scan")


def test_the_bundled_sample_path():
    p = wv.sample_path()
    assert p.is_dir() and len(list(p.glob("*.dcm"))) == 28 and (p / "LICENSE").is_file()
    assert wv.load(p, progress=False).shape == (28, 128, 128)


@pytest.mark.parametrize("bad, name", [({}, "dict"), ([1, 2, 3], "list"), (None, "NoneType"), (3.5, "float")])
def test_unsupported_types_name_the_type_and_what_is_accepted(bad, name):
    for call in (lambda: wv.render(bad), lambda: wv.Renderer(bad), lambda: wv.as_volume(bad)):
        with pytest.raises(TypeError) as err:
            call()
        message = str(err.value)
        assert f"got {name}" in message
        assert "warpvol.Volume" in message and "NumPy array indexed (z, y, x)" in message
        assert "pyvista.ImageData" in message and "path" in message


def test_geometry_of_a_volume_is_its_own():
    with pytest.raises(ValueError, match="spacing cannot be given with a warpvol.Volume"):
        wv.Renderer(wv.Volume(blob()), spacing=(1, 1, 1))


def test_viewer_takes_an_array_and_a_grid():
    pytest.importorskip("trame")
    pytest.importorskip("pyvista")
    a = blob()
    v = wv.Viewer(a, device="cpu", scale=(2.0, 1.0, 1.0), size=(W, H))
    np.testing.assert_array_equal(v.volume.data, a)
    np.testing.assert_allclose(v.volume.spacing, (1.0, 1.0, 2.0))
    assert v.screenshot().shape == (H, W, 3)
    g = wv.Viewer(wv.Volume(a, spacing=(1, 2, 3)).to_pyvista(), device="cpu", size=(W, H))
    np.testing.assert_allclose(g.volume.spacing, (1, 2, 3))
    with pytest.raises(TypeError, match="Viewer takes .* got dict"):
        wv.Viewer({}, device="cpu")
