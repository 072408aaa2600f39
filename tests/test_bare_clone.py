"""A clone with nothing beside it: the tests that need the shared scans skip, naming the file.

``WARPVOL_TEST_DATA`` moves the shared data folder for the tests (tests/conftest.py) and the
benchmarks (bench/scenes.py); ``.ci/run`` runs the suite once with it pointing nowhere.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _hidden_env(tmp_path):
    return dict(os.environ, WARPVOL_TEST_DATA=str(tmp_path / "no-shared-data"))


def test_data_tests_skip_with_the_file_name(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                           "tests/test_io.py", "-k", "test_metaimage or test_vti"],
                          cwd=ROOT, env=_hidden_env(tmp_path), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "2 skipped" in proc.stdout, proc.stdout[-3000:]
    for name in ("HeadMRVolume.mhd", "hydrogen.vti"):
        assert f"test data not found: {tmp_path / 'no-shared-data' / 'volumes' / name}" in proc.stdout


def test_bench_scenes_name_the_missing_file(tmp_path):
    empty = str(tmp_path / "empty")
    code = ("from pathlib import Path\nfrom bench import scenes\n"
            f"scenes.DEFAULT_DATA = Path({empty!r})  # a developer's staged .bench-data must not count\n"
            f"try:\n    scenes.load_scene('embryo', data_dir={empty!r})\n"
            "except scenes.MissingData as e:\n    print('missing:', e)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_hidden_env(tmp_path), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "missing: embryo_256x256x256_uint8.npz not found in" in proc.stdout
    assert str(tmp_path / "no-shared-data" / "volumes") in proc.stdout


@pytest.mark.skipif(not (ROOT / ".ci" / "run").exists(), reason="no .ci/run in this checkout")
def test_ci_runs_the_suite_once_without_the_shared_data():
    text = (ROOT / ".ci" / "run").read_text()
    hidden = text[text.index("export WARPVOL_TEST_DATA="):]
    assert 'python -m pytest -q -m "not slow"' in hidden and "python -m pytest -q tests/test_bench.py" in hidden
