"""Every benchmark script's entry point runs: ``main(["--help"])`` of each script in bench/ (a
module with a ``__main__`` block; the others are parts that bench/run_gpu.py runs, smoke-tested in
test_bench.py) builds its options (bench_scene and bench_layers once called a bench.common helper
that did not exist, and crashed on the GPU unseen); the two single-scene benchmarks also run their
CPU smoke pass."""

import importlib
import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py") if '__name__ == "__main__"' in p.read_text())
#: What run_gpu runs as parts (no entry point of their own).
PARTS = {"bench_error", "bench_features", "bench_frame", "bench_pyvista", "bench_skip"}


def test_the_scripts_are_found():
    assert {"bench_scene", "bench_layers", "bench_stream", "bench_drr", "run_gpu", "bench_march"} <= set(SCRIPTS)
    # every bench_*.py is a script or a part run_gpu imports (nothing runs unseen)
    run_gpu = (BENCH / "run_gpu.py").read_text()
    assert all(p.stem in SCRIPTS or (p.stem in PARTS and p.stem in run_gpu) for p in BENCH.glob("bench_*.py"))


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_entry_point_builds_its_options(name, capsys):
    mod = importlib.import_module(f"bench.{name}")
    assert callable(getattr(mod, "main", None)), f"bench/{name}.py has no main(argv)"
    with pytest.raises(SystemExit) as exc:
        mod.main(["--help"])
    assert exc.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bench_scene", "bench_layers"])
def test_single_scene_benchmarks_write_their_records(name, tmp_path):
    mod = importlib.import_module(f"bench.{name}")
    assert mod.main(["--device", "cpu", "--small", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    assert doc["records"] and doc["meta"]["device"] == "cpu"
    assert all(r["kernel_ms"] > 0 for r in doc["records"])
