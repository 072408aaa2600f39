"""examples/register_drr.py converges from a 10 mm / 10° offset to < 0.5 mm / 0.5° on the CPU."""

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "register_drr.py"


def test_registration_converges(tmp_path):
    out = tmp_path / "reg.png"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--headless", "--device", "cpu", "--size", "40", "36",
                           "--output", str(out)], capture_output=True, text=True, timeout=600,
                          env={"PYTHONPATH": str(SCRIPT.parents[1]), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[0] == "start: translation error 10.00 mm, rotation error 10.00 deg"
    iters = [ln for ln in lines if ln.startswith("iter")]
    assert len(iters) == 120
    final = next(ln for ln in lines if ln.startswith("final:")).split()
    e_mm, e_deg = float(final[3]), float(final[7])
    assert e_mm < 0.5 and e_deg < 0.5, proc.stdout[-2000:]
    assert str(out.resolve()) in proc.stdout
    # The picture: 2 rows (AP, lateral) of 5 tiles; the result's difference image is darker than
    # the start's.
    img = np.asarray(Image.open(out).convert("L"), dtype=np.float64)
    assert img.shape == (2 * 36, 5 * 40)
    start_diff, final_diff = img[:, 3 * 40:4 * 40], img[:, 4 * 40:]
    assert img[:, :40].std() > 5  # the target is not blank
    assert final_diff.mean() < 0.2 * start_diff.mean()
