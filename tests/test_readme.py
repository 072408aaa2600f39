"""Docs that match (issue #19, item 8): every ```python block of README.md runs, in order, in one
namespace (as a reader pastes them into one session), on the CPU.

The README's placeholders become runnable by these substitutions, and by nothing else:

* ``"path/to/dicom_folder"`` and ``"path/to/dicom"`` → the bundled CT sample (``wv.sample_path()``);
* ``width=1024, height=1024`` → ``width=32, height=32`` and ``frames=120`` → ``frames=4`` (a 2-core CPU);
* ``device="cuda:0"`` → ``device="cpu"`` when no GPU is present;
* ``await v.show()`` (top-level ``await`` is Jupyter's) → ``v.serve(block=False)``, what a script does.

Files the blocks write land in a temporary folder. Each substitution must still match the README,
so the list cannot rot.
"""

import logging
import re
from pathlib import Path

import pytest
import warp as wp

import warpvol as wv

README = Path(__file__).resolve().parents[1] / "README.md"
DEVICE = '"cuda:0"' if wp.is_cuda_available() else '"cpu"'
SUBSTITUTIONS = (
    ('"path/to/dicom_folder"', "SAMPLE"),
    ('"path/to/dicom"', "SAMPLE"),
    ("width=1024, height=1024", "width=32, height=32"),
    ("frames=120", "frames=4"),
    ('device="cuda:0"', f"device={DEVICE}"),
    ("await v.show()", "v.serve(block=False)"),
)


def blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def runnable(block: str) -> str:
    for old, new in SUBSTITUTIONS:
        block = block.replace(old, new)
    return block


def test_every_substitution_still_matches_the_readme():
    text = "\n".join(blocks())
    assert len(blocks()) >= 6
    for old, _ in SUBSTITUTIONS:
        assert old in text, f"{old!r} is no longer in a README python block: update tests/test_readme.py"


def test_every_python_block_of_the_readme_runs(tmp_path, monkeypatch):
    pytest.importorskip("trame")  # the viewer's block needs the viewer extra (in the test extra)
    monkeypatch.chdir(tmp_path)
    root = logging.getLogger()
    kept = (list(root.handlers), root.level, logging.getLogger("warpvol").level)
    ns = {"SAMPLE": str(wv.sample_path()), "__name__": "__readme__"}
    try:
        for i, block in enumerate(blocks()):
            code = runnable(block)
            try:
                exec(compile(code, f"README.md python block {i + 1}", "exec"), ns)
            except Exception as exc:
                pytest.fail(f"README python block {i + 1} ({block.splitlines()[0]!r} …) raised "
                            f"{type(exc).__name__}: {exc}")
    finally:
        if "v" in ns and hasattr(ns["v"], "stop"):
            ns["v"].stop()
        root.handlers[:] = kept[0]
        root.setLevel(kept[1])
        logging.getLogger("warpvol").setLevel(kept[2])
    # what the blocks promise, checked on what they made
    assert ns["img"].shape == (512, 512, 3) and (tmp_path / "bone.png").exists()  # the viewer's screenshot
    assert ns["sheet"].shape == (16, 32, 32, 4) and ns["img8"].dtype.name == "uint8"
    assert (tmp_path / "orbit.mp4").stat().st_size > 0
