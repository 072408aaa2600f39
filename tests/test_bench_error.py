"""bench/bench_error.py at tiny sizes: the closed forms, the convergence orders, and the --small run."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `bench` is a folder beside `tests`, not an installed package
    sys.path.insert(0, str(ROOT))

from bench import bench_error as be  # noqa: E402

import warpvol as wv  # noqa: E402
from warpvol.metrics import max_abs, mean_abs  # noqa: E402
from warpvol.reference import render_reference  # noqa: E402

#: A harness test: it runs the benchmark code (deselect with -m "not slow").
pytestmark = pytest.mark.slow

#: How far a fitted convergence order may sit from the expected one (box 1, layer 2). Measured on
#: CPU at 24² to 48²: box 0.96–1.01, layer 1.93–2.02, layer over all pixels 0.95–1.03.
ORDER_TOLERANCE = 0.2


def _render(case, device, size, step, interpolation="exact"):
    r = wv.Renderer(case.volume, case.tf, device=device)
    img = r.render(case.camera, width=size[0], height=size[1], interpolation=interpolation, skip="none",
                   step=step, early_termination=None)
    return wv.composite(img).astype(np.float64)


# -- the closed forms themselves -------------------------------------------------------------
def test_opacity_depth_is_the_integral_of_kappa():
    tf = be.LayerCase().tf
    v = np.linspace(-5.0, 70.0, 300001)
    k = be.kappa(tf, v)
    numeric = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(v))])
    closed = be.opacity_depth(tf, v) - be.opacity_depth(tf, v[0])
    assert closed[-1] > 0.5  # the layer is there
    np.testing.assert_allclose(closed, numeric, rtol=0, atol=1e-8)
    # Beyond the control points the opacity is clamped: constant extinction, here 0.
    assert be.opacity_depth(tf, 80.0) == pytest.approx(be.opacity_depth(tf, 63.0), abs=1e-12)


def test_clipped_rays_match_the_chord_of_the_box():
    case = be.BoxCase(parallel=True)
    _, _, t0, t1, hit = be.clipped_rays(case.volume, case.camera, 32, 32)
    # Parallel along +y from the plane y = -100: the box y in [0, 64] is crossed from t = 100 to 164.
    assert hit.any() and not hit.all()
    np.testing.assert_array_equal(t0[hit], 100.0)
    np.testing.assert_array_equal(t1[hit], 164.0)


def test_box_parallel_is_one_sample_too_many(device):
    """Both faces on the lattice: N = L/s + 1 samples, error exactly one sample's opacity, per pixel."""
    case = be.BoxCase(parallel=True)
    size, step = (24, 24), 0.25
    rgb = _render(case, device, size, step)
    exact, _ = case.exact(*size)
    _, _, _, _, hit = be.clipped_rays(case.volume, case.camera, *size)
    L = 64.0
    predicted = case.color * np.exp(-case.kappa * L) * -np.expm1(-case.kappa * step)
    err = rgb - exact
    np.testing.assert_allclose(err[hit], np.broadcast_to(predicted, err[hit].shape), rtol=0, atol=2e-6)
    np.testing.assert_array_equal(rgb[~hit], 0.0)


@pytest.mark.parametrize("make", [lambda: be.BoxCase(parallel=False), be.LayerCase], ids=["box", "layer"])
def test_closed_form_against_warpvol_fine_step(device, make):
    case = make()
    size, step = (32, 32), 1.0 / 16.0
    rgb = _render(case, device, size, step)
    exact, mask = case.exact(*size)
    assert mask.sum() > 50 and exact[mask].max() > 0.3  # a real picture, not an empty one
    if isinstance(case, be.BoxCase):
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
    oi, di, t0, t1, hit = be.clipped_rays(case.volume, case.camera, *size)
    k0, n = be.lattice_counts(t0 - 0.5 * step, t1 - 0.5 * step, hit, step)
    tau = np.zeros(hit.shape)
    for k in range(int(n.max())):
        t = (k0 + k + 0.5) * step
        tau += np.where(k < n, case.kappa_at(oi + di * t[..., None]), 0.0)
    return tau * step


# -- convergence order -----------------------------------------------------------------------
def test_fit_order_recovers_a_power_law():
    s = np.array([2.0, 1.0, 0.5, 0.25])
    f = be.fit_order(s, 3.0 * s**1.5)
    assert f["order"] == pytest.approx(1.5, abs=1e-12)
    assert f["local_orders"] == pytest.approx([1.5, 1.5, 1.5])
    assert math.isnan(be.fit_order([1.0, 0.5], [0.0, None])["order"])


@pytest.mark.parametrize("make", [lambda: be.BoxCase(parallel=False), be.LayerCase], ids=["box", "layer"])
def test_convergence_order(device, make):
    case = make()
    recs = be.run_analytic(case, device, (32, 32), interpolations=("exact",), log=None)
    errs = [r["max_abs"] for r in recs if r["kind"] == "analytic"]
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    fits = {r["metric"]: r for r in recs if r["kind"] == "fit"}
    for metric in ("mean_abs", "max_abs"):
        assert fits[metric]["order"] == pytest.approx(case.expected_order, abs=ORDER_TOLERANCE), fits[metric]
    if isinstance(case, be.LayerCase):
        # Rays cut inside the layer by a side face keep the O(step) jump of the box.
        assert fits["max_abs_all"]["order"] == pytest.approx(1.0, abs=ORDER_TOLERANCE)


# -- the --small run -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_error")
    assert be.main(["--small", "--device", "cpu", "--out", str(out)]) == 0

    def strict(name):
        raise ValueError(f"non-finite JSON constant {name}")

    return json.loads((out / "bench_error.json").read_text(), parse_constant=strict)


SWEEP_KEYS = {"kind", "scene", "tf", "interpolation", "skip", "step_vox", "step_mm", "default", "kernel_ms", "ms",
              "kernel_ms_all", "ms_all", "mean_abs", "max_abs", "psnr", "ssim", "mean_samples", "early_termination"}


def test_small_run_writes_the_records(small_run):
    meta, records = small_run["meta"], small_run["records"]
    assert meta["device"] == "cpu" and meta["small"] is True
    kinds = {r["kind"] for r in records}
    assert kinds == {"reference", "sweep", "analytic", "fit"}
    sweep = [r for r in records if r["kind"] == "sweep"]
    assert {r["scene"] for r in sweep} == set(be.SMALL_SCENES)
    n_settings = len(be.STEPS_VOX) * (len(be.INTERPOLATIONS) * len(be.SKIPS) + len(be.NO_ERT))
    assert len(sweep) == len(be.SMALL_SCENES) * (n_settings + 1)
    assert sum(r["early_termination"] is None for r in sweep) == len(be.SMALL_SCENES) * len(be.STEPS_VOX) * 2
    assert sum(r["default"] for r in sweep) == len(be.SMALL_SCENES)
    for r in sweep:
        assert SWEEP_KEYS <= set(r), SWEEP_KEYS - set(r)
        assert len(r["kernel_ms_all"]) == len(r["ms_all"]) == be.SMALL_FRAMES
        for key in ("kernel_ms", "ms", "mean_abs", "max_abs", "psnr", "mean_samples"):
            assert isinstance(r[key], float) and math.isfinite(r[key]) and r[key] > 0, (key, r)
    analytic = [r for r in records if r["kind"] == "analytic"]
    assert {r["scene"] for r in analytic} == {"analytic-box-parallel", "analytic-box", "analytic-layer"}
    for r in analytic:
        assert math.isfinite(r["mean_abs"]) and math.isfinite(r["max_abs"]) and r["max_abs"] > 0
    fits = [r for r in records if r["kind"] == "fit"]
    assert {r["scene"] for r in fits} == {r["scene"] for r in analytic} | set(be.SMALL_SCENES)
    for r in fits:
        assert math.isfinite(r["order"]) and r["order"] > 0.5, r  # every error shrinks with the step
        if r["expected_order"] is not None:
            assert r["order"] == pytest.approx(r["expected_order"], abs=ORDER_TOLERANCE), r


def test_small_run_reference_is_the_float64_reference(small_run):
    """The scenes' converged reference is warpvol.reference.render_reference, at the small size."""
    from bench import common, scenes

    ref = [r for r in small_run["records"] if r["kind"] == "reference"]
    assert len(ref) == len(be.SMALL_SCENES)
    size = [min(a, b) for a, b in zip(be.SMALL_SIZE, be.REF_SIZE)]
    for r in ref:
        assert r["renderer"].startswith("warpvol.reference.render_reference")
        assert [r["ref_width"], r["ref_height"]] == size
        vol, tfs = scenes.load_scene(r["scene"])
        h = float(np.min(vol.spacing))
        img = render_reference(vol, tfs[r["tf"]], common.orbit(vol, 1)[0], width=size[0], height=size[1],
                               step=be.REF_STEP_VOX * h, early_termination=None)[..., :3]
        assert r["ref_mean"] == pytest.approx(float(img.mean()), rel=1e-12) and r["ref_mean"] > 0.01
    for r in small_run["records"]:
        if r["kind"] == "sweep":
            assert [r["ref_width"], r["ref_height"]] == size


def test_small_run_errors_shrink_with_the_step(small_run):
    records = small_run["records"]
    groups = {}
    for r in records:
        if r["kind"] in ("sweep", "analytic") and r["interpolation"] == "exact" and not r["default"]:
            groups.setdefault((r["scene"], r["skip"], r["early_termination"]), []).append(r)
    assert len(groups) == len(be.SMALL_SCENES) * (len(be.SKIPS) + 1) + 3
    for key, rs in groups.items():
        rs.sort(key=lambda r: -r["step_vox"])
        errs = [r["mean_abs"] for r in rs]
        assert rs[-1]["max_abs"] < rs[0]["max_abs"] / 4, (key, [r["max_abs"] for r in rs])
        assert errs[-1] < errs[0] / 20, (key, errs)
        if key[2] is None:  # no early termination: nothing but the step is left to err
            assert all(a > b for a, b in zip(errs, errs[1:])), (key, errs)
    # Finer steps cost more samples per ray.
    sweep = sorted((r for r in records if r["kind"] == "sweep" and r["interpolation"] == "exact"
                    and r["skip"] == "none" and not r["default"]), key=lambda r: -r["step_vox"])
    samples = [r["mean_samples"] for r in sweep]
    assert all(a < b for a, b in zip(samples, samples[1:])), samples
