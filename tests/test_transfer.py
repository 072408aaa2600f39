"""Transfer functions: presets, PyVista-style construction, the lookup table and its domain.

Expectations come from the inputs (the presets' control points, PyVista's own opacity tables,
Matplotlib's colormaps, hand-worked values), never from the output of the code under test.
"""

import re

import matplotlib
import numpy as np
import pytest
import pyvista as pv

import warpvol as wv
from warpvol import transfer
from warpvol.reference import evaluate
from warpvol.renderer import default_transfer_function
from warpvol.transfer import PYVISTA_OPACITY_STRINGS

#: float32 rounding of a value in [0, 1] (the table holds float32).
F32 = 2.0**-24

#: Kinks between table entries on purpose (0.3337 * 4095 = 1366.50, mid-cell).
OFF_GRID = wv.TransferFunction([(0, (1, 0, 0)), (0.3337, (0, 1, 0)), (1, (0, 0, 1))],
                               [(0, 0.0), (0.2113, 0.0), (0.4519, 0.9), (1, 0.3)])


def _spec_points(name, value_range):
    """The preset's control points from its specification, scaled for the relative presets."""
    spec = transfer._PRESETS[name]
    lo, hi = value_range

    def scale(v):
        return lo + v * (hi - lo) if spec.get("relative") else v

    cv = np.array([scale(v) for v, _ in spec["color"]], dtype=np.float64)
    cols = np.array([c for _, c in spec["color"]], dtype=np.float64)
    ov = np.array([scale(v) for v, _ in spec["opacity"]], dtype=np.float64)
    ops = np.array([a for _, a in spec["opacity"]], dtype=np.float64)
    return cv, cols, ov, ops


# -- presets -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", wv.PRESETS)
def test_preset_holds_its_own_control_points(name):
    value_range = (-200.0, 1800.0)
    tf = wv.TransferFunction.preset(name, value_range=value_range)
    cv, cols, ov, ops = _spec_points(name, value_range)
    assert tf.name == name
    np.testing.assert_array_equal(tf.color_values, cv)
    np.testing.assert_array_equal(tf.colors, cols)
    np.testing.assert_array_equal(tf.opacity_values, ov)
    np.testing.assert_array_equal(tf.opacities, ops)
    # Exact evaluation: the payloads at the points, the mean of neighbours half-way (linear
    # pieces), the end values beyond them (clamping, as VTK).
    for values, payload, ch in ((cv, cols, slice(0, 3)), (ov, ops, 3)):
        for ev in (tf.evaluate, lambda v: evaluate(tf, v)):
            np.testing.assert_allclose(ev(values)[:, ch], payload, rtol=0, atol=1e-15)
            mid = 0.5 * (values[1:] + values[:-1])
            np.testing.assert_allclose(ev(mid)[:, ch], 0.5 * (payload[1:] + payload[:-1]), rtol=0, atol=1e-15)
            span = values[-1] - values[0]
            np.testing.assert_array_equal(ev([values[0] - span, values[-1] + span])[:, ch], payload[[0, -1]])
    assert tf.domain == (min(cv[0], ov[0]), max(cv[-1], ov[-1]))


@pytest.mark.parametrize("name", [n for n in wv.PRESETS if not transfer._PRESETS[n].get("relative")])
def test_ct_presets_are_in_hu_on_one_hu_entries(name):
    """CT presets ignore value_range, span -1024..3071 HU, and the table holds one entry per HU."""
    tf = wv.TransferFunction.preset(name, value_range=(0.0, 1.0))
    np.testing.assert_array_equal(tf.opacity_values, _spec_points(name, (0, 1))[2])
    assert tf.domain == (-1024.0, 3071.0)
    lo, hi = tf.domain
    assert (hi - lo) / (wv.LUT_SIZE - 1) == 1.0
    points = np.concatenate([tf.color_values, tf.opacity_values])
    assert np.all(points == np.round(points)), "every control point on a table entry"


def test_relative_presets_default_and_degenerate_ranges():
    for name in [n for n in wv.PRESETS if transfer._PRESETS[n].get("relative")]:
        unit = wv.TransferFunction.preset(name)  # value range (0, 1)
        np.testing.assert_array_equal(unit.opacity_values, _spec_points(name, (0.0, 1.0))[2])
        flat = wv.TransferFunction.preset(name, value_range=(5.0, 5.0))  # widened to (5, 6)
        np.testing.assert_array_equal(flat.opacity_values, _spec_points(name, (5.0, 6.0))[2])
    assert wv.TransferFunction.preset("gray-ramp", opacity_unit_distance=2.5).opacity_unit_distance == 2.5
    with pytest.raises(ValueError, match="unknown preset 'bone'; valid presets are " + ", ".join(wv.PRESETS)):
        wv.TransferFunction.preset("bone")


def test_default_for_picks_by_modality():
    data = np.linspace(-50.0, 950.0, 64, dtype=np.float32).reshape(4, 4, 4)
    for modality, preset, value_range in (("CT", "ct-bone", None), ("ct", "ct-bone", None),
                                          ("MR", "mr-default", (-50.0, 950.0)), (None, "mr-default", (-50.0, 950.0))):
        vol = wv.Volume(data, modality=modality)
        tf = wv.TransferFunction.default_for(vol, opacity_unit_distance=3.0)
        want = wv.TransferFunction.preset(preset, value_range=value_range)
        assert tf.name == preset and tf.opacity_unit_distance == 3.0, modality
        np.testing.assert_array_equal(tf.opacity_values, want.opacity_values)
        np.testing.assert_array_equal(tf.colors, want.colors)
        alias = default_transfer_function(vol)
        np.testing.assert_array_equal(alias.color_values, tf.color_values)


# -- from_pyvista --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PYVISTA_OPACITY_STRINGS)
def test_from_pyvista_opacity_strings_match_pyvista(name):
    n = 64
    tf = wv.TransferFunction.from_pyvista("gray", clim=(-100.0, 300.0), opacity=name, n_colors=n)
    want = np.asarray(pv.opacity_transfer_function(name, n), dtype=np.float64) / 255.0
    np.testing.assert_allclose(tf.opacities, want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tf.opacity_values, np.linspace(-100.0, 300.0, n), rtol=0, atol=1e-12)
    if name.endswith("_r") and name[:-2] in PYVISTA_OPACITY_STRINGS:
        base = wv.TransferFunction.from_pyvista("gray", clim=(-100.0, 300.0), opacity=name[:-2], n_colors=n)
        np.testing.assert_allclose(tf.opacities, base.opacities[::-1], atol=1.5 / 255)


def test_from_pyvista_linear_is_a_ramp():
    """Independent of PyVista's table: "linear" is 0..1 over clim, to 8-bit rounding."""
    tf = wv.TransferFunction.from_pyvista(None, clim=(0.0, 10.0), opacity="linear", n_colors=11)
    np.testing.assert_allclose(tf.opacities, np.linspace(0.0, 1.0, 11), atol=1.0 / 255)
    assert tf.opacities[0] == 0.0 and tf.opacities[-1] == 1.0


def test_from_pyvista_scalar_and_list_opacity():
    n = 5
    scalar = wv.TransferFunction.from_pyvista("gray", clim=(0, 4), opacity=0.25, n_colors=n)
    np.testing.assert_array_equal(scalar.opacities, np.full(n, 0.25))
    # Three values spread evenly over clim, linear in between: 0, 1/2, 1, 1/2, 0 at n = 5.
    tent = wv.TransferFunction.from_pyvista("gray", clim=(0, 4), opacity=[0.0, 1.0, 0.0], n_colors=n)
    np.testing.assert_allclose(tent.opacities, [0.0, 0.5, 1.0, 0.5, 0.0], atol=1e-15)
    arr = np.random.default_rng(0).random(n)
    same = wv.TransferFunction.from_pyvista("gray", clim=(0, 4), opacity=arr, n_colors=n)
    np.testing.assert_allclose(same.opacities, arr, atol=1e-15)
    np.testing.assert_array_equal(same.opacity_values, [0.0, 1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize("cmap", ["viridis", "magma", "coolwarm", "gray", None])
def test_from_pyvista_cmap_names_match_matplotlib(cmap):
    n = 32
    tf = wv.TransferFunction.from_pyvista(cmap, clim=(10.0, 20.0), n_colors=n)
    want = matplotlib.colormaps[cmap or "viridis"](np.linspace(0.0, 1.0, n))[:, :3]
    np.testing.assert_allclose(tf.colors, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tf.color_values, np.linspace(10.0, 20.0, n), atol=1e-12)
    if cmap is not None:
        assert tf.name == f"pyvista:{cmap}"


def test_from_pyvista_colormap_objects_and_colour_lists():
    obj = matplotlib.colormaps["plasma"]
    tf = wv.TransferFunction.from_pyvista(obj, clim=(0, 1), n_colors=7)
    np.testing.assert_allclose(tf.colors, obj(np.linspace(0, 1, 7))[:, :3], atol=1e-12)
    # A colour list becomes Matplotlib's LinearSegmentedColormap.from_list, a table of 256 entries
    # (at k / 255 along the ramp, looked up by the entry below): off the linear ramp by at most one
    # entry spacing times the ramp's slope, (len(colours) - 1) / 255 for unit colour steps.
    two = wv.TransferFunction.from_pyvista(["red", "blue"], clim=(0, 1), n_colors=3)
    np.testing.assert_allclose(two.colors, [(1, 0, 0), (0.5, 0, 0.5), (0, 0, 1)], atol=1 / 255)
    grey = wv.TransferFunction.from_pyvista(["black", "white", "black"], clim=(0, 1), n_colors=5)
    np.testing.assert_allclose(grey.colors, np.repeat([[0.0], [0.5], [1.0], [0.5], [0.0]], 3, axis=1), atol=2 / 255)
    assert np.all(grey.colors[:, 0] == grey.colors[:, 1]) and np.all(grey.colors[:, 1] == grey.colors[:, 2])
    one = wv.TransferFunction.from_pyvista([(0.2, 0.4, 0.6)], clim=(0, 1), n_colors=4)
    np.testing.assert_allclose(one.colors, np.tile([0.2, 0.4, 0.6], (4, 1)), atol=1e-6)


def test_from_pyvista_clim_and_value_range():
    both = wv.TransferFunction.from_pyvista("gray", clim=(2.0, 6.0), value_range=(-100.0, 100.0), n_colors=3)
    np.testing.assert_array_equal(both.color_values, [2.0, 4.0, 6.0])  # clim wins
    rng = wv.TransferFunction.from_pyvista("gray", value_range=(-100.0, 100.0), n_colors=3)
    np.testing.assert_array_equal(rng.opacity_values, [-100.0, 0.0, 100.0])
    flat = wv.TransferFunction.from_pyvista("gray", clim=(5.0, 5.0), n_colors=3)
    np.testing.assert_array_equal(flat.color_values, [5.0, 5.5, 6.0])  # a zero-width clim widened by 1
    assert wv.TransferFunction.from_pyvista("gray", clim=(0, 1), opacity_unit_distance=4.0).opacity_unit_distance == 4


def test_from_pyvista_bad_input():
    with pytest.raises(ValueError, match="from_pyvista needs clim or value_range"):
        wv.TransferFunction.from_pyvista("gray")
    for clim in ((3.0, 1.0), (0.0, float("nan")), (float("-inf"), 1.0)):
        with pytest.raises(ValueError, match=r"clim must be \(min, max\): two finite numbers with min <= max"):
            wv.TransferFunction.from_pyvista("gray", clim=clim)
    with pytest.raises(ValueError, match="n_colors must be >= 2, got 1"):
        wv.TransferFunction.from_pyvista("gray", clim=(0, 1), n_colors=1)
    valid = re.escape(", ".join(PYVISTA_OPACITY_STRINGS))
    with pytest.raises(ValueError, match=f"unknown opacity 'sigmoid_11'; valid strings are {valid}"):
        wv.TransferFunction.from_pyvista("gray", clim=(0, 1), opacity="sigmoid_11")
    with pytest.raises(ValueError, match=r"opacity values must lie in \[0, 1\], got -0.5…1.0"):
        wv.TransferFunction.from_pyvista("gray", clim=(0, 1), opacity=[-0.5, 1.0])
    with pytest.raises(ValueError, match="opacity must be a string, a scalar or a 1-D list"):
        wv.TransferFunction.from_pyvista("gray", clim=(0, 1), opacity=[[0.1, 0.2]])
    with pytest.raises(ValueError, match="opacity must be a string, a scalar or a 1-D list"):
        wv.TransferFunction.from_pyvista("gray", clim=(0, 1), opacity=[])


# -- the lookup table and its domain ---------------------------------------------------------
@pytest.mark.parametrize("size", [2, 7, wv.LUT_SIZE])
def test_lut_entries_are_the_exact_function_at_their_values(size):
    tf = OFF_GRID
    lo, hi = tf.domain
    lut = tf.lut(size)
    assert lut.shape == (size, 4) and lut.dtype == np.float32
    at = lo + np.arange(size) * (hi - lo) / (size - 1)  # entry i sits at lo + i (hi - lo) / (size - 1)
    exact = np.stack([np.interp(at, tf.color_values, tf.colors[:, c]) for c in range(3)]
                     + [np.interp(at, tf.opacity_values, tf.opacities)], axis=-1)
    np.testing.assert_allclose(lut, exact, rtol=0, atol=F32)
    np.testing.assert_allclose(lut, evaluate(tf, at), rtol=0, atol=F32)
    assert tf.lut().shape == (wv.LUT_SIZE, 4) == (4096, 4)


def test_lut_interpolation_errs_by_the_table_bound():
    """Linear interpolation between entries differs from the control points only in cells that
    hold a kink: a tent of height |slope change| (c - a)(b - c) / h <= |slope change| h / 4 for a
    cell [a, b] of width h holding the kink c. The mid-cell colour kink of OFF_GRID attains it."""
    tf = OFF_GRID
    lo, hi = tf.domain
    entries = np.linspace(lo, hi, wv.LUT_SIZE)
    h = (hi - lo) / (wv.LUT_SIZE - 1)
    lut = tf.lut()
    v = np.linspace(lo - 0.1, hi + 0.1, 200001)
    for c, (xs, ys) in enumerate([(tf.color_values, tf.colors[:, k]) for k in range(3)]
                                 + [(tf.opacity_values, tf.opacities)]):
        table = np.interp(v, entries, lut[:, c])
        err = np.abs(table - np.interp(v, xs, ys)).max()
        kinks = np.abs(np.diff(np.diff(ys) / np.diff(xs)))
        assert err <= h / 4 * kinks.sum() + F32, (c, err)
    kink = tf.color_values[1]
    a = lo + np.floor((kink - lo) / h) * h
    frac = (kink - a) / h
    assert 0.45 < frac < 0.55, "the kink must sit mid-cell for the bound to be attained"
    green = np.interp(kink, entries, lut[:, 1])
    slope_change = abs(np.diff(np.diff(tf.colors[:, 1]) / np.diff(tf.color_values))[0])
    assert abs(green - 1.0) == pytest.approx(slope_change * h * frac * (1 - frac), rel=1e-3)


def test_domain_spans_every_control_point():
    c = [(-10.0, (0, 0, 0)), (5.0, (1, 1, 1))]
    o = [(0.0, 0.0), (20.0, 1.0)]
    assert wv.TransferFunction(c, o).domain == (-10.0, 20.0)
    assert wv.TransferFunction([(0.0, (0, 0, 0)), (30.0, (1, 1, 1))], [(-5.0, 0.0), (10.0, 1.0)]).domain == (-5.0, 30.0)
    tf = wv.TransferFunction(c, o)
    lut = tf.lut(5)
    np.testing.assert_allclose(lut[[0, -1]], evaluate(tf, [-10.0, 20.0]), atol=F32)  # ends at the domain's ends


def test_degenerate_domain_is_widened():
    tf = wv.TransferFunction([(3.0, (0.2, 0.4, 0.6))], [(3.0, 0.5)])
    assert tf.domain == (3.0, 4.0)
    np.testing.assert_allclose(tf.lut(4), np.tile([0.2, 0.4, 0.6, 0.5], (4, 1)), atol=F32)
    np.testing.assert_array_equal(evaluate(tf, [-1e9, 3.0, 1e9]), np.tile([0.2, 0.4, 0.6, 0.5], (3, 1)))


# -- bad input ---------------------------------------------------------------------------------
def test_constructor_error_messages():
    c = [(0, (1, 1, 1)), (1, (1, 1, 1))]
    o = [(0, 0.0), (1, 1.0)]
    with pytest.raises(ValueError, match=r"color needs at least one control point, got \[\]"):
        wv.TransferFunction([], o)
    with pytest.raises(ValueError, match="opacity needs at least one control point, got None"):
        wv.TransferFunction(c, None)
    with pytest.raises(ValueError, match=r"color control points must be \(value, \(r, g, b\)\) pairs"):
        wv.TransferFunction([0.0, 1.0], o)
    with pytest.raises(ValueError, match=r"opacity control points must be \(value, alpha\) pairs"):
        wv.TransferFunction(c, [("low", 0.0)])
    with pytest.raises(ValueError, match=r"opacity control points need 1 component\(s\) after the value"):
        wv.TransferFunction(c, [(0, (0.1, 0.2))])
    with pytest.raises(ValueError, match="color control points must be finite"):
        wv.TransferFunction([(float("inf"), (1, 1, 1))], o)
    with pytest.raises(ValueError, match=r"opacity control point values must be strictly increasing, got \[1.0, 0.0\]"):
        wv.TransferFunction(c, [(1, 0.0), (0, 1.0)])
    for unit in (0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=f"opacity_unit_distance must be a positive number of mm, got {unit!r}"):
            wv.TransferFunction(c, o, opacity_unit_distance=unit)
