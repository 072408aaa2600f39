"""The trame page: layout, state ↔ :class:`Session`, error messages, loading another scan.

Every value the browser sends goes through ``Session.update`` / ``nodes_to_tf``; a refusal puts
the message in the page (``state.error``) and puts the control back, and the server keeps
serving with the previous volume and settings.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import time
from pathlib import Path

from trame.app import get_server
from trame.ui.vuetify3 import SinglePageWithDrawerLayout
from trame.widgets import html, rca
from trame.widgets import vuetify3 as v3
from trame.widgets.color_opacity_editor import ColorOpacityEditor

from ..march import BLENDINGS, INTERPOLATIONS, SKIPS
from ..march.registry import BLEND_MODES
from ..transfer import PRESETS
from .access import Access, AccessDenied
from . import overlays, slicepanes
from .messages import CheckedViewAdapter, check_max_size, short_rpc_errors
from .scheduler import FrameScheduler
from .session import Session, encode
from .state import COLORMAPS, LIMITS, histogram, label_state, nodes_to_tf, tf_to_nodes, to_hex

#: The controls (state key == name): Session.control reads each, Session.update sets it.
SETTING_KEYS = ("preset", "cmap", "blending", "isovalue", "shade", "ambient", "diffuse", "specular",
                "specular_power", "step_factor", "interpolation", "skip", "block_size", "crop_x", "crop_y", "crop_z")
_ids = itertools.count()
log = logging.getLogger("warpvol.viewer")


def _over_data(tf, volume):
    """``tf`` as the editor shows it: over the data's value range (a CT preset spans -1024…3071)."""
    lo, hi = volume.value_range
    return tf.adjust_range((lo, hi)) if hi > lo else tf


class ViewerApp:
    """A trame server showing one :class:`Session`.

    Args:
        session: What to show.
        max_size: Cap on the frame's pixel count, as an edge length (``max_size**2`` pixels);
            the image follows the widget's size below it. None: no cap but
            :data:`~warpvol.viewer.messages.MAX_EDGE` per edge.
        access: Who may connect and what the page may open (:class:`~warpvol.viewer.access.Access`);
            a fresh random token, loopback only and no file opening by default.
    """

    def __init__(self, session: Session, max_size: int | None = None, server=None, access: Access | None = None):
        self.session = session
        self.access = access or Access()
        self.server = server or get_server(f"warpvol_viewer_{next(_ids)}", client_type="vue3")
        self.state, self.ctrl = self.server.state, self.server.controller
        self._use_token()
        self._frame_times: list[float] = []
        self._syncing = False
        self.panes = slicepanes.SlicePanes()
        self.scheduler = FrameScheduler(session, on_frame=self._on_frame, on_error=self._on_error,
                                        on_samples=self._on_samples, on_compiling=self._on_compiling)
        self.adapter = CheckedViewAdapter(session, "view", scheduler=self.scheduler)
        self.max_size = max_size
        self._init_state()
        self._bind()
        self.ui = self._layout()
        self.ui.iframe_builder = self._iframe  # Jupyter's iframe carries the token too

    @property
    def max_size(self) -> int | None:
        """Edge of the pixel cap of frames while moving and of the first still frame; the last
        still frame and snapshots are at the widget's full resolution (device pixels)."""
        m = self.session.max_pixels
        return None if m is None else round(m ** 0.5)

    @max_size.setter
    def max_size(self, edge: int | None) -> None:
        check_max_size(edge, "max_size")  # -5 would square to a 25-pixel cap
        self.session.max_pixels = None if edge is None else int(edge) ** 2

    # -- access ----------------------------------------------------------------------------------
    def _use_token(self):
        """Make trame start with this viewer's token, whatever ``sys.argv`` or ``TRAME_ARGS`` say.

        trame reads its options from the command line of whoever imported it (a script's own
        ``--port``, pytest's flags); the viewer's options are its own arguments, so trame gets none
        of them, and its WebSocket secret is the viewer's token."""
        cli = self.server.cli
        parse = cli.parse_known_args

        def parse_known_args(args=None, namespace=None):
            ns, rest = parse([] if args is None else args, namespace)
            ns.authKey, ns.authKeyFile = self.access.token, None
            return ns, rest

        cli.parse_known_args = parse_known_args
        self.ctrl.on_server_bind.add(self._on_bind)

    def _on_bind(self, wslink_server):
        """First of every request's middlewares: the Host, Origin and token checks; and an answer
        to the page's session-manager request (without it, a 405 in the console on every load)."""
        from aiohttp import web  # noqa: PLC0415

        async def session_url(request):
            scheme = "wss" if request.secure else "ws"
            return web.json_response({"sessionURL": f"{scheme}://{request.host}/ws"})

        wslink_server.app.middlewares.insert(0, self.access.middleware(lambda: self.server.port,
                                                                       lambda: self.access))
        short_rpc_errors(wslink_server)  # no tracebacks to the page
        wslink_server.app.router.add_post("/paraview/", session_url)

    def _iframe(self, layout):
        src = (f"{layout.iframe_base_url}:{self.server.port}/index.html?ui={layout.template_name}&reconnect=auto"
               f"&{self.access.query()}")
        return {"id": f"{self.server.name}_{layout._template_name}", "src": src, "style": layout.iframe_style,
                **layout.iframe_attrs}

    # -- state ---------------------------------------------------------------------------------
    def _init_state(self):
        st = self.state
        st.update(dict(error="", info="", loading=False, load_path="", load_progress=0, fps=0.0, render_ms=0.0,
                       allow_open=str(self.access.allow_open or ""),
                       encode_ms=0.0, transport_ms=0.0, tf_ms=0.0, samples=0.0, frame_size="", camera_json="",
                       frames=0, quality_mode="", compiling="", slices=True, **self.panes.reset()))
        cpu = self.session.renderer.device.is_cpu
        st.update(dict(
            trame__title=self._title(),
            lit_blendings=[b for b in BLENDINGS if BLEND_MODES[b].lit],
            interpolation_hint="on the CPU both are float32 trilinear: the same picture" if cpu else
            "texture: the GPU's filter (8-bit weights, fastest); exact: float32 trilinear"))
        self._push_volume_state()

    def _title(self) -> str:
        source = self.session.volume.metadata.get("source")
        return f"warpvol — {Path(source).name}" if source else "warpvol"

    def _push_volume_state(self):
        """State that follows the volume and the transfer function."""
        s, vol = self.session.settings, self.session.volume
        lo, hi = (float(x) for x in vol.value_range)
        shown = _over_data(self.session.tf, vol)
        color, opacity = tf_to_nodes(shown)
        self._syncing = True
        try:
            self.state.update({k: self.session.control(k) for k in SETTING_KEYS})
            self.state.update(label_state(self.session), blendings=list(self.session.blendings))
            self.state.update(dict(color_nodes=color, opacity_nodes=opacity, tf_range=list(shown.domain),
                                   value_range=[lo, hi], background=to_hex(s.background),
                                   crop_range=[round(float(b), 3) for b in vol.bounds],
                                   volume_info=repr(vol), histogram=histogram(vol, shown.domain)))
            self.state.update({**overlays.tf_state(shown), **overlays.camera_state(self.session)})
        finally:
            self._syncing = False

    def _bind(self):
        for key in SETTING_KEYS:
            self.state.change(key)(self._make_setter(key))
        self.state.change("background")(self._make_setter("background"))
        self.state.change("color_nodes", "opacity_nodes")(self._on_nodes)
        self.state.change("labels_visible")(self._on_labels)
        self.state.change("slices")(self._on_slices)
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
            current = self.session.control(key)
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
            lo, hi = (float(x) for x in self.session.volume.value_range)  # not the page's copy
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
        self.state.update(overlays.tf_state(_over_data(self.session.tf, self.session.volume)))
        self.render()

    def _on_labels(self, labels_visible, **_):
        if self._syncing or self.session.labels is None:
            return
        try:
            self.session.show_labels(labels_visible)
            self.state.error = ""
        except (TypeError, ValueError) as exc:
            self._report(str(exc))
            self.state.labels_visible = label_state(self.session)["labels_visible"]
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
            q = t.get("quality", "still")
            # "full quality" only once the frame is at the widget's resolution
            self.state.quality_mode = {"interactive": "interactive", "full": "full quality"}.get(
                q, "full quality" if not self.session.refines() else "preview")
            w, h = t.get("size", (0, 0))
            self.state.frame_size = f"{w}×{h}"
            self.state.frames = self.scheduler.frames_rendered
            self.state.update(overlays.camera_state(self.session))
            self.state.camera_json = json.dumps(dict(position=[round(x, 3) for x in cam.position],
                                                     view_up=[round(x, 4) for x in cam.view_up]))
            if q != "interactive":  # the slice panes follow still frames only
                self._update_slices()

    def _update_slices(self):
        if self.state.slices:  # off: nothing computed
            self.state.update(self.panes.update(self.session) or {})

    def _on_slices(self, slices, **_):
        with self.state:
            self._update_slices() if slices else self.state.update(self.panes.reset())

    def _on_compiling(self, what: str):
        """Before a frame that compiles a kernel or waits for one being built ahead: the page says
        which (``"maximum (first use)"``) and keeps its last frame."""
        if what:
            log.info("compiling %s; Warp caches it on disk for later runs …", what)
        self.state.compiling = what
        self.state.flush()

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
        path = path if isinstance(path, str) else self.state.load_path or ""
        try:
            full = self.access.resolve_open(path)  # off unless --allow-open; only inside that folder
        except AccessDenied as exc:
            self._report(str(exc))
            return
        from ..io import load  # noqa: PLC0415

        shown = full.relative_to(self.access.allow_open)
        with self.state:
            self.state.loading, self.state.error, self.state.info = True, "", f"loading {shown} …"
            self.state.load_progress = 0
        loop = asyncio.get_running_loop()

        def progress(done, total, stage):  # called on the loading thread: hand over to the loop
            loop.call_soon_threadsafe(self._set_progress, round(100 * done / max(total, 1)), f"{stage} {done}/{total}")

        def read():  # an OME-Zarr pyramid streams when level 0 does not fit, as wv.Viewer(path) does
            from ..streaming.dispatch import streamed_or_volume  # noqa: PLC0415

            return streamed_or_volume(load(full, progress=progress), "the viewer's open box")

        try:
            volume = await asyncio.to_thread(read)
            await asyncio.to_thread(self.session.swap_volume, volume)
        except Exception as exc:  # noqa: BLE001  (any failure: message, keep the old volume)
            log.warning("could not open %s: %s: %s", full, type(exc).__name__, exc)  # the page gets no file text
            with self.state:
                self.state.loading, self.state.info = False, ""
                self._report(self.access.page_message(full, exc))
            return
        with self.state:
            self.state.loading = False
            self.state.info = f"loaded {shown}"
            self.state.trame__title = self._title()
            self._push_volume_state()
        self.render()

    def _set_progress(self, percent, text):
        with self.state:
            self.state.load_progress, self.state.info = percent, text

    # -- layout --------------------------------------------------------------------------------
    def _layout(self):
        with SinglePageWithDrawerLayout(self.server, full_height=True) as layout:
            layout.title.set_text(self._title())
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
                with html.Div(style=("{ position: 'relative', width: '100%', height: slices ? "
                                     f"'calc(100vh - {slicepanes.MAX_EDGE + 90}px)' : 'calc(100vh - 64px)' }}",)):
                    v3.VAlert(v_if="error", text=("error",), type="error", closable=True, density="compact",
                              id="error", style="position: absolute; z-index: 10; left: 8px; right: 8px; top: 8px;",
                              click_close="error = ''")
                    # A frame that compiles kernels first: the last frame stays, and the page says why.
                    v3.VChip("compiling {{ compiling }} …",
                             v_if="compiling", id="compiling", color="primary", variant="elevated",
                             prepend_icon="mdi-cog-sync",
                             style="position: absolute; z-index: 11; right: 8px; bottom: 8px;")
                    with html.Div(tabindex="0", id="view", __events=["keydown"],
                                  keydown="($event.key === 'r' || $event.key === 'R') && trigger('reset_camera')",
                                  style="width: 100%; height: 100%; outline: none;"):
                        area = rca.RemoteControlledArea(name="view", display="image", monitor=10,
                                                        image_style=("{ width: '100%', height: '100%' }",),
                                                        stats="transport_ms = Math.max(0, Date.now() - $event.st)")
                        area.set_drop_frames_pending_network_limit(2)  # never let frames queue up on the socket
                    overlays.widgets()
                    html.Pre("{{ camera_json }}", id="camera", style="position: absolute; bottom: 0; left: 4px; "
                             "margin: 0; font-size: 10px; color: #888; pointer-events: none;")
                slicepanes.widgets()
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
            v3.VSelect(v_if="label_items.length", label="labels shown", v_model=("labels_visible",),
                       items=("label_items",), multiple=True, chips=True, closable_chips=True, density="compact",
                       id="labels_shown", classes="labels-shown")
            v3.VSelect(label="blending", v_model=("blending",), items=("blendings", list(BLENDINGS)),
                       density="compact", id="blending")
            v3.VSlider(v_if="blending === 'isosurface'", label=("'isovalue ' + Number(isovalue).toFixed(1)",),
                       v_model=("isovalue",), min=("value_range[0]",), max=("value_range[1]",), **slider)
            lit = "lit_blendings.includes(blending)"  # shading means nothing to the projections
            v3.VSwitch(label=(f"{lit} ? 'shading' : 'shading (not used by ' + blending + ')'",), v_model=("shade",),
                       disabled=(f"!{lit}",), density="compact", hide_details=True, id="shade")
            for key in ("ambient", "diffuse", "specular", "specular_power"):
                lo, hi = LIMITS[key]
                digits = 0 if key == "specular_power" else 2
                v3.VSlider(label=(f"'{key.replace('_', ' ')} ' + Number({key}).toFixed({digits})",), v_model=(key,),
                           min=lo, max=hi, step=1 if key == "specular_power" else 0.01,
                           disabled=(f"!shade || !{lit}",), **slider)
            v3.VSlider(label=("'step ' + Number(step_factor).toFixed(2) + ' voxels'",), v_model=("step_factor",),
                       min=LIMITS["step_factor"][0], max=LIMITS["step_factor"][1], step=0.05, **slider)
            v3.VSelect(label="skip", v_model=("skip",), items=("skips", ["auto", *SKIPS]), density="compact")
            v3.VSlider(label=("'block size ' + block_size",), v_model=("block_size",), min=2, max=16, step=1,
                       **slider)
            # Crop box: one range per world axis (mm); the whole range is no crop (no clipping compiled in).
            for i, axis in enumerate("xyz"):
                with html.Div(id=f"crop-{axis}"):  # Vuetify gives a range slider's inputs ids of their own
                    v3.VRangeSlider(label=f"crop {axis}", v_model=(f"crop_{axis}",), min=(f"crop_range[{2 * i}]",),
                                    max=(f"crop_range[{2 * i + 1}]",), step=0.5, **slider)
            v3.VSwitch(label="slices", v_model=("slices",), density="compact", hide_details=True, id="slices",
                       title="axial, coronal and sagittal slices through the focal point, below the view")
            v3.VSelect(label="interpolation", v_model=("interpolation",), items=("interps", list(INTERPOLATIONS)),
                       density="compact", hint=("interpolation_hint",), persistent_hint=True, id="interpolation")
            with html.Div(classes="d-flex align-center my-2"):
                html.Span("background", classes="mr-2")
                html.Input(type="color", v_model=("background",))
            v3.VDivider(classes="my-2")
            # Only with --allow-open FOLDER: the server opens scans under that folder alone.
            with html.Div(v_if="allow_open"):
                v3.VTextField(label=("'open a scan under ' + allow_open",), v_model=("load_path",),
                              density="compact", hide_details=True, id="load-path",
                              __events=[("keydown_enter", "keydown.enter")],
                              keydown_enter="trigger('load_path', [load_path])")
                v3.VBtn("open", click="trigger('load_path', [load_path])", disabled=("loading",), block=True,
                        classes="mt-1", id="load-btn")
            # Determinate while DICOM files are read (load reports each file), indeterminate otherwise.
            v3.VProgressLinear(v_show="loading", model_value=("load_progress",),
                               indeterminate=("!load_progress",), color="primary", classes="mt-1", id="progress")
            html.Div("{{ info }}", classes="text-caption")
            html.Div("{{ volume_info }}", classes="text-caption", style="word-break: break-all;")
