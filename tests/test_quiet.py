"""Quiet by default (issue #19, item 6): no Warp banner, no "Module … load" lines and no
CUDA-driver warning on a CPU-only machine; ``--verbose`` and the "warpvol" logger for details.

Each case runs in a fresh interpreter: Warp starts (and prints) once per process.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(args, **kw):
    env = {k: v for k, v in os.environ.items() if not k.startswith("WARP_")}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
                          **kw)


def test_cli_render_on_cpu_prints_only_its_result_lines(tmp_path):
    out = tmp_path / "x.png"
    proc = run(["-m", "warpvol.cli", "render", "-o", str(out), "--size", "16", "16", "--device", "cpu"])
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no CUDA-driver warning, no banner, no module lines
    lines = proc.stdout.splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith("Volume(dims=(128, 128, 28)")
    assert lines[1] == f"wrote {out.resolve()}"
    assert re.fullmatch(r"frame time: [0-9.]+ ms \(16x16, composite, tf ct-bone, device cpu, incl\. copy to host\)",
                        lines[2]), lines[2]
    assert out.exists()


def test_a_script_prints_nothing():
    code = ("import numpy as np, warpvol as wv\n"
            "img = wv.render(np.random.default_rng(0).random((6, 7, 8), np.float32), width=8, height=8, "
            "device='cpu')\n"
            "r = wv.Renderer(wv.sample_path(), device='cpu')\n"
            "r.render(width=8, height=8, blending='maximum')\n")
    proc = run(["-c", code])
    assert proc.returncode == 0, proc.stderr
    assert (proc.stdout, proc.stderr) == ("", "")


def test_a_users_warp_log_level_is_kept():
    code = ("import warp as wp\nwp.config.log_level = wp.LOG_DEBUG\nimport warpvol\n"
            "print(wp.config.log_level == wp.LOG_DEBUG)\n")
    proc = run(["-c", code])
    assert proc.stdout.strip() == "True", proc.stdout + proc.stderr


def test_verbose_shows_the_details(tmp_path):
    proc = run(["-m", "warpvol.cli", "render", "-o", str(tmp_path / "x.png"), "--size", "16", "16",
                "--device", "cpu", "--verbose"])
    assert proc.returncode == 0, proc.stderr
    assert "warpvol: Renderer on cpu: Volume(dims=(128, 128, 28)" in proc.stderr
    assert "transfer function TransferFunction('ct-bone'" in proc.stderr
    assert f"Warp {__import__('warp').config.version} initialized" in proc.stdout  # Warp's own banner, at INFO
    assert "warpvol: skip maps (block 4" in proc.stderr


def test_the_logger_has_no_handler_printing_by_default():
    import logging

    import warpvol  # noqa: F401

    handlers = logging.getLogger("warpvol").handlers
    assert handlers and all(isinstance(h, logging.NullHandler) for h in handlers)


def test_only_the_expected_warning_is_taken_from_warps_start_up(capfd, caplog):
    import logging

    import pytest

    from warpvol import log

    def start(fail=False):
        os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not "
                    b"be available.\nWarp CUDA error: something that matters\n")
        if fail:
            raise RuntimeError("init failed")

    with caplog.at_level(logging.DEBUG, logger="warpvol"):
        log._capture_stderr(start)
        err = capfd.readouterr().err
        assert err == "Warp CUDA error: something that matters\n"
        assert any("Could not find or load the NVIDIA CUDA driver" in r.getMessage() for r in caplog.records)
        with pytest.raises(RuntimeError, match="init failed"):
            log._capture_stderr(lambda: start(fail=True))
        assert capfd.readouterr().err == "Warp CUDA error: something that matters\n"  # not lost on failure
