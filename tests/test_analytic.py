"""The closed-form scenes of warpvol.analytic against themselves and against the renderer.

A constant box (the chord of each ray through it) and a linear field with a tent of opacity
(the closed-form integral of the extinction): float64 NumPy that shares no code with the kernels.
The convergence orders over many steps are tests/test_bench_error.py's (bench/bench_error.py).
"""

import math

import numpy as np
import pytest

import warpvol as wv
from warpvol import analytic as an
from warpvol.metrics import max_abs, mean_abs


def _render(case, device, size, step, interpolation="exact"):
    r = wv.Renderer(case.volume, case.tf, device=device)
    img = r.render(case.camera, width=size[0], height=size[1], interpolation=interpolation, skip="none",
                   step=step, early_termination=None)
    return wv.composite(img).astype(np.float64)


def test_opacity_depth_is_the_integral_of_kappa():
    tf = an.LayerCase().tf
    v = np.linspace(-5.0, 70.0, 300001)
    k = an.kappa(tf, v)
    numeric = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(v))])
    closed = an.opacity_depth(tf, v) - an.opacity_depth(tf, v[0])
    assert closed[-1] > 0.5  # the layer is there
    np.testing.assert_allclose(closed, numeric, rtol=0, atol=1e-8)
    # Beyond the control points the opacity is clamped: constant extinction, here 0.
    assert an.opacity_depth(tf, 80.0) == pytest.approx(an.opacity_depth(tf, 63.0), abs=1e-12)


def test_clipped_rays_match_the_chord_of_the_box():
    case = an.BoxCase(parallel=True)
    _, _, t0, t1, hit = an.clipped_rays(case.volume, case.camera, 32, 32)
    # Parallel along +y from the plane y = -100: the box y in [0, 64] is crossed from t = 100 to 164.
    assert hit.any() and not hit.all()
    np.testing.assert_array_equal(t0[hit], 100.0)
    np.testing.assert_array_equal(t1[hit], 164.0)


def test_box_parallel_is_one_sample_too_many(device):
    """Both faces on the lattice: N = L/s + 1 samples, error exactly one sample's opacity, per pixel."""
    case = an.BoxCase(parallel=True)
    size, step = (24, 24), 0.25
    rgb = _render(case, device, size, step)
    exact, _ = case.exact(*size)
    _, _, _, _, hit = an.clipped_rays(case.volume, case.camera, *size)
    L = 64.0
    predicted = case.color * np.exp(-case.kappa * L) * -np.expm1(-case.kappa * step)
    err = rgb - exact
    np.testing.assert_allclose(err[hit], np.broadcast_to(predicted, err[hit].shape), rtol=0, atol=2e-6)
    np.testing.assert_array_equal(rgb[~hit], 0.0)


@pytest.mark.parametrize("make", [lambda: an.BoxCase(parallel=False), an.LayerCase], ids=["box", "layer"])
def test_closed_form_against_warpvol_fine_step(device, make):
    case = make()
    size, step = (32, 32), 1.0 / 16.0
    rgb = _render(case, device, size, step)
    exact, mask = case.exact(*size)
    assert mask.sum() > 50 and exact[mask].max() > 0.3  # a real picture, not an empty one
    if isinstance(case, an.BoxCase):
        # |exp(-kappa (L + e)) - exp(-kappa L)| <= kappa |e| and |e| < step.
        assert max_abs(rgb, exact) <= case.kappa * step * case.color.max() + 1e-6
        assert mean_abs(rgb, exact) < 1e-4
    else:
        assert max_abs(rgb[mask], exact[mask]) < 1e-5
    # The renderer is exactly the documented lattice sum, to float32 round-off, at a fine step and
    # at a coarse one (where the lattice's own error is large) ...
    assert max_abs(rgb, case.image(case.lattice_depth(*size, step))) < 5e-6
    coarse = _render(case, device, size, 1.0)
    assert max_abs(coarse, case.image(case.lattice_depth(*size, 1.0))) < 5e-6
    # ... and a lattice shifted by half a step, as good an approximation, is told apart.
    assert max_abs(coarse, case.image(_shifted_lattice_depth(case, size, 1.0))) > 1e-4


def _shifted_lattice_depth(case, size, step):
    oi, di, t0, t1, hit = an.clipped_rays(case.volume, case.camera, *size)
    k0, n = an.lattice_counts(t0 - 0.5 * step, t1 - 0.5 * step, hit, step)
    tau = np.zeros(hit.shape)
    for k in range(int(n.max())):
        t = (k0 + k + 0.5) * step
        tau += np.where(k < n, case.kappa_at(oi + di * t[..., None]), 0.0)
    return tau * step


def test_fit_order_recovers_a_power_law():
    s = np.array([2.0, 1.0, 0.5, 0.25])
    f = an.fit_order(s, 3.0 * s**1.5)
    assert f["order"] == pytest.approx(1.5, abs=1e-12)
    assert f["local_orders"] == pytest.approx([1.5, 1.5, 1.5])
    assert math.isnan(an.fit_order([1.0, 0.5], [0.0, None])["order"])
