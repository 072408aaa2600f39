"""bench/bench_drr.py runs as a CPU smoke test and writes its rows (no timing is asserted)."""

import json

from bench import bench_drr


def test_bench_drr_smoke(tmp_path):
    assert bench_drr.main(["--device", "cpu", "--small", "--scene", "sample128", "--size", "8", "--repeats", "1",
                           "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "drr.json").read_text())["records"]
    warp_rows = [r for r in rows if r["library"] == "warpvol"]
    assert {(r["batch"], r["settings"].split(",")[0]) for r in warp_rows} == {
        (b, f"skip={s}") for b in (1, 2) for s in ("chebyshev", "box")}
    assert all(r["forward_ms"] > 0 and r["forward_backward_ms"] > 0 for r in warp_rows)
