"""The ``attenuation`` blend mode (warpvol/modes/attenuation.py) against the closed form of its
line integral on an analytic box. Its agreement with the float64 reference, lossless skipping
and the rest come from the registry-driven tests (test_render, test_skip_render, test_modes)."""

import numpy as np
import pytest

import warpvol as wv

NX, NY, NZ = 12, 10, 7
SPACING = (1.0, 1.0, 1.5)  # z is the ray axis: 1.5 mm voxels, 0.375 mm steps (both exact in binary)
BOX = (slice(2, 5), slice(3, 8), slice(4, 9))  # (z, y, x): voxels z 2..4, y 3..7, x 4..8
ALPHA, UNIT = 0.8, 2.0  # opacity at value 1, per 2 mm: mu = 0.4 / mm inside the box


def box_scene():
    data = np.zeros((NZ, NY, NX), np.float32)
    data[BOX] = 1.0
    vol = wv.Volume(data, spacing=SPACING)
    # Opacity linear in the value (0 at 0, ALPHA at 1), so mu(v(p)) is trilinear like v.
    tf = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (1, ALPHA)], opacity_unit_distance=UNIT)
    return vol, tf


def down_z(vol):
    """Parallel rays down -z, one per voxel column (x, y on the voxel centres), and a sample
    lattice on every quarter voxel: the eye sits 40 voxels above the top slice."""
    x0, x1, y0, y1, _, z1 = vol.bounds
    c = ((x0 + x1) / 2, (y0 + y1) / 2)
    eye = (c[0], c[1], z1 + 40 * SPACING[2])
    cam = wv.Camera(position=eye, focal_point=(c[0], c[1], z1), view_up=(0, 1, 0), parallel_projection=True,
                    parallel_scale=NY / 2 * SPACING[1])
    return cam, dict(width=NX, height=NY, step=SPACING[2] / 4)


def closed_form():
    """The line integral I per pixel. Along a column through the box, v(z) is 1 from the box's
    first voxel centre to its last and falls linearly to 0 one voxel beyond each end, so the
    integral of mu = ALPHA v / UNIT is ALPHA / UNIT * (voxels in the box) * dz (the flat part is
    one voxel shorter than the box, the two ramps add half a voxel each). A lattice that holds every kink sums a piecewise
    linear function that is 0 at both ends exactly (trapezoid rule): the render's integral is this
    one, not an approximation of it."""
    integral = np.zeros((NY, NX))
    depth = BOX[0].stop - BOX[0].start
    integral[BOX[1], BOX[2]] = ALPHA / UNIT * depth * SPACING[2]
    return integral[::-1, :]  # row 0 is the top of the image: +y


@pytest.mark.parametrize("interpolation", wv.INTERPOLATIONS)
def test_attenuation_is_the_exact_line_integral_of_a_box(device, interpolation):
    vol, tf = box_scene()
    cam, kw = down_z(vol)
    img = wv.render(vol, tf, cam, device=device, blending="attenuation", interpolation=interpolation, **kw)
    integral = closed_form()
    assert integral.max() == pytest.approx(0.4 * 3 * 1.5)  # 1.8: 83 % of the beam absorbed
    expected = -np.expm1(-integral)
    # float32 throughout: positions on the lattice and the table's linear ramp are exact; the sum
    # of the 15 nonzero samples and the exponential round at ~1e-7.
    np.testing.assert_allclose(img[..., 0], expected, rtol=0, atol=2e-6)
    assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 0], img[..., 2])
    assert np.all(img[..., 3] == 1.0), "every ray crosses the volume: opaque grey"
    # DRR: the line integral itself comes back from the frame.
    recovered = -np.log1p(-img[..., 0].astype(np.float64))
    np.testing.assert_allclose(recovered, integral, rtol=2e-5, atol=2e-6)


def test_attenuation_scales_with_the_unit_distance_and_misses_are_transparent(device):
    vol, tf = box_scene()
    cam, kw = down_z(vol)
    thin = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (1, ALPHA)],
                               opacity_unit_distance=2 * UNIT)
    a = wv.render(vol, tf, cam, device=device, blending="attenuation", **kw)
    b = wv.render(vol, thin, cam, device=device, blending="attenuation", **kw)
    # Twice the unit distance halves mu: the transmitted intensities are square roots of each other.
    np.testing.assert_allclose(1.0 - b[..., 0], np.sqrt(1.0 - a[..., 0].astype(np.float64)), atol=2e-6)
    away = wv.Camera(position=(0, 0, -500), focal_point=(0, 0, -1000), view_up=(0, 1, 0))
    assert np.all(wv.render(vol, tf, away, device=device, blending="attenuation", width=4, height=4) == 0)


def test_attenuation_has_no_pyvista_counterpart():
    from warpvol.pyvista_compare import pyvista_blendings

    assert "attenuation" in wv.BLENDINGS and "attenuation" not in pyvista_blendings()


def test_the_worked_example_in_the_docs_is_the_mode_file():
    """docs/architecture.md shows attenuation.py as the worked example of a mode: every code line
    it shows is in the file, in order (the docs may leave out the docstring and comments)."""
    import re
    from pathlib import Path

    import warpvol.modes.attenuation as mode_file

    doc = (Path(__file__).resolve().parents[1] / "docs" / "architecture.md").read_text()
    example = re.search(r"### Worked example.*?```python\n(.*?)```", doc, re.S).group(1)
    source = [line.split("#")[0].rstrip() for line in Path(mode_file.__file__).read_text().splitlines()]
    at = 0
    for line in (ln.split("#")[0].rstrip() for ln in example.splitlines()):
        if line.strip():
            assert line in source[at:], f"docs line not in attenuation.py (in order): {line!r}"
            at = source.index(line, at) + 1
