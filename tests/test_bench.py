"""The benchmark harness at tiny sizes on the CPU: it runs, its records hold what the docs read,
skipping stays lossless inside it, its checks pass, and the report turns its JSON into a page.

Nothing here asserts a timing; only that times were recorded where they can be measured.
"""

import dataclasses
import inspect
import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyvista")
pytest.importorskip("matplotlib")

import warpvol as wv  # noqa: E402
from bench import bench_skip, common, report, run_gpu, scenes, timing  # noqa: E402

#: Items that may fail in the smoke test (none: every item must run).
TOLERATED_FAILURES: tuple[str, ...] = ()


def _present(scene: str) -> bool:
    try:
        scenes.find_file(scenes.SCENE_FILES[scene])
    except scenes.MissingData:
        return False
    return True


#: The smoke run's scenes from the shared scans that this machine has (a bare clone has neither).
PRESENT = {s for s in scenes.SCENE_FILES if _present(s)}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert run_gpu.main(["--small", "--device", "cpu", "--out", str(out)]) == 0
    return out


def _records(path):
    d = json.loads(path.read_text())
    meta = d["meta"]
    assert meta["warp"] and meta["device"] == "cpu"
    assert re.fullmatch(r"[0-9a-f]{40}", meta["commit"]) and isinstance(meta["dirty"], bool)
    assert meta["defaults"] == json.loads(json.dumps(dataclasses.asdict(wv.RenderSettings())))
    assert meta["pyvista"] and meta["vtk"]
    failed = [e["part"] for e in meta.get("errors", [])]
    assert all(p.startswith(TOLERATED_FAILURES) for p in failed), failed
    # a scene whose file is absent is not run and not a failure; the record names the file
    missing = {m["part"]: m["missing"] for m in meta["missing_data"]}
    assert set(missing) == {f"skip {s}" for s in set(scenes.SCENE_FILES) - PRESENT}, missing
    assert all(scenes.SCENE_FILES[part.split()[1]] in why for part, why in missing.items())
    return d["records"]


@pytest.mark.slow
def test_at_most_eight_files(run_dir):
    assert len(list(run_dir.iterdir())) <= 8


@pytest.mark.slow
def test_frame_records_and_checks(run_dir):
    recs = _records(run_dir / "bench_frame.json")
    kinds = {r["kind"] for r in recs}
    assert "error" not in kinds, [r["error"] for r in recs if r["kind"] == "error"]
    assert {"frame", "render_many", "throughput", "host_work", "check", "pyvista"} <= kinds
    frames = {r["dtype"]: r for r in recs if r["kind"] == "frame"}
    assert set(frames) == {"uint8", "float32"}
    for r in frames.values():
        assert r["gpu_ms"] is None  # no CUDA events on the CPU
        for key in ("frame_ms", "kernel_ms", "host_ms", "launch_ms", "copy_ms"):
            assert r[key] > 0 and len(r[f"{key}_all"]) == r["frames"], key
        assert r["launch_ms"] <= r["host_ms"]
        assert 0 < r["mean_samples"] <= r["mean_steps"]
    checks = [r for r in recs if r["kind"] == "check"]
    assert len(checks) == 5 and all(r["passed"] for r in checks), checks
    assert {"render_batch(N=3) == render", "captured graph == render"} <= {r["check"] for r in checks}
    assert {r["reuse_buffers"] for r in recs if r["kind"] == "throughput"} == {False, True}
    assert all(r["frames"] == 6 and r["fps"] > 0 for r in recs if r["kind"] == "throughput")
    # the viewer item: its own handlers, in process, at the smoke run's 64² (32² while dragging)
    (v,) = [r for r in recs if r["kind"] == "viewer"]
    assert (v["scene"], v["size"], v["interactive_size"]) == ("sample128", 64, 32)
    assert v["frames"]["drag_ms"] == 6 and v["frames"]["still_ms"] == v["frames"]["tf_edit_ms"] == 2, v["frames"]
    assert all(v[k] > 0 for k in v if k.startswith("median_")), v
    pv = next(r for r in recs if r["kind"] == "pyvista")
    assert pv["pyvista_ms"] > 0 and pv["ratio"] > 0 and np.isfinite(pv["psnr"])


@pytest.mark.slow
def test_skip_records_are_lossless_and_complete(run_dir):
    recs = _records(run_dir / "bench_skip.json")
    frames = [r for r in recs if r["kind"] == "frame"]
    assert {r["scene"] for r in frames} == {"sample128"} | PRESENT
    assert {r["skip"] for r in frames} == set(bench_skip.SKIP_MODES)
    for r in frames:
        assert r["kernel_ms"] > 0 and len(r["kernel_ms_all"]) == r["frames"]
        assert r["max_abs_vs_none"] == 0.0 and r["lossless"], r
        assert r["mean_samples"] <= r["mean_steps"] + 1e-9
    for scene, tf in {(r["scene"], r["tf"]) for r in frames}:
        none = next(r for r in frames if (r["scene"], r["tf"], r["skip"]) == (scene, tf, "none"))
        cheb = [r for r in frames if (r["scene"], r["tf"], r["skip"]) == (scene, tf, "chebyshev")]
        assert cheb and all(r["mean_steps"] < none["mean_steps"] for r in cheb)
    rebuild = [r for r in recs if r["kind"] == "rebuild"]
    assert {(r["block_size"], r["skip"]) for r in rebuild if r.get("stacked")} == {
        (b, m) for b in (2, 4) for m in bench_skip.REBUILT}
    assert all(r["dims"][2] == 60 for r in rebuild if r.get("stacked"))


@pytest.mark.slow
def test_features_and_pyvista_records(run_dir):
    feats = _records(run_dir / "bench_features.json")
    shaded = next(r for r in feats if r["variant"] == "composite shaded" and r["skip"] == "none")
    plain = next(r for r in feats if r["variant"] == "composite" and r["skip"] == "none")
    assert "lighting" in plain["left_out"] and "lighting" not in shaded["left_out"]
    pv = _records(run_dir / "bench_pyvista.json")
    assert {r["blending"] for r in pv} == {"composite", "maximum"}
    for r in pv:
        assert np.isfinite(r["psnr"]) and r["mean_abs"] < 0.05 and r["pyvista_ms"] > 0
        assert r["host_ms"] > 0 and r["copy_ms"] > 0
    assert (run_dir / "images.tar").exists()
    assert _records(run_dir / "bench_scaling.json")


@pytest.mark.slow
def test_summary_is_printed_last(run_dir):
    log = (run_dir / "log.txt").read_text()
    tail = log[log.rindex("done in"):]
    assert "check: skipping lossless" in tail and "FAILED" not in tail


@pytest.mark.slow
def test_report_builds_the_page(run_dir, tmp_path):
    page = report.build(run_dir, tmp_path, snippet=tmp_path / "readme_performance.md")
    text = page.read_text()
    for heading in ("## Machine", "## Targets of issues #9 and #10", "## One frame to host memory",
                    "## warpvol against PyVista", "## Empty-space skipping", "## What each feature",
                    "## Cost against volume size"):
        assert heading in text, heading
    targets = text[text.index("## Targets of issues #9 and #10"):text.index("## One frame to host memory")]
    assert "≥ 40× PyVista's frame" in targets and "skipping is lossless" in targets
    assert "render_many orbit ≥ 1500" in targets and "GPU time ≤ 0.35 ms" in targets
    frame = text[text.index("## One frame to host memory"):text.index("## warpvol against PyVista")]
    assert "render_batch of" in frame and "captured graph, one per frame" in frame
    # their frames are checked against single renders, in the checks table, and all pass
    assert "render_batch(N=" in frame and "captured graph == render" in frame and "| FAIL |" not in frame
    assert "| met |" in targets  # the smoke run's lossless skipping, at least
    assert "euclidean" in text and "\\|Δ\\|" in text  # pipes inside cells are escaped
    for png in ("skip_block_size.png",):
        assert (tmp_path / "img" / png).exists()
    assert "| target (issues #9, #10) |" in (tmp_path / "readme_performance.md").read_text()


def test_measure_records_every_part_on_cpu():
    vol = wv.Volume(np.linspace(0, 1, 8 * 9 * 10, dtype=np.float32).reshape(8, 9, 10))
    r = wv.Renderer(vol, wv.TransferFunction.preset("mr-default", value_range=(0, 1)), device="cpu")
    cams = timing.orbit(vol, 3)
    m = timing.measure(r, cams, width=12, height=10, stats=True)
    assert m["gpu_ms"] is None and m["frames"] == 3
    for key in ("frame_ms_all", "kernel_ms_all", "host_ms_all", "launch_ms_all", "copy_ms_all"):
        assert len(m[key]) == 3, key
    assert m["mean_samples"] > 0
    # the launch clock (Renderer.last_launch_ms) is a part of each frame's host time
    assert all(0 < launch <= host for launch, host in zip(m["launch_ms_all"], m["host_ms_all"])), m
    assert len({tuple(np.round(c.position, 6)) for c in cams}) == 3  # three distinct orbit positions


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


def test_the_work_table_measures_every_target_once_per_run():
    from bench import report_targets

    for small in (False, True):
        table = run_gpu.items(small)
        names = [i.name for i in table]
        assert len(set(names)) == len(names), names  # --only and the log tell items apart by name
        for item in table:  # the full run's arguments fit their functions too (it only runs on a GPU)
            inspect.signature(item.fn).bind(common.SMALL, **item.args)
        named = {t for i in table for t in i.targets}
        assert named == set(report_targets.TARGETS), named ^ set(report_targets.TARGETS)
    # every --only prefix of the GPU session (bench/gpu_session.sh) picks at least one item
    script = (Path(run_gpu.__file__).parent / "gpu_session.sh").read_text()
    prefixes = [p for only in re.findall(r'--only((?: "[^"]+")+)', script) for p in re.findall(r'"([^"]+)"', only)]
    assert len(prefixes) >= 5, prefixes
    full = [i.name for i in run_gpu.items(False)]
    assert all(any(n.startswith(p) for n in full) for p in prefixes), (prefixes, full)


def test_deadline_stops_new_items(tmp_path):
    assert run_gpu.main(["--small", "--device", "cpu", "--out", str(tmp_path), "--deadline", "0"]) == 0
    assert not list(tmp_path.glob("bench_*.json"))
    assert "not run" in (tmp_path / "log.txt").read_text()


def _gpu_like_frame():
    """Records shaped like a CUDA run's (gpu_ms measured), numbers made up for the judging logic."""
    base = dict(scene="phantom512", tf="ct-skin", width=1024, height=1024, dims=[512, 512, 140], frames=20,
                skip="auto", resolved_skip="chebyshev", block_size=4)
    return [dict(base, kind="frame", dtype="uint8", frame_ms=1.0, gpu_ms=0.5, host_ms=0.2, launch_ms=0.05,
                 copy_ms=0.25, mean_samples=20.0, mean_steps=30.0, mean_lookups=30.0),
            dict(base, kind="render_many", dtype="uint8", reuse_buffers=True, per_frame_ms=0.7, single_ms=3.0),
            dict(base, kind="host_work", calls=200, host_busy_ms=0.08, host_idle_ms=0.12),
            dict(base, kind="pyvista", pyvista_ms=30.0, ratio=30.0, ratio_render_many=42.9, psnr=50.0, ssim=0.99)]


def test_targets_are_judged_from_the_numbers_and_name_the_limit():
    from bench import report_targets

    skip = [dict(kind="frame", scene="embryo", tf="t", skip="none", block_size=4, mean_samples=100.0, gpu_ms=3.0),
            dict(kind="frame", scene="embryo", tf="t", skip="chebyshev", block_size=4, gpu_speedup_vs_none=6.0,
                 gpu_ms=0.5, mean_samples=10.0, mean_steps=20.0, mean_lookups=20.0, lossless=True,
                 max_abs_vs_none=0.0),
            dict(kind="rebuild", stacked=True, block_size=4, skip="chebyshev", dims=[512, 512, 255], rebuild_ms=2.5),
            dict(kind="rebuild", stacked=True, block_size=4, skip="anisotropic", dims=[512, 512, 255], rebuild_ms=1.5)]
    viewer = [dict(kind="viewer", scene="phantom512", size=1024, interactive_size=512, median_drag_ms=5.0,
                   median_drag_render_ms=3.0, median_drag_encode_ms=1.5, median_still_ms=20.0,
                   median_still_render_ms=12.0, median_still_encode_ms=7.0, median_tf_edit_ms=7.0,
                   median_tf_update_ms=1.0)]
    frame = _gpu_like_frame() + [dict(kind="throughput", reuse_buffers=True, frames=200, fps=1600.0, ms_per_frame=0.62)]
    rows = {r["target"].split(" (")[0]: r for r in report_targets.targets(frame, skip, [], viewer)}
    met = {k: r["met"] for k, r in rows.items()}
    assert met["uint8 frame to host ≤ 0.75 ms median"] == "not met"  # 1 ms
    assert "GPU march: 0.5 of 1 ms" in rows["uint8 frame to host ≤ 0.75 ms median"]["limit"]
    assert met["GPU time ≤ 0.35 ms"] == "not met"  # 0.5 ms
    assert met["≥ 40× PyVista's frame"] == "not met"  # 30×
    assert met["render_many orbit ≥ 1500 uint8 frames/s on the host"] == "met"
    assert met["≤ 0.1 ms host work per render_device"] == "met"
    assert met["skipping ≥ 3× GPU time over none, embryo t"] == "met"
    assert "10×" in rows["skipping ≥ 3× GPU time over none, embryo t"]["limit"]  # samples cut 100 → 10
    assert met["skipping ≥ 3× GPU time over none, phantom512 ct-bone"] == "not measured"
    assert met["skip-map rebuild, 512×512×255, B = 4, chebyshev ≤ 1 ms"] == "not met"
    assert met["skip-map rebuild, 512×512×255, B = 4, anisotropic ≤ 2 ms"] == "met"
    assert met["viewer: mouse event → encoded frame ≤ 6 ms median while dragging"] == "met"
    assert met["viewer: full-quality still frame ≤ 15 ms"] == "not met"
    assert met["viewer: transfer-function edit → new frame ≤ 8 ms, skip-map rebuild included"] == "met"


def test_a_run_without_numbers_lists_every_target_as_not_measured():
    from bench import report_targets

    rows = report_targets.targets([], [], [], [])
    assert len(rows) == 12 and {r["met"] for r in rows} == {"not measured"}
    # a 0.1-era rebuild record (an ``anisotropic`` flag, the stacked phantom known by its name) still counts
    old = [dict(kind="rebuild", block_size=4, anisotropic=True, scene="phantom512x255", dims=[512, 512, 255],
                rebuild_ms=2.5)]
    met = {r["target"]: r["met"] for r in report_targets.targets([], old, [], [])}
    assert met["skip-map rebuild, 512×512×255, B = 4, anisotropic ≤ 2 ms"] == "not met"
    assert met["skip-map rebuild, 512×512×255, B = 4, chebyshev ≤ 1 ms"] == "not measured"


def test_status_warns_when_the_run_predates_the_code_or_misses_targets():
    met = [dict(target="a", met="met")]
    assert report.section_status({"warpvol": "9.9"}, met, "9.9") == ""
    stale = report.section_status({"warpvol": "0.1.0"}, met, "0.2.0")
    assert "warpvol 0.1.0" in stale and "warpvol 0.2.0" in stale
    missing = report.section_status({"warpvol": "9.9"}, met + [dict(target="b ≤ 1 ms", met="not measured")], "9.9")
    assert "1 of the 2 targets were not measured in this run: b ≤ 1 ms." in missing and "0.1" not in missing


def test_summary_table_flags_a_failed_check():
    frame = _gpu_like_frame() + [dict(kind="check", check="render_many == render", max_lsb=3, passed=False)]
    skip = [dict(kind="frame", lossless=False, max_abs_vs_none=1e-3)]
    text = run_gpu.summary({"bench_frame.json": frame, "bench_skip.json": skip})
    assert text.count("FAILED") == 2 and "PyVista frame" in text


def test_stage_data_copies_what_it_finds(tmp_path):
    from bench import stage_data

    src = tmp_path / "src"
    (src / "volumes").mkdir(parents=True)
    (src / "volumes" / stage_data.COPIED[0]).write_bytes(b"x" * 1000)
    lines = []
    total = stage_data.stage(src, tmp_path / "dst", log=lines.append)
    assert (tmp_path / "dst" / stage_data.COPIED[0]).read_bytes() == b"x" * 1000
    assert "commit" in json.loads((tmp_path / "dst" / "git.json").read_text())
    assert total >= 1000 and sum("missing" in s for s in lines) == 3  # two DICOM series, one volume
    assert "MiB in all" in lines[-1]


@pytest.mark.slow
def test_layers_benchmark_records_every_variant(tmp_path):
    """bench/bench_layers.py (label maps and channels against the plain frame) runs on the bundled CT."""
    from bench import bench_layers

    recs = bench_layers.run("cpu", scene="sample128", size=(16, 16), frames=1, log=None)
    assert [r["variant"] for r in recs][:2] == ["plain", "labels over CT"]
    assert all(r["kernel_ms"] > 0 and r["relative_to_plain"] > 0 for r in recs)
    by = {r["variant"]: r for r in recs}
    assert "label maps" in by["plain"]["left_out"] and "label maps" not in by["labels over CT"]["left_out"]
    assert "labels=smooth" in by["labels over CT smooth"]["config"]
    assert "channels=2" in by["2 channels maximum"]["config"]
