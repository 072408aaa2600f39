"""examples/fit_tf.py: the loss of a transfer-function fit drops at least 10x on the CPU."""

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "fit_tf.py"


def test_fit_lowers_the_loss_tenfold(tmp_path):
    out = tmp_path / "fit.png"
    w, h = 32, 28
    proc = subprocess.run([sys.executable, str(SCRIPT), "--headless", "--device", "cpu", "--size", str(w), str(h),
                           "--iterations", "40", "--output", str(out)], capture_output=True, text=True, timeout=600,
                          env={"PYTHONPATH": str(SCRIPT.parents[1]), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    losses = [float(ln.split()[3]) for ln in lines if ln.startswith("iter")]
    assert len(losses) == 40
    assert losses[-1] * 10 <= losses[0], proc.stdout[-2000:]
    assert str(out.resolve()) in proc.stdout
    # The picture: 2 rows (views) of 5 tiles; the result's difference tile is darker than the start's.
    img = np.asarray(Image.open(out).convert("L"), dtype=np.float64)
    assert img.shape == (2 * h, 5 * w)
    assert img[:, :w].std() > 5  # the target is not blank
    assert img[:, 4 * w:].mean() < 0.5 * img[:, 3 * w:4 * w].mean()
