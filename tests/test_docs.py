"""Docs that run (issues #19 item 8, #29 item 12): every ```python block of README.md and of each
docs/*.md runs as written on the CPU, in order, one namespace per file (as a reader pastes a page's
blocks into one session); one test per block, named ``FILE:BLOCK``.

The placeholders become runnable by these substitutions, and by nothing else (each must still
match a block, so the list cannot rot):

* ``"path/to/dicom_folder"`` and ``"path/to/dicom"`` → the bundled CT sample (``wv.sample_path()``);
  ``"path/to/segmentation.nii.gz"`` → a NIfTI of labels 0…5 on the sample's grid, made first;
* ``width=1024, height=1024`` → ``width=32, height=32`` and ``frames=120`` → ``frames=4`` (a 2-core CPU);
* ``await v.show()`` (top-level ``await`` is Jupyter's) and ``v.show()`` (a browser tab) →
  ``v.serve(block=False)``, what a script on a machine without a browser does.

A page that reads a store the reader already has (docs/large-volumes.md's ``scan.ome.zarr``) gets
it written from the sample first (:data:`PREPARE`). Files the blocks write land in a temporary
folder per page. A block that needs an optional extra (torch, the viewer's trame, the zarr
extra) skips, naming it, when the extra is missing. A block marked ``<!-- docs-test: listing -->``
is a list of signatures: it must not be runnable Python (so the mark cannot hide a snippet).
docs/architecture.md's worked example is the code of the mode file it names, checked against it.
"""

from __future__ import annotations

import ast
import importlib.util
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import warpvol as wv

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md"] + sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))
LISTING = "<!-- docs-test: listing"
SUBSTITUTIONS = (
    ('"path/to/dicom_folder"', "SAMPLE"),
    ('"path/to/dicom"', "SAMPLE"),
    ('"path/to/segmentation.nii.gz"', "SEGMENTATION"),
    ("width=1024, height=1024", "width=32, height=32"),
    ("frames=120", "frames=4"),
    ("await v.show()", "v.serve(block=False)"),
    ("v.show()", "v.serve(block=False)"),
)
#: What a block needs beyond the test extra's core: (text in the block, module, how to install).
EXTRAS = (
    ("import torch", "torch", "pip install '.[torch]'"),
    ("wv.Viewer(", "trame", "pip install '.[viewer]'"),
    (".ome.zarr", "tensorstore", "pip install '.[zarr]' (Python >= 3.11)"),
    ("import pyvista", "pyvista", "pip install pyvista"),
)
#: Blocks that are the code of a library file (docstrings and comments left out), not a snippet.
SAME_AS_FILE = {("docs/architecture.md", 1): "warpvol/modes/attenuation.py"}


@dataclass
class Block:
    page: str
    number: int  # 1-based, in the page
    line: int
    code: str
    listing: bool

    @property
    def id(self) -> str:
        return f"{self.page}:{self.number}"


def blocks(page: str) -> list[Block]:
    text = (ROOT / page).read_text()
    out = []
    for m in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        out.append(Block(page, len(out) + 1, text.count("\n", 0, m.start()) + 1, m.group(1),
                         before.startswith(LISTING)))
    return out


ALL = [b for page in PAGES for b in blocks(page)]


def runnable(code: str) -> str:
    for old, new in SUBSTITUTIONS:
        code = code.replace(old, new)
    return code


def _write_segmentation(path: Path) -> None:
    """Labels 0…5 by value bands of the sample, as NIfTI on the sample's grid (RAS affine of its LPS one)."""
    import nibabel as nib  # noqa: PLC0415

    ct = wv.load(wv.sample_path())
    data = np.asarray(ct.data)
    seg = np.digitize(data, np.quantile(data, [0.3, 0.5, 0.7, 0.85, 0.95])).astype(np.uint8)  # (z, y, x)
    affine = np.eye(4)
    affine[:3, :3] = np.diag([-1.0, -1.0, 1.0]) @ ct.direction @ np.diag(ct.spacing)
    affine[:3, 3] = np.diag([-1.0, -1.0, 1.0]) @ ct.origin
    nib.save(nib.Nifti1Image(seg.transpose(2, 1, 0), affine), path)


def _write_store(folder: Path) -> None:
    wv.save_ome_zarr(wv.load(wv.sample_path()), folder / "scan.ome.zarr", chunks=32, progress=False)  # 3 levels


#: Files a page reads as the reader's own, made in its folder before its first block.
PREPARE = {"docs/large-volumes.md": _write_store}


@dataclass
class Run:
    """One page's namespace, run up to block ``done`` (0: none yet)."""

    folder: Path
    ns: dict
    done: int = 0
    failed: int | None = None
    viewers: list = field(default_factory=list)


_RUNS: dict[str, Run] = {}


@pytest.fixture(scope="module")
def runs():
    yield _RUNS
    for run in _RUNS.values():  # servers the blocks started
        for v in {id(v): v for v in run.ns.values() if isinstance(v, _viewer_type())}.values():
            v.stop()
    _RUNS.clear()


def _viewer_type():
    try:
        from warpvol.viewer import Viewer  # noqa: PLC0415
    except ImportError:
        return ()
    return Viewer


def _missing_extra(code: str) -> str | None:
    for text, module, how in EXTRAS:
        if text in code and importlib.util.find_spec(module) is None:
            return f"needs {module} ({how})"
    return None


def _exec(block: Block, run: Run, monkeypatch) -> None:
    """Run ``block`` in ``run``'s namespace and folder; the root logger and warpvol's level come back after."""
    root = logging.getLogger()
    kept = (list(root.handlers), root.level, logging.getLogger("warpvol").level)
    with monkeypatch.context() as m:
        m.chdir(run.folder)
        try:
            exec(compile(runnable(block.code), f"{block.page} python block {block.number} (line {block.line})",
                         "exec"), run.ns)
        finally:
            root.handlers[:] = kept[0]
            root.setLevel(kept[1])
            logging.getLogger("warpvol").setLevel(kept[2])


def run_to(page: str, upto: int, runs, tmp_path_factory, monkeypatch) -> Run:
    """``page``'s run with blocks 1 … ``upto`` done: carried on from the earlier blocks' tests, or
    from the start when this test runs alone (``-k``) or in another worker than they did."""
    run = runs.get(page)
    if run is None or run.done > upto:
        folder = tmp_path_factory.mktemp(re.sub(r"\W", "_", page))
        if page in PREPARE:
            PREPARE[page](folder)
        seg = folder / "segmentation.nii.gz"
        if any('"path/to/segmentation' in b.code for b in blocks(page)):
            _write_segmentation(seg)
        run = runs[page] = Run(folder, {"SAMPLE": str(wv.sample_path()), "SEGMENTATION": str(seg),
                                        "__name__": "__docs__"})
    for earlier in blocks(page)[run.done:upto]:
        if earlier.listing or (page, earlier.number) in SAME_AS_FILE:
            run.done = earlier.number
            continue
        why = "fails (its own test says why)" if run.failed is not None else _missing_extra(earlier.code)
        if why:
            pytest.skip(f"needs {earlier.id}, which {why}")
        try:
            _exec(earlier, run, monkeypatch)
        except Exception:  # noqa: BLE001  (that block's own test reports it)
            run.failed = earlier.number
            pytest.skip(f"needs {earlier.id}, which fails (its own test says why)")
        run.done = earlier.number
    return run


def _code(tree: ast.Module) -> str:
    """The module's code without docstrings (comments are not in the tree)."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def _group(page: str):
    """One xdist worker runs a page's tests in order (``--dist loadgroup``): they share its namespace."""
    return pytest.mark.xdist_group(f"docs:{page}")


@pytest.mark.parametrize("block", [pytest.param(b, id=b.id, marks=_group(b.page)) for b in ALL])
def test_every_python_block_runs(block, runs, tmp_path_factory, monkeypatch):
    if block.listing:
        with pytest.raises(SyntaxError):  # a listing that parses would be a snippet: run it instead
            ast.parse(block.code)
        return
    if (block.page, block.number) in SAME_AS_FILE:
        path = ROOT / SAME_AS_FILE[block.page, block.number]
        assert _code(ast.parse(block.code)) == _code(ast.parse(path.read_text())), \
            f"{block.id} is no longer the code of {path.name}: copy the file's code into the page again"
        return
    if why := _missing_extra(block.code):
        pytest.skip(why)
    run = run_to(block.page, block.number - 1, runs, tmp_path_factory, monkeypatch)
    try:
        _exec(block, run, monkeypatch)
    except Exception as exc:
        run.failed = block.number
        pytest.fail(f"{block.id} (line {block.line}: {block.code.splitlines()[0]!r} …) raised "
                    f"{type(exc).__name__}: {exc}")
    run.done = block.number


def test_every_substitution_still_matches_a_block():
    text = "\n".join(b.code for b in ALL)
    assert len(blocks("README.md")) >= 6 and len(ALL) >= 20
    for old, _ in SUBSTITUTIONS:
        assert old in text, f"{old!r} is no longer in a python block: update tests/test_docs.py"
    for page, number in SAME_AS_FILE:
        assert number <= len(blocks(page)), f"{page} has no python block {number}"


def test_no_block_needs_a_gpu():
    """'As written on a CPU machine': no call names a CUDA device (left out, it is Warp's default:
    the first GPU, else the CPU)."""
    for b in (b for b in ALL if not b.listing):
        for node in ast.walk(ast.parse(b.code)):
            for kw in getattr(node, "keywords", ()):
                named = kw.arg == "device" and isinstance(kw.value, ast.Constant) and str(kw.value.value)
                assert not (named and named.startswith("cuda")), f"{b.id} runs on {named} only: leave device out"


def _page_namespace(page, runs, tmp_path_factory, monkeypatch) -> dict:
    """The namespace after every block of ``page``."""
    return run_to(page, len(blocks(page)), runs, tmp_path_factory, monkeypatch).ns


@_group("README.md")
def test_readme_blocks_made_what_they_promise(runs, tmp_path_factory, monkeypatch):
    ns = _page_namespace("README.md", runs, tmp_path_factory, monkeypatch)
    folder = runs["README.md"].folder
    assert ns["img"].shape == (512, 512, 3) and (folder / "bone.png").exists()  # the viewer's screenshot
    assert ns["sheet"].shape == (16, 32, 32, 4) and ns["img8"].dtype.name == "uint8"
    assert (folder / "orbit.mp4").stat().st_size > 0


@_group("docs/scene.md")
def test_scene_mesh_block_shows_the_mesh(runs, tmp_path_factory, monkeypatch):
    """docs/scene.md's mesh: with ct-skin alone the skin hid the sphere (issue #29 item 12)."""
    ns = _page_namespace("docs/scene.md", runs, tmp_path_factory, monkeypatch)
    image, vol, target = ns["image"], ns["vol"], ns["target"]
    assert image.shape == (512, 512, 4)
    plain = wv.render(vol, "ct-skin", clip_planes=[(vol.center, (0, 1, 0))])
    changed = np.abs(image - plain).max(axis=-1) > 0.1
    red = image[..., 0] - np.maximum(image[..., 1], image[..., 2]) > 0.3
    assert changed.sum() > 500 and (red & changed).sum() > 0.8 * changed.sum(), (changed.sum(), red.sum())
    assert target.n_faces > 0


def test_the_readme_set_up_commands_are_what_ci_runs():
    """The README's render and test commands are .ci/run's, character for character."""
    ci = ROOT / ".ci" / "run"
    if not ci.exists():
        pytest.skip("no .ci/run in this checkout")
    commands = re.findall(r"^```bash\n(.*?)^```", (ROOT / "README.md").read_text(), flags=re.S | re.M)[:2]
    assert commands[0].strip() == "pip install . && warpvol render"
    assert "python -m pytest -n auto --dist loadgroup" in commands[1]
    for command in commands:
        assert command.strip() in ci.read_text().splitlines(), command
