"""Silent or misleading behaviour from the last round (issue #16, section 4).

Input that would draw a wrong volume is refused, naming the file and the field; every message
names the argument, the value and the range that is valid.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from alloc_count import forbid_allocation
from test_io import write_slice

import warpvol as wv
from warpvol.cli import main
from warpvol.limits import FLOAT32_MAX

F32 = 3.4028235e38  # float32's largest value as NumPy prints it (a little above FLOAT32_MAX)


def small_volume(**kw):
    return wv.Volume(np.random.default_rng(0).random((5, 6, 7)).astype(np.float32), **kw)


def write_mha(path, spacing):
    data = np.arange(60, dtype=np.int16).reshape(3, 4, 5)
    header = (f"ObjectType = Image\nNDims = 3\nDimSize = 5 4 3\nElementType = MET_SHORT\nElementSpacing = {spacing}\n"
              "ElementByteOrderMSB = False\nElementDataFile = LOCAL\n")
    path.write_bytes(header.encode() + data.tobytes())
    return path


# -- loaders and volumes ------------------------------------------------------------------
def test_metaimage_negative_or_zero_spacing_is_refused(tmp_path):
    """VTK's reader drops the sign (spacing -1 loaded as 1, the axis not flipped); ITK refuses."""
    for spacing, why in (("-1 0.957 1.5", "mirror"), ("0 1 1", "> 0"), ("1 1", "3 finite numbers")):
        with pytest.raises(ValueError, match=rf"n\.mha: ElementSpacing = '{spacing}' .*{re.escape(why)}"):
            wv.load(write_mha(tmp_path / "n.mha", spacing))
    vol = wv.load(write_mha(tmp_path / "ok.mha", "2 0.957 1.5"))
    np.testing.assert_allclose(vol.spacing, (2, 0.957, 1.5))


def test_dicom_rescale_slope_zero_is_refused(tmp_path):
    for k in range(3):
        write_slice(tmp_path / f"{k}.dcm", np.full((2, 3), 5 + k, np.int16), (0, 0, k),
                    slope=0 if k == 1 else 1, intercept=-1024)
    with pytest.raises(ValueError, match=r"1\.dcm: RescaleSlope \(0028,1053\) is 0, .*constant slice"):
        wv.load(tmp_path)


def test_masked_arrays_are_refused_unless_nothing_is_masked():
    data = np.ma.masked_greater(np.arange(24, dtype=np.float32).reshape(2, 3, 4), 20)
    with pytest.raises(ValueError, match=r"masked array with 3 masked voxel\(s\).*filled"):
        wv.Volume(data)
    vol = wv.Volume(np.ma.masked_greater(data.data, 100))  # no voxel masked: the values are the data
    assert vol.value_range == (0.0, 23.0) and not isinstance(vol.data, np.ma.MaskedArray)
    assert wv.Volume(data.filled(0)).value_range == (0.0, 20.0)


def test_geometry_beyond_float32_world_coordinates_is_refused():
    """spacing 1e300 was accepted and the orbit camera came out NaN."""
    with pytest.raises(ValueError, match=r"spacing \(1e\+300, 1, 1\) mm .* within ±1e\+37 mm"):
        small_volume(spacing=(1e300, 1, 1))
    with pytest.raises(ValueError, match=r"origin \(0, 0, -5e\+37\) mm .* within ±1e\+37 mm"):
        small_volume(origin=(0, 0, -5e37))
    with pytest.raises(ValueError, match=r"spacing \(1e-300, 1, 1\) mm is too small: 1 / spacing overflows float32"):
        small_volume(spacing=(1e-300, 1, 1))
    far = small_volume(spacing=(1e30, 1e30, 1e30))  # large but inside: its orbit camera is finite
    assert np.all(np.isfinite(wv.Camera.orbit(far).position))


# -- misleading messages ------------------------------------------------------------------
@pytest.mark.parametrize("zoom", [0.1, 1e-300])
def test_zoom_out_of_range_names_zoom(zoom):
    with pytest.raises(ValueError, match=rf"zoom must be > 0.1667 with a 30° view angle .*got {zoom!r}"):
        wv.Camera.orbit(small_volume(), zoom=zoom)
    wv.Camera.orbit(small_volume(), zoom=0.17)


@pytest.mark.parametrize("name", ["azimuth", "elevation"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_angles_name_the_angle(name, value):
    with pytest.raises(ValueError, match=rf"{name} must be a finite number of degrees, got {value!r}"):
        wv.Camera.orbit(small_volume(), **{name: value})


def test_a_far_position_is_blamed_not_view_up():
    with pytest.raises(ValueError, match=r"Camera position must lie within ±3\.4028235e\+38 mm .*-1e\+300"):
        wv.Camera(position=(0, -1e300, 0), view_up=(0, 0, 1))
    with pytest.raises(ValueError, match=r"Camera focal_point must lie within"):
        wv.Camera(position=(0, 0, 1), focal_point=(1e39, 0, 0))
    cam = wv.Camera(position=(0, -3e38, 0), focal_point=(0, 3e38, 0), view_up=(0, 0, 1e300))  # hypot: no overflow
    np.testing.assert_allclose(cam.basis()[0], (0, 1, 0))
    np.testing.assert_allclose(cam.basis()[2], (0, 0, 1))


def test_transfer_function_at_float32s_printed_limit_renders():
    """Control points at ±3.4028235e38 (NumPy's print of float32's largest value) were refused
    with "does not fit ±3.40282e+38"; they are float32's largest value once rounded."""
    top = float(np.float32(F32))
    assert top == FLOAT32_MAX < F32
    vol = wv.Volume(np.resize(np.array([-top, 0, top], np.float32), (4, 4, 4)).astype(np.float32))

    def tf(lo, hi):
        return wv.TransferFunction([(lo, (1, 0, 0)), (hi, (0, 0, 1))], [(lo, 0.2), (hi, 0.9)])

    kw = dict(width=6, height=6, device="cpu", interpolation="exact")
    printed = wv.render(vol, tf(-F32, F32), **kw)
    exact = wv.render(vol, tf(-FLOAT32_MAX, FLOAT32_MAX), **kw)
    assert printed[..., 3].max() > 0.5
    np.testing.assert_array_equal(printed, exact)
    with pytest.raises(ValueError, match=r"span \[0\.0, 3\.5e\+38\], beyond float32's range of ±3\.4028235e\+38"):
        wv.Renderer(vol, tf(0.0, 3.5e38), device="cpu")
    with pytest.raises(ValueError, match=r"isovalue must be a finite number in \[-3\.4028235e\+38, 3\.4028235e\+38\]"):
        wv.RenderSettings(blending="isosurface", isovalue=3.5e38)
    assert wv.RenderSettings(blending="isosurface", isovalue=F32).isovalue == (FLOAT32_MAX,)


def test_clim_of_one_value_names_clim():
    for clim in [(0,), (0, 1, 2), 5, (1, 0), (0, math.nan)]:
        with pytest.raises(ValueError, match=re.escape(f"clim must be (min, max): two finite numbers with min <= max, "
                                                       f"got {clim!r}")):
            wv.render(small_volume(), clim=clim, width=4, height=4, device="cpu")


@pytest.mark.parametrize("iso", [True, False, [0.5, True], np.bool_(True), "0.5"])
def test_isovalue_true_is_not_taken_as_one(iso):
    with pytest.raises(ValueError, match=r"isovalue must be 1 to 4 finite numbers in data units \(not True/False\)"):
        wv.RenderSettings(blending="isosurface", isovalue=iso)
    assert wv.RenderSettings(blending="isosurface", isovalue=np.float32(0.5)).isovalue == (0.5,)


def test_render_cli_checks_background_and_camera_before_loading(tmp_path, capsys, monkeypatch):
    """--background blorp used to fail only after loading and rendering."""
    loaded = []
    monkeypatch.setattr("warpvol.cli.load_from_args", lambda *a, **k: loaded.append(a) or pytest.fail("loaded"))
    for args, fragments in ((["--background", "blorp"], ["background", "'blorp'", "colour name"]),
                            (["--zoom", "0.1"], ["zoom must be > 0.1667", "0.1"]),
                            (["--azimuth", "nan"], ["azimuth must be a finite number of degrees", "nan"]),
                            (["--isovalue", "1e39", "--blending", "isosurface"], ["isovalue", "1e+39"])):
        assert main(["render", "-o", str(tmp_path / "x.png"), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("warpvol: error: "), err
        assert all(f in err for f in fragments), (fragments, err)
    assert loaded == [] and list(tmp_path.iterdir()) == []


# -- issue 29 item 11 ---------------------------------------------------------------------
def test_render_batch_over_2_31_pixels_is_refused_before_allocating(monkeypatch):
    """9 uint8 frames of 16384²: each frame's strides fit int32, but the batch is 2.4e9 pixels
    (at least 9.7 GB of output), over the 2**31 - 1 one frame is held to; refused, not launched."""
    vol = small_volume()
    r = wv.Renderer(vol, wv.TransferFunction.preset("gray-ramp"), device="cpu")
    cam = wv.Camera.orbit(vol)
    forbid_allocation(monkeypatch)
    with pytest.raises(ValueError, match=r"render_batch of 9 16384x16384 frames is 2415919104 pixels, over the "
                                         r"2\*\*31 - 1 .*at most 7 cameras a batch, or use render_many"):
        r.render_batch([cam] * 9, width=16384, height=16384, pixel="uint8")
