"""The view's annotations: orientation marker (patient axes), scale bar in mm, colour bar.

The numbers come from :mod:`warpvol.scene.annotations` (tested against renders); the page draws them
over the frame with plain HTML, so a frame costs nothing more and a screenshot of the frame alone
stays the data's picture. Sizes are fractions of the view's width, because the frame may be
rendered at fewer pixels than the widget shows (interactive frames, a pixel cap).
"""

from __future__ import annotations

from trame.widgets import html

from ..scene.annotations import axes_triad, color_bar, scale_bar

#: Radius of the orientation marker in CSS pixels.
TRIAD_RADIUS = 32


def camera_state(session) -> dict:
    """The state that follows the camera and the widget's size."""
    w, h = session.size
    bar = scale_bar(session.camera, w, h)
    triad = [dict(label=a.label, dx=round(a.dx, 4), dy=round(a.dy, 4), color=a.color, behind=a.depth > 0)
             for a in axes_triad(session.camera)]
    return dict(triad=triad, scale_fraction=round(bar.pixels / w, 5), scale_label=bar.label)


def tf_state(tf) -> dict:
    """The state that follows the transfer function."""
    bar = color_bar(tf)
    lo, hi = bar["domain"]
    return dict(cbar_color=bar["color"], cbar_opacity=bar["opacity"], cbar_lo=f"{lo:g}", cbar_hi=f"{hi:g}")


def widgets() -> None:
    """The annotations, inside the view's ``position: relative`` box (call in its ``with`` block)."""
    r = TRIAD_RADIUS
    text = "font: 11px sans-serif; color: #ddd; text-shadow: 0 0 2px #000; pointer-events: none;"
    # Orientation marker, bottom left: one bar per axis from the centre, turned to the arm's angle.
    with html.Div(id="triad", style=f"position: absolute; left: 8px; bottom: 20px; width: {2 * r + 16}px; "
                                    f"height: {2 * r + 16}px; pointer-events: none;"):
        html.Div(v_for="a in triad", key="a.label", classes="triad-arm", style=(
            f"{{ position: 'absolute', left: '{r + 8}px', top: '{r + 8}px', height: '2px', "
            f"width: ({r} * Math.hypot(a.dx, a.dy)) + 'px', background: a.color, opacity: a.behind ? 0.45 : 1, "
            "transformOrigin: '0 50%', transform: 'rotate(' + Math.atan2(a.dy, a.dx) + 'rad)' }",))
        html.Div("{{ a.label }}", v_for="a in triad", key="'t' + a.label", classes="triad-label", style=(
            f"{{ position: 'absolute', left: ({r + 4} + {r + 6} * a.dx) + 'px', top: ({r + 1} + {r + 6} * a.dy) + 'px', "
            f"color: a.color, font: 'bold 11px sans-serif', opacity: a.behind ? 0.45 : 1 }}",))
    # Scale bar, bottom right: true at the focal plane (what the view orbits about).
    # Scale bar, bottom right: true at the focal plane (what the view orbits about). The box spans the
    # view's width, so the bar's percentage width is a fraction of the view.
    with html.Div(id="scale-bar", style=f"position: absolute; left: 0; right: 0; bottom: 40px; display: flex; "
                                        f"flex-direction: column; align-items: flex-end; {text}",
                  title="length at the focal plane"):
        html.Div(id="scale-line", style=("{ width: (scale_fraction * 100) + '%', height: '4px', marginRight: '12px', "
                                         "background: '#ddd', border: '1px solid #000' }",))
        html.Span("{{ scale_label }}", id="scale-label", style="margin-right: 12px;")
    # Colour bar, top right: the transfer function's colours over its range, opacity beneath.
    with html.Div(id="color-bar", style=f"position: absolute; right: 12px; top: 12px; width: 160px; {text}"):
        html.Div(style=("{ height: '10px', background: cbar_color, border: '1px solid #000' }",))
        html.Div(style=("{ height: '4px', background: cbar_opacity }",), title="opacity")
        with html.Div(style="display: flex; justify-content: space-between;"):
            html.Span("{{ cbar_lo }}")
            html.Span("{{ cbar_hi }}")
