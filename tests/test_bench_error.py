"""bench/bench_error.py at tiny sizes: the convergence orders against warpvol.analytic, and the smoke run."""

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
from bench import common, run_gpu  # noqa: E402

from warpvol import analytic as an  # noqa: E402
from warpvol.reference import render_reference  # noqa: E402

#: A harness test: it runs the benchmark code (deselect with -m "not slow").
pytestmark = pytest.mark.slow

#: How far a fitted convergence order may sit from the expected one (box 1, layer 2). Measured on
#: CPU at 24² to 48²: box 0.96–1.01, layer 1.93–2.02, layer over all pixels 0.95–1.03.
ORDER_TOLERANCE = 0.2


@pytest.mark.parametrize("make", [lambda: an.BoxCase(parallel=False), an.LayerCase], ids=["box", "layer"])
def test_convergence_order(device, make):
    case = make()
    recs = be.run_analytic(case, device, (32, 32), interpolations=("exact",), log=None)
    errs = [r["max_abs"] for r in recs if r["kind"] == "analytic"]
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    fits = {r["metric"]: r for r in recs if r["kind"] == "fit"}
    for metric in ("mean_abs", "max_abs"):
        assert fits[metric]["order"] == pytest.approx(case.expected_order, abs=ORDER_TOLERANCE), fits[metric]
    if isinstance(case, an.LayerCase):
        # Rays cut inside the layer by a side face keep the O(step) jump of the box.
        assert fits["max_abs_all"]["order"] == pytest.approx(1.0, abs=ORDER_TOLERANCE)


# -- the --small run -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_error")
    assert run_gpu.main(["--small", "--device", "cpu", "--out", str(out), "--only", "error"]) == 0

    def strict(name):
        raise ValueError(f"non-finite JSON constant {name}")

    return json.loads((out / "bench_error.json").read_text(), parse_constant=strict)


#: What the smoke run's error items sweep: its scene, at its sizes.
SCENES, SWEEP, SMALL = ("sample128",), be.ErrorSweep(), common.SMALL

SWEEP_KEYS = {"kind", "scene", "tf", "interpolation", "skip", "step_vox", "step_mm", "default", "kernel_ms", "ms",
              "kernel_ms_all", "ms_all", "mean_abs", "max_abs", "psnr", "ssim", "mean_samples", "early_termination"}


def test_small_run_writes_the_records(small_run):
    meta, records = small_run["meta"], small_run["records"]
    assert meta["device"] == "cpu" and meta["small"] is True
    kinds = {r["kind"] for r in records}
    assert kinds == {"reference", "sweep", "analytic", "fit"}
    sweep = [r for r in records if r["kind"] == "sweep"]
    assert {r["scene"] for r in sweep} == set(SCENES)
    n_settings = len(SWEEP.steps_vox) * (len(SWEEP.interpolations) * len(SWEEP.skips) + len(SWEEP.no_ert))
    assert len(sweep) == len(SCENES) * (n_settings + 1)
    assert sum(r["early_termination"] is None for r in sweep) == len(SCENES) * len(SWEEP.steps_vox) * 2
    assert sum(r["default"] for r in sweep) == len(SCENES)
    for r in sweep:
        assert SWEEP_KEYS <= set(r), SWEEP_KEYS - set(r)
        assert len(r["kernel_ms_all"]) == len(r["ms_all"]) == SMALL.frames
        for key in ("kernel_ms", "ms", "mean_abs", "max_abs", "psnr", "mean_samples"):
            assert isinstance(r[key], float) and math.isfinite(r[key]) and r[key] > 0, (key, r)
    analytic = [r for r in records if r["kind"] == "analytic"]
    assert {r["scene"] for r in analytic} == {"analytic-box-parallel", "analytic-box", "analytic-layer"}
    for r in analytic:
        assert math.isfinite(r["mean_abs"]) and math.isfinite(r["max_abs"]) and r["max_abs"] > 0
    fits = [r for r in records if r["kind"] == "fit"]
    assert {r["scene"] for r in fits} == {r["scene"] for r in analytic} | set(SCENES)
    for r in fits:
        assert math.isfinite(r["order"]) and r["order"] > 0.5, r  # every error shrinks with the step
        if r["expected_order"] is not None:
            assert r["order"] == pytest.approx(r["expected_order"], abs=ORDER_TOLERANCE), r


def test_small_run_reference_is_the_float64_reference(small_run):
    """The scenes' converged reference is warpvol.reference.render_reference, at the small size."""
    from bench import common, scenes

    ref = [r for r in small_run["records"] if r["kind"] == "reference"]
    assert len(ref) == len(SCENES)
    size = [min(a, b) for a, b in zip(SMALL.size, SWEEP.ref_size)]
    for r in ref:
        assert r["renderer"].startswith("warpvol.reference.render_reference")
        assert [r["ref_width"], r["ref_height"]] == size
        vol, tfs = scenes.load_scene(r["scene"])
        h = float(np.min(vol.spacing))
        img = render_reference(vol, tfs[r["tf"]], common.orbit(vol, 1)[0], width=size[0], height=size[1],
                               step=SWEEP.ref_step_vox * h, early_termination=None)[..., :3]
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
    assert len(groups) == len(SCENES) * (len(SWEEP.skips) + 1) + 3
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
