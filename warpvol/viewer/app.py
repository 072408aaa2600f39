"""The trame page: layout, state ↔ :class:`Session`, error messages, loading another scan.

Every value the browser sends goes through ``Session.update`` / ``nodes_to_tf``; a refusal puts
the message in the page (``state.error``) and puts the control back, and the server keeps
serving with the previous volume and settings.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import time

from trame.app import get_server
from trame.ui.vuetify3 import SinglePageWithDrawerLayout
from trame.widgets import html, rca
from trame.widgets import vuetify3 as v3
from trame.widgets.color_opacity_editor import ColorOpacityEditor
from trame_rca.utils import RcaViewAdapter

from ..march import BLENDINGS, INTERPOLATIONS, SKIPS
from ..transfer import PRESETS
from .session import FrameScheduler, Session, encode
from .state import COLORMAPS, LIMITS, nodes_to_tf, tf_to_nodes, to_hex

#: Controls that map 1:1 onto ViewSettings fields (state key == field name).
SETTING_KEYS = ("preset", "cmap", "blending", "isovalue", "shade", "ambient", "diffuse", "specular",
                "specular_power", "step_factor", "interpolation", "skip", "block_size")
_ids = itertools.count()


def _histogram(volume, domain, bins: int = 128) -> list:
    """Log-scaled voxel counts over the transfer-function domain, [[value, 0..1], ...] for the editor."""
    import numpy as np  # noqa: PLC0415

    data = volume.data[::2, ::2, ::2] if volume.data.size > 2**24 else volume.data  # a sample is plenty
    counts, edges = np.histogram(data, bins=bins, range=domain)
    h = np.log1p(counts.astype(np.float64))
    h /= max(h.max(), 1e-12)
    return [[float(0.5 * (a + b)), float(c)] for a, b, c in zip(edges[:-1], edges[1:], h)]


def _over_data(tf, volume):
    """``tf`` as the editor shows it: over the data's value range (a CT preset spans -1024…3071)."""
    lo, hi = volume.value_range
    return tf.adjust_range((lo, hi)) if hi > lo else tf


class ViewerApp:
    """A trame server showing one :class:`Session`.

    Args:
        session: What to show.
        max_size: Cap on the frame's pixel count, as an edge length (``max_size**2`` pixels);
            the image follows the widget's size below it. None: no cap.
    """

    def __init__(self, session: Session, max_size: int | None = None, server=None):
        self.session = session
        self.server = server or get_server(f"warpvol_viewer_{next(_ids)}", client_type="vue3")
        self.state, self.ctrl = self.server.state, self.server.controller
        self._frame_times: list[float] = []
        self._syncing = False
        self.scheduler = FrameScheduler(session, on_frame=self._on_frame, on_error=self._on_error,
                                        on_samples=self._on_samples)
        self.adapter = RcaViewAdapter(session, "view", scheduler=self.scheduler)
        if max_size:
            self.adapter.max_pixel_count = int(max_size) ** 2
        self._init_state()
        self._bind()
        self.ui = self._layout()

    # -- state ---------------------------------------------------------------------------------
    def _init_state(self):
        st = self.state
        st.update(dict(error="", info="", loading=False, load_path="", load_progress=0, fps=0.0, render_ms=0.0,
                       encode_ms=0.0, transport_ms=0.0, tf_ms=0.0, samples=0.0, frame_size="", camera_json="",
                       frames=0, quality_mode=""))
        self._push_volume_state()

    def _push_volume_state(self):
        """State that follows the volume and the transfer function."""
        s, vol = self.session.settings, self.session.volume
        lo, hi = (float(x) for x in vol.value_range)
        shown = _over_data(self.session.tf, vol)
        color, opacity = tf_to_nodes(shown)
        self._syncing = True
        try:
            self.state.update({k: getattr(s, k) for k in SETTING_KEYS})
            self.state.update(dict(color_nodes=color, opacity_nodes=opacity, tf_range=list(shown.domain),
                                   value_range=[lo, hi], background=to_hex(s.background),
                                   volume_info=repr(vol), histogram=_histogram(vol, shown.domain)))
        finally:
            self._syncing = False

    def _bind(self):
        for key in SETTING_KEYS:
            self.state.change(key)(self._make_setter(key))
        self.state.change("background")(self._make_setter("background"))
        self.state.change("color_nodes", "opacity_nodes")(self._on_nodes)
        self.ctrl.trigger("reset_camera")(self.reset_camera)
        self.ctrl.trigger("snapshot_png")(self._snapshot_png)
        self.ctrl.trigger("load_path")(self._load)
        self.ctrl.on_server_ready.add(self._on_ready)

    def _on_ready(self, **_):
        self.server.controller.rc_area_register(self.adapter)

    def _make_setter(self, key):
        def on_change(**kwargs):
            if self._syncing:
                return
            value = kwargs[key]
            current = getattr(self.session.settings, key)
            if value == (to_hex(current) if key == "background" else current):
                return  # our own echo (e.g. after a preset change): nothing to do
            try:
                self._check_range(key, value)
                self.session.update(**{key: value})
            except (ValueError, TypeError) as exc:
                self._report(str(exc))
                self._syncing = True
                try:  # put the control back to what is in force
                    self.state[key] = to_hex(current) if key == "background" else current
                finally:
                    self._syncing = False
                return
            if key in ("preset", "cmap", "blending"):  # blending: isosurface turns the shading switch on
                self._push_volume_state()
            self.render()
        return on_change

    def _check_range(self, key, value):
        if key == "isovalue" and value is not None:
            lo, hi = self.state.value_range
            v = float(value)
            if not lo <= v <= hi:
                raise ValueError(f"isovalue must lie in the data range [{lo:g}, {hi:g}], got {v:g}")

    def _on_nodes(self, color_nodes, opacity_nodes, **_):
        if self._syncing or [color_nodes, opacity_nodes] == list(tf_to_nodes(_over_data(self.session.tf,
                                                                                          self.session.volume))):
            return  # unchanged, e.g. the state we pushed after a preset change
        try:
            tf = nodes_to_tf(color_nodes, opacity_nodes, opacity_unit_distance=self.session.tf.opacity_unit_distance,
                             name=self.session.tf.name)
            self.session.set_tf(tf)
        except (ValueError, TypeError) as exc:
            self._report(f"transfer function refused: {exc}")
            self._push_volume_state()
            return
        self.render()

    def _report(self, message: str):
        self.state.error = message

    # -- frames --------------------------------------------------------------------------------
    def render(self):
        self.adapter.schedule_render()

    def _on_frame(self, t: dict):
        now = time.perf_counter()
        self._frame_times = [x for x in self._frame_times if now - x < 2.0] + [now]
        span = self._frame_times[-1] - self._frame_times[0]
        cam = self.session.camera
        with self.state:
            self.state.fps = round((len(self._frame_times) - 1) / span, 1) if span > 0 else 0.0
            self.state.render_ms = round(t.get("render_ms", 0.0), 1)
            self.state.encode_ms = round(t.get("encode_ms", 0.0), 1)
            self.state.tf_ms = round(t.get("tf_ms") or 0.0, 2)
            self.state.quality_mode = "interactive" if t.get("interactive") else "full quality"
            w, h = self.session.frame_settings(bool(t.get("interactive")))["width"], \
                self.session.frame_settings(bool(t.get("interactive")))["height"]
            self.state.frame_size = f"{w}×{h}"
            self.state.frames = self.scheduler.frames_rendered
            self.state.camera_json = json.dumps(dict(position=[round(x, 3) for x in cam.position],
                                                     view_up=[round(x, 4) for x in cam.view_up]))

    def _on_samples(self, n: float):
        self.state.samples = round(n, 1)
        self.state.flush()

    def _on_error(self, exc: Exception):
        self._report(f"render failed: {exc}")
        self.state.flush()

    def reset_camera(self):
        self.session.reset_camera()
        self.render()

    def _snapshot_png(self):
        png, _ = encode(self.session.screenshot(), interactive=False, still_format="png")
        return self.server.protocol.addAttachment(png)

    async def _load(self, path=None):
        path = (path if isinstance(path, str) else self.state.load_path or "").strip()
        if not path:
            self._report("type a DICOM folder or volume file path on the server first")
            return
        from ..io import load  # noqa: PLC0415

        with self.state:
            self.state.loading, self.state.error, self.state.info = True, "", f"loading {path} …"
            self.state.load_progress = 0
        loop = asyncio.get_running_loop()

        def progress(done, total, stage):  # called on the loading thread: hand over to the loop
            loop.call_soon_threadsafe(self._set_progress, round(100 * done / max(total, 1)), f"{stage} {done}/{total}")

        try:
            volume = await asyncio.to_thread(load, path, progress=progress)
            await asyncio.to_thread(self.session.swap_volume, volume)
        except Exception as exc:  # noqa: BLE001  (any failure: message, keep the old volume)
            with self.state:
                self.state.loading, self.state.info = False, ""
                self._report(f"could not open {path}: {exc}")
            return
        with self.state:
            self.state.loading = False
            self.state.info = f"loaded {path}"
            self._push_volume_state()
        self.render()

    def _set_progress(self, percent, text):
        with self.state:
            self.state.load_progress, self.state.info = percent, text

    # -- layout --------------------------------------------------------------------------------
    def _layout(self):
        with SinglePageWithDrawerLayout(self.server, full_height=True) as layout:
            layout.title.set_text("warpvol")
            layout.footer.hide()  # the view takes the whole height below the app bar
            with layout.toolbar:
                v3.VSpacer()
                html.Div("{{ fps }} fps · render {{ render_ms }} ms · encode {{ encode_ms }} ms · transport "
                         "{{ transport_ms }} ms · {{ samples }} samples/ray · {{ frame_size }} {{ quality_mode }}",
                         classes="text-caption mx-2", id="readout")
                v3.VBtn(icon="mdi-camera-retake", click="trigger('reset_camera')", title="reset view (r)",
                        id="reset")
                v3.VBtn(icon="mdi-content-save", title="snapshot to PNG", id="snapshot",
                        click="utils.download('warpvol.png', trigger('snapshot_png'), 'image/png')")
            with layout.drawer as drawer:
                drawer.width = 340
                self._controls()
            with layout.content:
                with html.Div(style="position: relative; width: 100%; height: calc(100vh - 64px);"):
                    v3.VAlert(v_if="error", text=("error",), type="error", closable=True, density="compact",
                              id="error", style="position: absolute; z-index: 10; left: 8px; right: 8px; top: 8px;",
                              click_close="error = ''")
                    with html.Div(tabindex="0", id="view", __events=["keydown"],
                                  keydown="($event.key === 'r' || $event.key === 'R') && trigger('reset_camera')",
                                  style="width: 100%; height: 100%; outline: none;"):
                        area = rca.RemoteControlledArea(name="view", display="image", monitor=10,
                                                        image_style=("{ width: '100%', height: '100%' }",),
                                                        stats="transport_ms = Math.max(0, Date.now() - $event.st)")
                        area.set_drop_frames_pending_network_limit(2)  # never let frames queue up on the socket
                    html.Pre("{{ camera_json }}", id="camera", style="position: absolute; bottom: 0; left: 4px; "
                             "margin: 0; font-size: 10px; color: #888; pointer-events: none;")
        return layout

    def _controls(self):
        slider = dict(density="compact", hide_details=True, thumb_label=True)
        with v3.VCardText():
            v3.VSelect(label="preset", v_model=("preset",), items=("presets", list(PRESETS)), density="compact",
                       id="preset")
            ColorOpacityEditor(colorNodes=("color_nodes",), opacityNodes=("opacity_nodes",),
                               scalar_range=("tf_range",), histograms=("histogram",), histograms_range=("[0, 1]",),
                               show_histograms=True, update_colorNodes="color_nodes = $event",
                               update_opacityNodes="opacity_nodes = $event", style="height: 160px;",
                               id="tf-editor")
            html.Div("double-click: add point · drag: move · right-click: remove", classes="text-caption")
            v3.VSelect(label="colour map", v_model=("cmap",), items=("cmaps", list(COLORMAPS)), density="compact")
            v3.VSelect(label="blending", v_model=("blending",), items=("blendings", list(BLENDINGS)),
                       density="compact", id="blending")
            v3.VSlider(v_if="blending === 'isosurface'", label="isovalue",
                       v_model=("isovalue",), min=("value_range[0]",), max=("value_range[1]",), **slider)
            v3.VSwitch(label="shading", v_model=("shade",), density="compact", hide_details=True)
            for key in ("ambient", "diffuse", "specular", "specular_power"):
                lo, hi = LIMITS[key]
                v3.VSlider(label=key.replace("_", " "), v_model=(key,), min=lo, max=hi,
                           step=1 if key == "specular_power" else 0.01, disabled=("!shade",), **slider)
            v3.VSlider(label="step (voxels)", v_model=("step_factor",), min=LIMITS["step_factor"][0],
                       max=LIMITS["step_factor"][1], step=0.05, **slider)
            v3.VSelect(label="skip", v_model=("skip",), items=("skips", ["auto", *SKIPS]), density="compact")
            v3.VSlider(label="block size", v_model=("block_size",), min=2, max=16, step=1, **slider)
            v3.VSelect(label="interpolation", v_model=("interpolation",), items=("interps", list(INTERPOLATIONS)),
                       density="compact")
            with html.Div(classes="d-flex align-center my-2"):
                html.Span("background", classes="mr-2")
                html.Input(type="color", v_model=("background",))
            v3.VDivider(classes="my-2")
            v3.VTextField(label="open DICOM folder or file (path on the server)", v_model=("load_path",),
                          density="compact", hide_details=True, id="load-path",
                          __events=[("keydown_enter", "keydown.enter")], keydown_enter="trigger('load_path', [load_path])")
            v3.VBtn("open", click="trigger('load_path', [load_path])", disabled=("loading",), block=True, classes="mt-1",
                    id="load-btn")
            # Determinate while DICOM files are read (load reports each file), indeterminate otherwise.
            v3.VProgressLinear(v_show="loading", model_value=("load_progress",),
                               indeterminate=("!load_progress",), color="primary", classes="mt-1", id="progress")
            html.Div("{{ info }}", classes="text-caption")
            html.Div("{{ volume_info }}", classes="text-caption", style="word-break: break-all;")
