"""One march loop: a skip mode added as one file (here registered by the test) is lossless in
the DVR, the DRR and both adjoints, because all of them walk the lattice through the same two
skeletons (warpvol/march/kernel.py, warpvol/march/adjoint.py); and no second lattice loop exists."""

import ast
from pathlib import Path

import numpy as np
import pytest
import warp as wp

import warpvol as wv
from warpvol.dvr_grad import composite_backward
from warpvol.march.skipping import BlockMaps, jump_steps, no_context
from warpvol.modes.chebyshev import CHEBYSHEV_MAP
from warpvol.modes.registry import SKIP_MODES, SkipFuncs, SkipMode, register_skip

PKG = Path(wv.__file__).parent


def _half_chebyshev(cfg):
    """A throw-away skip mode: the Chebyshev map, jumping only half as far (still conservative)."""

    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        d = int(maps.map[blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        return jump_steps(p, inv, blk, wp.max(d / 2, 1), maps.block_size)

    return SkipFuncs(no_context, lookup)


@pytest.fixture
def half_chebyshev():
    from warpvol.march import adjoint, kernel

    mode = register_skip(SkipMode("half-chebyshev", _half_chebyshev, BlockMaps, CHEBYSHEV_MAP))
    yield mode.name
    del SKIP_MODES[mode.name]
    for cache in (kernel._KERNELS, adjoint._KERNELS):  # no kernel of a mode that is gone
        for key in [k for k in cache if (k[0] if isinstance(k, tuple) else k).skip == mode.name]:
            del cache[key]


def _sparse(rng, shape=(18, 20, 16)):
    v = np.zeros(shape, np.float32)
    for _ in range(3):
        c = rng.uniform(3, np.asarray(shape) - 3)
        z, y, x = np.indices(shape)
        v += np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / 4.0).astype(np.float32)
    v[v < 0.05] = 0.0  # air: whole empty blocks
    return v


def test_a_new_skip_mode_is_lossless_in_the_dvr_the_drr_and_the_adjoints(device, half_chebyshev):
    rng = np.random.default_rng(31)
    v = _sparse(rng)
    skip = half_chebyshev
    # The DRR: forward, and the pose gradient (which skips as the forward does).
    d = wv.DRR(v * 0.02, units="mu", spacing=(1.1, 0.9, 1.0), step=0.4, block_size=2, device=device)
    cam = wv.DetectorCamera.facing(d.volume.center, sod=60.0, sdd=120.0, height=12, width=14, delx=2.5,
                                   rotation=(0.2, -0.3, 0.1))
    base = d.render(cam, skip="none")
    assert base.max() > 0 and (base == 0).any(), "the scene has rays through matter and rays through air only"
    np.testing.assert_array_equal(d.render(cam, skip=skip), base)
    w = rng.normal(size=base.shape)
    g0 = d.backward(cam, w, skip="none")["pose"]
    np.testing.assert_allclose(d.backward(cam, w, skip=skip)["pose"], g0, rtol=1e-5, atol=1e-9 * np.abs(g0).max())
    # The DVR: a frame, and the composite adjoint's pose gradient.
    vol = wv.Volume(v, spacing=(1.0, 1.1, 0.9))
    tf = wv.TransferFunction([(0, (1, 0.5, 0)), (1, (0.2, 0.4, 1))], [(0, 0), (0.1, 0), (1, 0.8)])
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", width=20, height=16, block_size=2)
    vcam = wv.Camera.orbit(vol, azimuth=40, elevation=25)
    img0 = r.render(vcam, skip="none", stats=True)
    steps0 = r.stats.mean_steps
    img = r.render(vcam, skip=skip, stats=True)
    assert np.abs(img - img0).max() <= 1e-6
    assert r.stats.mean_steps < steps0, "it did skip"
    gi = rng.normal(size=img0.shape)
    p0 = composite_backward(r, vcam, gi, wrt="pose", skip="none")["pose"]
    p1 = composite_backward(r, vcam, gi, wrt="pose", skip=skip)["pose"]
    np.testing.assert_allclose(p1, p0, rtol=1e-4, atol=1e-6 * np.abs(p0).max())


def _while_loops(path: Path) -> list[int]:
    return [n.lineno for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.While)]


@pytest.mark.parametrize("folder", ["drr", "dvr_grad"])
def test_no_second_lattice_loop(folder):
    """The DRR and the gradients march through warpvol/march's skeletons only."""
    loops = {p.name: _while_loops(p) for p in sorted((PKG / folder).glob("*.py"))}
    assert not any(loops.values()), {k: v for k, v in loops.items() if v}
