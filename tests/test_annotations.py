"""The orientation marker, scale bar and colour bar, held to what the renderer draws.

Each is checked against a render, not against its own formula: a blob placed along a patient axis
must appear where the triad's arm points, and a box of known width must cover as many pixels as the
scale bar says that many mm take.
"""

import math

import numpy as np
import pytest

import warpvol as wv
from warpvol.scene.annotations import axes_triad, color_bar, mm_per_pixel, scale_bar

N = 33
# Opaque at once where the (trilinear) value passes 0.5: a voxel is 1 mm, the unit distance 0.02 mm.
TF = wv.TransferFunction([(0.0, (1, 1, 1)), (1.0, (1, 1, 1))], [(0.0, 0.0), (0.45, 0.0), (0.55, 1.0), (1.0, 1.0)],
                         opacity_unit_distance=0.02)


def _volume(mask):
    return wv.Volume(mask.astype(np.float32), spacing=(1.0, 1.0, 1.0), origin=(-(N - 1) / 2,) * 3)


def _coverage(img):
    return img[..., 3] > 0.5


@pytest.mark.parametrize("azimuth,elevation", [(0, 0), (90, 0), (30, 40), (200, -60)])
@pytest.mark.parametrize("label,axis", [("L", 0), ("P", 1), ("S", 2)])
def test_triad_arm_points_where_the_axis_is_drawn(label, axis, azimuth, elevation):
    z, y, x = np.mgrid[:N, :N, :N] - (N - 1) / 2
    pos = np.stack([x, y, z])  # world (x, y, z) of each voxel, origin at the centre
    blob = np.sum((pos - 10.0 * np.eye(3)[axis][:, None, None, None]) ** 2, axis=0) <= 9
    vol = _volume(blob)
    cam = wv.Camera.orbit(vol, azimuth=azimuth, elevation=elevation)
    arm = next(a for a in axes_triad(cam) if a.label == label)
    screen = math.hypot(arm.dx, arm.dy)
    img = wv.render(vol, TF, cam, width=64, height=64, device="cpu")
    rows, cols = np.nonzero(_coverage(img))
    if screen < 0.2:  # seen nearly end-on: the blob sits on (or hides behind) the centre
        if rows.size:
            assert np.hypot(cols.mean() - 31.5, rows.mean() - 31.5) < 6
        return
    assert rows.size, "the blob is not in the picture"
    seen = np.array([cols.mean() - 31.5, rows.mean() - 31.5])
    cos = seen @ np.array([arm.dx, arm.dy]) / (np.linalg.norm(seen) * screen)
    assert cos > 0.97, (label, seen, arm)


@pytest.mark.parametrize("parallel", [False, True])
@pytest.mark.parametrize("zoom", [1.0, 2.5])
def test_scale_bar_matches_a_box_of_known_width(parallel, zoom):
    z, y, x = np.mgrid[:N, :N, :N] - (N - 1) / 2
    width_mm = 20.0  # x from -10 to +10, thin in y so it lies in the focal plane
    slab = (np.abs(x) <= width_mm / 2) & (np.abs(y) <= 1) & (np.abs(z) <= 4)
    vol = _volume(slab)
    cam = wv.Camera.orbit(vol, zoom=zoom, parallel_projection=parallel)
    img = wv.render(vol, TF, cam, width=96, height=96, device="cpu")
    cols = np.nonzero(_coverage(img).any(axis=0))[0]
    # trilinear: the value passes 0.5 half a voxel past the box's outermost voxel centres
    expected = (width_mm + 1.0) / mm_per_pixel(cam, 96)
    assert abs((cols[-1] - cols[0] + 1) - expected) <= 2.0
    bar = scale_bar(cam, 96, 96)
    assert bar.mm in {m * 10.0**k for m in (1, 2, 5) for k in range(-3, 5)}
    assert bar.pixels <= 0.2 * 96 + 1e-9 and bar.pixels > 0.2 * 96 / 2.5 - 1e-9
    assert bar.pixels == pytest.approx(bar.mm / mm_per_pixel(cam, 96))


def test_scale_bar_labels_and_bad_input():
    cam = wv.Camera(position=(0, -100, 0), focal_point=(0, 0, 0), view_up=(0, 0, 1))
    assert scale_bar(cam, 512, 512).label == "1 cm"
    assert scale_bar(cam, 512, 512, fraction=0.01).label == "0.5 mm"
    with pytest.raises(ValueError, match="fraction"):
        scale_bar(cam, 512, 512, fraction=0)
    with pytest.raises(ValueError, match="height"):
        mm_per_pixel(cam, 0)


def test_color_bar_follows_the_transfer_function():
    tf = wv.TransferFunction([(0.0, (1, 0, 0)), (100.0, (0, 0, 1))], [(0.0, 0.0), (100.0, 1.0)])
    bar = color_bar(tf, stops=3)
    assert bar["domain"] == [0.0, 100.0]
    assert bar["color"] == ("linear-gradient(to right, rgba(255,0,0,1.000) 0.0%, "
                            "rgba(128,0,128,1.000) 50.0%, rgba(0,0,255,1.000) 100.0%)")
    assert "rgba(255,255,255,0.500) 50.0%" in bar["opacity"]
    with pytest.raises(ValueError, match="stops"):
        color_bar(tf, stops=1)
