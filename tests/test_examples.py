"""Every example runs headless at a small size on the CPU and writes its PNG."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs_headless(script, tmp_path):
    out = tmp_path / f"{script.stem}.png"
    env = dict(os.environ, PYTHONPATH=str(script.parents[1]) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, str(script), "--headless", "--device", "cpu", "--size", "48", "40", "--output", str(out)],
        capture_output=True, text=True, timeout=600, env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert out.exists() and out.stat().st_size > 0
    assert str(out.resolve()) in proc.stdout, "an example prints the path of the PNG it wrote"
