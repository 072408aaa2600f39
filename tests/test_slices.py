"""wv.slice (issue #23 item 5): voxel layers of an axis-aligned volume exactly, radiological
orientation whatever the storage order, oblique planes against scipy.ndimage.map_coordinates and
a linear field's closed form, the window and transfer-function mappings, and the errors."""

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import warpvol as wv


def grid(shape=(4, 5, 6), **kw):
    d = np.arange(np.prod(shape), dtype=np.float32).reshape(shape)
    return d, wv.Volume(d, spacing=(1.0, 2.0, 3.0), origin=(3.0, 4.0, 5.0), **kw)


def test_named_slices_of_an_axis_aligned_volume_are_its_voxel_layers():
    d, vol = grid()
    np.testing.assert_allclose(wv.slice(vol, "axial", index=2, values=True), d[2], atol=1e-9)
    # Coronal and sagittal: head at the top (the z index runs upwards), so the rows are reversed.
    np.testing.assert_allclose(wv.slice(vol, "coronal", index=1, values=True), d[::-1, 1, :], atol=1e-9)
    np.testing.assert_allclose(wv.slice(vol, "sagittal", index=3, values=True), d[::-1, :, 3], atol=1e-9)
    # position= is the world coordinate along the normal: halfway between layers 1 and 2 of z.
    mid = wv.slice(vol, "axial", position=5.0 + 1.5 * 3.0, values=True)
    np.testing.assert_allclose(mid, 0.5 * (d[1] + d[2]), atol=1e-9)
    plane = wv.slice_plane(vol, "axial", index=2)
    assert plane.shape == (5, 6) and plane.spacing == (1.0, 2.0)
    np.testing.assert_allclose(plane.points()[0, 0], (3.0, 4.0, 11.0))


def test_orientation_follows_the_patient_not_the_storage_order():
    """The same world content stored LPS-ordered and RAS-ordered (direction diag(-1, -1, 1), as a
    NIfTI loads) slices to the same images; a marker at the patient's left-anterior-top corner shows
    on the right and at the top of the axial image, on the right and top of the coronal, on the
    left (anterior) and top of the sagittal."""
    n = (6, 7, 8)  # (z, y, x)
    lps = np.zeros(n, np.float32)
    lps[-1, 0, -1] = 1.0  # largest x (left), smallest y (anterior), largest z (head)
    a = wv.Volume(lps, origin=(0, 0, 0))
    ras = wv.Volume(lps[:, ::-1, ::-1], origin=(n[2] - 1, n[1] - 1, 0), direction=np.diag([-1.0, -1.0, 1.0]))
    for axis, pos, corner in (("axial", n[0] - 1, (0, -1)), ("coronal", 0, (0, -1)), ("sagittal", n[2] - 1, (0, 0))):
        ia = wv.slice(a, axis, position=pos, values=True)
        ib = wv.slice(ras, axis, position=pos, values=True)
        np.testing.assert_allclose(ia, ib, atol=1e-12, err_msg=axis)
        assert ia[corner] == 1.0 and ia.sum() == 1.0, (axis, np.argwhere(ia))
    # index= counts the stored layers: the RAS volume's coronal layer 0 is the patient's back.
    assert wv.slice(ras, "coronal", index=0, values=True).sum() == 0
    assert wv.slice(ras, "coronal", index=n[1] - 1, values=True).sum() == 1


def random_volume(seed):
    rng = np.random.default_rng(seed)
    data = rng.random((9, 11, 13)).astype(np.float32)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return wv.Volume(data, spacing=rng.uniform(0.5, 1.5, 3), origin=rng.uniform(-5, 5, 3),
                     direction=q * np.sign(np.linalg.det(q))), rng


@pytest.mark.parametrize("seed", range(3))
def test_oblique_slice_matches_map_coordinates(seed):
    vol, rng = random_volume(seed)
    axis = (tuple(vol.center + rng.uniform(-1, 1, 3)), tuple(rng.normal(size=3)))
    got = wv.slice(vol, axis, values=True, spacing=0.4)
    pts = wv.slice_plane(vol, axis, spacing=0.4).points()
    idx = (pts.reshape(-1, 3) - vol.origin) @ vol.world_to_index[:3, :3].T  # (x, y, z) index
    ref = map_coordinates(vol.data.astype(np.float64), idx[:, ::-1].T, order=1, mode="nearest").reshape(got.shape)
    inside = ~np.isnan(got)
    assert inside.sum() > 50 and (~inside).sum() > 0
    np.testing.assert_allclose(got[inside], ref[inside], atol=1e-9)
    dims = np.asarray(vol.dims) - 1
    out = np.any((idx < -1e-6) | (idx > dims + 1e-6), axis=1).reshape(got.shape)
    np.testing.assert_array_equal(~inside, out)


def test_linear_field_is_reproduced_exactly():
    vol, rng = random_volume(7)
    pts_all = np.stack(np.meshgrid(*[np.arange(n) for n in vol.dims], indexing="ij"), -1).reshape(-1, 3)
    world = pts_all @ vol.index_to_world[:3, :3].T + vol.origin
    g, b = rng.normal(size=3), 2.0
    data = np.empty(vol.shape)
    data[pts_all[:, 2], pts_all[:, 1], pts_all[:, 0]] = world @ g + b
    lin = wv.Volume(data.astype(np.float32), spacing=vol.spacing, origin=vol.origin, direction=vol.direction)
    for axis in ("axial", "coronal", "sagittal", (tuple(vol.center), (1.0, 2.0, 0.5))):
        got = wv.slice(lin, axis, values=True, spacing=0.5)
        expected = wv.slice_plane(lin, axis, spacing=0.5).points() @ g + b
        inside = ~np.isnan(got)
        assert inside.sum() > 20
        np.testing.assert_allclose(got[inside], expected[inside], atol=2e-5 * np.abs(expected).max())


def test_window_and_transfer_function():
    d, vol = grid()
    v = wv.slice(vol, "axial", index=1, values=True)
    gray = wv.slice(vol, "axial", index=1, window=(40, 50))
    assert gray.dtype == np.float32 and gray.shape == v.shape + (4,)
    np.testing.assert_allclose(gray[..., 0], np.clip((v - 40) / 10, 0, 1), atol=1e-6)
    np.testing.assert_array_equal(gray[..., 3], 1.0)
    full = wv.slice(vol, "axial", index=1)  # the value range by default
    np.testing.assert_allclose(full[..., 1], v / d.max(), atol=1e-6)
    tf = wv.TransferFunction([(0, (1, 0, 0)), (119, (0, 0, 1))], [(0, 0.0), (119, 0.5)])
    col = wv.slice(vol, "axial", index=1, tf=tf)
    np.testing.assert_allclose(col[..., :3], tf.evaluate(v)[..., :3], atol=1e-6)
    np.testing.assert_array_equal(col[..., 3], 1.0)
    pre = wv.slice(vol, "axial", index=1, tf=tf, opacity=True)
    a = tf.evaluate(v)[..., 3]
    np.testing.assert_allclose(pre[..., 3], a, atol=1e-6)
    np.testing.assert_allclose(pre[..., 2], tf.evaluate(v)[..., 2] * a, atol=1e-6)
    # Outside the volume: transparent.
    obl = wv.slice(vol, (tuple(vol.center), (1, 1, 1)), window=(0, 119))
    assert obl[..., 3].min() == 0.0 and obl[..., 3].max() == 1.0
    assert np.all(obl[obl[..., 3] == 0][:, :3] == 0)


def test_slice_errors_name_the_fix():
    _, vol = grid()
    with pytest.raises(ValueError, match="unknown slice axis 'transverse'"):
        wv.slice(vol, "transverse")
    with pytest.raises(ValueError, match=r"index must be an integer in 0\.\.3"):
        wv.slice(vol, "axial", index=4)
    with pytest.raises(ValueError, match="not both"):
        wv.slice(vol, "axial", index=1, position=3.0)
    with pytest.raises(ValueError, match="tf= or window="):
        wv.slice(vol, tf="gray-ramp", window=(0, 1))
    with pytest.raises(ValueError, match="oblique slice is placed by its"):
        wv.slice(vol, ((0, 0, 0), (0, 0, 1)), index=1)
    with pytest.raises(ValueError, match="non-zero"):
        wv.slice(vol, ((0, 0, 0), (0, 0, 0)))
    with pytest.raises(ValueError, match="lo <= hi"):
        wv.slice(vol, window=(2, 1))
    with pytest.raises(ValueError, match="larger spacing"):
        wv.slice(vol, spacing=1e-4)
