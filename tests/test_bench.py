"""The benchmark harness at tiny sizes on the CPU: it runs, its records hold what the docs read,
skipping stays lossless inside it, and the report turns its JSON into a page."""

import json

import numpy as np
import pytest

pytest.importorskip("pyvista")
pytest.importorskip("matplotlib")

from bench import bench_skip, report, run_gpu, scenes  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert run_gpu.main(["--small", "--device", "cpu", "--out", str(out)]) == 0
    return out


def _records(path):
    d = json.loads(path.read_text())
    assert d["meta"]["warp"] and d["meta"]["device"] == "cpu"
    assert not d["meta"].get("errors")
    return d["records"]


def test_skip_records_are_lossless_and_complete(run_dir):
    recs = _records(run_dir / "bench_skip.json")
    frames = [r for r in recs if r["kind"] == "frame"]
    modes = {(r["tf"], r["skip"]) for r in frames}
    assert {m for _, m in modes} == set(bench_skip.SKIP_MODES)
    for r in frames:
        assert r["kernel_ms"] > 0 and len(r["kernel_ms_all"]) == r["frames"]
        assert r["max_abs_vs_none"] <= 1e-6, r
        assert r["mean_samples"] <= r["mean_steps"] + 1e-9
    for tf in {r["tf"] for r in frames}:
        none = next(r for r in frames if r["tf"] == tf and r["skip"] == "none")
        cheb = [r for r in frames if r["tf"] == tf and r["skip"] == "chebyshev"]
        assert all(r["mean_steps"] < none["mean_steps"] for r in cheb)
    assert {r["block_size"] for r in recs if r["kind"] == "rebuild"} == {4, 8}


def test_features_and_pyvista_records(run_dir):
    feats = _records(run_dir / "bench_features.json")
    shaded = next(r for r in feats if r["variant"] == "composite shaded" and r["skip"] == "none")
    plain = next(r for r in feats if r["variant"] == "composite" and r["skip"] == "none")
    assert "lighting" in plain["left_out"] and "lighting" not in shaded["left_out"]
    pv = _records(run_dir / "bench_pyvista.json")
    assert {r["blending"] for r in pv} == {"composite", "maximum"}
    for r in pv:
        assert np.isfinite(r["psnr"]) and r["mean_abs"] < 0.05 and r["pyvista_ms"] > 0
    assert (run_dir / "images.tar").exists()
    assert _records(run_dir / "bench_scaling.json")


def test_report_builds_the_page(run_dir, tmp_path):
    page = report.build(run_dir, tmp_path)
    text = page.read_text()
    for heading in ("## Machine", "## warpvol against PyVista", "## Empty-space skipping", "## What each feature",
                    "## Error against run time", "### Analytic cases", "## Cost against volume size"):
        assert heading in text
    for png in ("skip_block_size.png", "error_vs_time.png", "analytic_convergence.png"):
        assert (tmp_path / "img" / png).exists()


def test_stacked_volume_for_the_rebuild_target():
    vol, _ = scenes.load_scene("sample128")
    big = bench_skip._stack_to(vol, 70)
    assert big.dims == (vol.dims[0], vol.dims[1], 70)
    nz = vol.dims[2]
    np.testing.assert_array_equal(big.data[:nz], vol.data)
    np.testing.assert_array_equal(big.data[nz:2 * nz], vol.data[::-1])


def test_unknown_scene_lists_the_valid_ones():
    with pytest.raises(ValueError, match="phantom512"):
        scenes.load_scene("nope")


def test_deadline_stops_new_items(tmp_path):
    assert run_gpu.main(["--small", "--device", "cpu", "--out", str(tmp_path), "--deadline", "0"]) == 0
    assert not list(tmp_path.glob("bench_*.json"))
    assert "not run" in (tmp_path / "log.txt").read_text()
