"""Streaming as a volume source (issue #31 item 2): one Renderer class over two sources, the
stream chosen through the source registry, and no import of the streaming package by the core."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import warpvol as wv
from warpvol.resources import InCoreSource

TF = wv.TransferFunction.from_pyvista("viridis", clim=(100.0, 1000.0), opacity=[0.0, 0.3, 0.8])
ROOT = Path(wv.__file__).parent


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    pytest.importorskip("zarr")
    pytest.importorskip("tensorstore")
    z, y, x = np.indices((16, 16, 16))
    vol = wv.Volume((1000 * np.exp(-((z - 7.5) ** 2 + (y - 7.5) ** 2 + (x - 7.5) ** 2) / 30.0)).astype(np.uint16))
    return vol, wv.save_ome_zarr(vol, tmp_path_factory.mktemp("src") / "v.ome.zarr", chunks=8, progress=False)


def test_a_streamed_renderer_is_a_renderer_over_a_brick_stream(scene):
    from warpvol.streaming.source import BrickStream

    vol, path = scene
    r = wv.Renderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="8 MiB")
    assert type(r) is wv.Renderer and isinstance(r, wv.StreamingRenderer)
    assert isinstance(r.source, BrickStream) and r.progressive
    assert r.settings.interpolation == "exact"  # the stream's default when no settings are given
    with pytest.raises(AttributeError, match=r"keeps bricks in its pool \(\.pool\), not a whole-volume texture"):
        r.texture
    r.close()
    made = wv.StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", workers=2)  # streams though it fits
    assert type(made) is wv.Renderer and isinstance(made.source, BrickStream) and made.loader is made.source.loader
    made.close()
    core = wv.Renderer(vol, TF, device="cpu")
    assert type(core) is wv.Renderer and isinstance(core.source, InCoreSource)
    assert not isinstance(core, wv.StreamingRenderer) and not core.progressive and not core.refining
    with pytest.raises(AttributeError, match="has no attribute 'pool'"):
        core.pool
    assert "__new__" not in vars(wv.Renderer)  # the class is not switched when it is made


def test_geometry_arguments_are_refused_for_a_streamed_renderer(scene):
    _, path = scene
    with pytest.raises(ValueError, match="spacing cannot be given with a multiscale volume"):
        wv.Renderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="8 MiB", spacing=(1, 1, 1))


def _warpvol_imports(path: Path) -> set[str]:
    """Every warpvol module ``path`` imports, at module level or inside functions."""
    mod = ".".join(path.relative_to(ROOT.parent).with_suffix("").parts)
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = mod.split(".")[: len(mod.split(".")) - node.level] if node.level else []
            name = ".".join(base + ([node.module] if node.module else []))
            out.update({name} | {f"{name}.{a.name}" for a in node.names})
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {n for n in out if n.startswith("warpvol")}


@pytest.mark.parametrize("name", ["renderer", "resources", "sources", "support", "pipeline", "viewer/frames"])
def test_the_core_imports_no_streaming_code(name):
    assert not {n for n in _warpvol_imports(ROOT / f"{name}.py") if n.startswith("warpvol.streaming")}


def test_the_viewer_asks_the_renderer_not_hasattr():
    assert "hasattr" not in (ROOT / "viewer" / "frames.py").read_text()
