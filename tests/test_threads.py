"""One Renderer shared between threads (issue #16, section 2).

Every frame a thread gets must be exactly the frame a single-threaded renderer gives for the same
camera and transfer function. Before the renderer held a lock, three threads rendering through one
Renderer got frames of another thread's camera (the refilled-in-place ray parameters and the
recorded launch were shared), and a transfer-function swap in one thread gave another thread
frames made of one function's lookup table and the other's skip maps.
"""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

import warpvol as wv

W, H = 20, 16


def scene():
    rng = np.random.default_rng(7)
    z, y, x = np.indices((12, 14, 16))
    data = np.zeros((12, 14, 16), np.float32)
    for _ in range(4):
        c = rng.uniform(0, 1, 3) * data.shape
        data += np.exp(-(((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / 6.0)).astype(np.float32)
    vol = wv.Volume(data, spacing=(0.9, 1.1, 1.3))
    tf_a = wv.TransferFunction([(0, (1, 0.4, 0)), (1.2, (0.1, 0.5, 1))], [(0, 0), (0.2, 0), (1.2, 0.9)])
    # Another opacity threshold too, so the two functions have different skip maps.
    tf_b = wv.TransferFunction([(0, (0, 1, 0.2)), (1.5, (1, 0.1, 0.6))], [(0, 0), (0.6, 0), (1.5, 0.5)])
    return vol, tf_a, tf_b


@pytest.fixture
def fast_switching():
    """Switch threads as often as the interpreter allows, so races show up in a few frames."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(old)


def run_threads(targets):
    errors = []

    def guard(fn):
        def run():
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001  (reported below, in the test's thread)
                errors.append(exc)
        return run

    threads = [threading.Thread(target=guard(fn)) for fn in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not any(t.is_alive() for t in threads), "a rendering thread hung"
    if errors:
        raise errors[0]


def test_threads_rendering_different_cameras_get_their_own_frames(fast_switching):
    vol, tf, _ = scene()
    cams = [[wv.Camera.orbit(vol, azimuth=37 * t + 11 * k, elevation=5 * k) for k in range(6)] for t in range(4)]
    alone = wv.Renderer(vol, tf, device="cpu", width=W, height=H)
    ref = [[alone.render(c) for c in row] for row in cams]
    ref8 = [alone.render_batch(row, pixel="uint8") for row in cams]
    shared = wv.Renderer(vol, tf, device="cpu", width=W, height=H)
    got = {}

    def single(t):
        def run():
            got[t] = [[shared.render(c) for c in cams[t]] for _ in range(8)]
        return run

    def many():
        got["many"] = [list(shared.render_many(cams[2])) for _ in range(8)]

    def batch():
        got["batch"] = [shared.render_batch(cams[3], pixel="uint8") for _ in range(8)]

    run_threads([single(0), single(1), many, batch])
    wrong = 0
    for t, key in ((0, 0), (1, 1), (2, "many")):
        for rep in got[key]:
            wrong += sum(not np.array_equal(img, r) for img, r in zip(rep, ref[t]))
    wrong += sum(not np.array_equal(b, ref8[3]) for b in got["batch"])
    assert wrong == 0, f"{wrong} of {3 * 8 * 6 + 8} frames differ from their single-threaded render"


def test_transfer_function_swaps_never_mix_with_renders_in_another_thread(fast_switching):
    vol, tf_a, tf_b = scene()
    cams = [wv.Camera.orbit(vol, azimuth=a, elevation=20) for a in (0, 70, 140)]
    refs = {}
    for name, tf in (("a", tf_a), ("b", tf_b)):
        alone = wv.Renderer(vol, tf, device="cpu", width=W, height=H)
        refs[name] = [alone.render(c) for c in cams]
        assert alone.render(cams[0], skip="none").tobytes() == refs[name][0].tobytes()
    assert not np.array_equal(refs["a"][0], refs["b"][0])
    shared = wv.Renderer(vol, tf_a, device="cpu", width=W, height=H)
    done = threading.Event()
    frames = []

    def swap():
        k = 0
        while not done.is_set():
            shared.set_transfer_function(tf_b if k % 2 == 0 else tf_a)
            k += 1

    def render(k):
        def run():
            try:
                for _ in range(25):
                    for i, c in enumerate(cams):
                        frames.append((i, shared.render(c)))
            finally:
                done.set()
        return run

    run_threads([swap, render(0), render(1)])
    mixed = sum(not (np.array_equal(img, refs["a"][i]) or np.array_equal(img, refs["b"][i])) for i, img in frames)
    assert len(frames) == 2 * 25 * len(cams)
    assert mixed == 0, f"{mixed} of {len(frames)} frames match neither transfer function"
