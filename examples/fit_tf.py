"""Transfer-function fitting: recover colour and opacity control points from a target render.

    python examples/fit_tf.py [VOLUME] --size 96 80 --device cuda:0

The target is a composite render of the volume (the bundled CT when omitted) with a hidden
transfer function; the fit starts from grey at a constant opacity on the same control points
and follows the exact gradient of warpvol's composite adjoint kernel w.r.t. the colour and
opacity values (Adam, projected onto [0, 1]). Two views (front and side), so the opacity of
each value is seen through different depths. It prints the loss per iteration and writes
target / start / result / |start - target| / |result - target| per view.
"""

import argparse
import time

import numpy as np

import warpvol as wv
from warpvol.dvr_grad import composite_backward, with_values


def hidden_and_start(volume, n_points=6, unit=4.0):
    """The hidden transfer function and the start of the fit: the same control points."""
    lo, hi = volume.value_range
    xs = np.linspace(lo, hi, n_points)
    rng = np.random.default_rng(7)
    colors = rng.uniform(0.1, 0.95, (n_points, 3))
    opacities = np.concatenate([[0.0], np.linspace(0.08, 0.6, n_points - 1)])
    hidden = wv.TransferFunction(list(zip(xs, map(tuple, colors))), list(zip(xs, opacities)),
                                 opacity_unit_distance=unit, name="hidden")
    start = with_values(hidden, colors=np.full((n_points, 3), 0.5), opacities=np.full(n_points, 0.2))
    return hidden, start


def fit(renderer, cameras, targets, tf, iterations, lr=0.05, log=print):
    colors, opac = tf.colors.copy(), tf.opacities.copy()
    params = np.concatenate([colors.ravel(), opac])
    m, v = np.zeros_like(params), np.zeros_like(params)
    b1, b2 = 0.9, 0.99
    losses = []
    for it in range(1, iterations + 1):
        tf_it = with_values(tf, colors=params[:colors.size], opacities=params[colors.size:])
        renderer.set_transfer_function(tf_it)
        loss, grad = 0.0, np.zeros_like(params)
        for cam, target in zip(cameras, targets):
            img = renderer.render(cam)
            diff = img - target
            loss += 0.5 * float(np.mean(diff**2))
            g = composite_backward(renderer, cam, diff / diff.size, wrt="tf", image=img)
            grad += np.concatenate([g["color"].ravel(), g["opacity"]])
        losses.append(loss)
        log(f"iter {it:3d}  loss {loss:.4e}")
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad**2
        step = lr * (m / (1 - b1**it)) / (np.sqrt(v / (1 - b2**it)) + 1e-12)
        params = np.clip(params - step, 0.0, 1.0)
    return with_values(tf, colors=params[:colors.size], opacities=params[colors.size:]), losses


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input", nargs="?", default=None, help="a volume; the bundled CT when omitted")
    ap.add_argument("--size", type=int, nargs=2, default=(64, 56), metavar=("W", "H"), help="image pixels")
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--device", default=None)
    ap.add_argument("--output", default="fit_tf.png")
    ap.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = ap.parse_args(argv)

    volume = wv.load(args.input or wv.sample_path())
    hidden, start = hidden_and_start(volume)
    w, h = args.size
    # The exact path (the one the adjoint differentiates; the table gradient runs on the texture
    # too); one sample per smallest voxel edge is plenty for a fit.
    r = wv.Renderer(volume, hidden, device=args.device, width=w, height=h, interpolation="exact", shade=False,
                    step=float(min(volume.spacing)))
    cams = [wv.Camera.orbit(volume, azimuth=a, elevation=15.0) for a in (0.0, 90.0)]
    targets = [r.render(c) for c in cams]
    r.set_transfer_function(start)
    starts = [r.render(c) for c in cams]

    t0 = time.perf_counter()
    result, losses = fit(r, cams, targets, start, args.iterations)
    dt = time.perf_counter() - t0
    r.set_transfer_function(result)
    finals = [r.render(c) for c in cams]
    print(f"final: loss {losses[-1]:.4e} from {losses[0]:.4e}, {losses[0] / max(losses[-1], 1e-30):.1f}x lower "
          f"({args.iterations} iterations in {dt:.1f} s on {r.device})")
    print(f"opacity: hidden {np.round(hidden.opacities, 3).tolist()}, fitted {np.round(result.opacities, 3).tolist()}")

    rows = []
    for tgt, st, fin in zip(targets, starts, finals):
        tiles = [tgt, st, fin, np.abs(st - tgt), np.abs(fin - tgt)]
        tiles = [np.concatenate([t[..., :3], np.ones(t.shape[:2] + (1,), np.float32)], axis=-1) for t in tiles]
        rows.append(np.concatenate(tiles, axis=1))
    sheet = np.clip(np.concatenate(rows, axis=0), 0.0, 1.0).astype(np.float32)
    path = wv.save_png(args.output, sheet)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(sheet)
    return losses


if __name__ == "__main__":
    main()
