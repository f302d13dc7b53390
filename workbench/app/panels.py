"""The viewer's GUI panels: controls in, text, plots and images out.

:class:`Panels` builds the GUI and has one ``show_*`` method per thing the
viewer's jobs display. It knows the viewer only through :class:`Controls`
(the requests a control can make), so this module does not import
:mod:`.viewer`. Control callbacks only make requests; they never compute.

Number fields of the model are text fields checked on the server by the scene
file's own rules (:func:`~.session.validate_model_fields`) once the text has
settled (:data:`SETTLE_S` after the last keystroke): a bad value shows the
loader's message and the model keeps the last good value; the field is set
back to it when it stays bad for :data:`REVERT_AFTER_S`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import viser
import viser.uplot

from ..capture import SourceStats
from ..errors import SceneError
from ..scene import SURFACES
from . import figures, state
from .images import ImageSlot
from .session import (
    MATCH_VALUE_HELP,
    CaptureView,
    ModelSettings,
    PoseView,
    Session,
    metric_choices,
    validate_model_fields,
)

__all__ = ["Panels", "Controls", "SETTLE_S", "REVERT_AFTER_S"]

#: a model field's text is checked (and applied) this long after its last keystroke
SETTLE_S = 0.6

#: a model field that stays invalid this long is set back to its last good value
REVERT_AFTER_S = 2.5


class Controls(Protocol):
    """What the panels ask of the viewer."""

    def request_pose(self) -> None: ...

    def request_model(self) -> None: ...

    def request_repaint(self) -> None: ...

    def request_export(self, client: viser.ClientHandle | None) -> None: ...

    def set_device_mode(self, on: bool) -> None: ...

    def set_source(self, **changes: float) -> None: ...

    def replay_control(self, *, paused: bool | None = None, step: bool = False,
                       speed: float | None = None, seek: int | None = None) -> None: ...

    def report(self, key: str, error: str | None) -> None: ...


def _fmt(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in np.asarray(v).reshape(-1)) + ")"


class Panels:
    """The GUI of one viewer."""

    def __init__(self, server: viser.ViserServer, session: Session, controls: Controls, *,
                 source_kind: str, emulator_temperature_c: float = 20.0,
                 model_extra: Callable[[Any], None] | None = None) -> None:
        self.controls = controls
        self.session = session
        gui = server.gui
        self.gui = gui
        self.source_kind = source_kind
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.g_error = gui.add_markdown("", visible=False)
        self.g_status = gui.add_markdown("**status:** waiting for a capture")
        self.g_match = gui.add_markdown("match value: -")
        n = 2
        self.g_plot = gui.add_uplot(
            (np.zeros(n), np.zeros(n), np.zeros(n)),
            (viser.uplot.Series(label="d (m)"),
             viser.uplot.Series(label="measured", stroke="#444444", width=1.5),
             viser.uplot.Series(label="predicted", stroke="#d62728", width=1.5)),
            title="signature (compensated envelope, unit RMS) over path length d (m)",
            scales={"x": viser.uplot.Scale(time=False, auto=True)},
            aspect=1.6)
        self._errors: dict[str, str] = {}
        self._err_lock = threading.Lock()
        tabs = gui.add_tab_group()
        self.g_tabs = tabs  # other layers add their own tabs (app/orientation.py)
        with tabs.add_tab("Receiver"):
            self.g_pose = gui.add_markdown("")
            self.g_arrivals = gui.add_markdown("")
        with tabs.add_tab("Match map"):
            self.g_capture = gui.add_markdown("no capture yet")
            self.g_scale = gui.add_dropdown("colour scale", state.SCALES,
                                            initial_value=state.SCALES[0])
            self.g_scale.on_update(lambda _e: controls.request_repaint())
            self.g_heatmap = gui.add_image(np.full((330, 400, 3), 150, np.uint8),
                                           label="match over (theta, phi)", format="png")
            self.heatmap = ImageSlot(self.g_heatmap)  # sent only when its pixels change
            self.g_legend_text = gui.add_markdown("")
            self.g_export = gui.add_button("export figures (PNG)")
            self.g_export.on_click(lambda e: controls.request_export(e.client))
            self.g_export_status = gui.add_markdown("")
        with tabs.add_tab("Source"):
            self.g_source_kind = gui.add_markdown(f"**source:** {source_kind}")
            self._build_source_panel(emulator_temperature_c)
            self.g_stats = gui.add_markdown("")
        with tabs.add_tab("Model"):
            s = session.settings
            self._good: dict[str, float] = {"temperature": s.temperature_c,
                                            "humidity": s.humidity_pct}
            self._timers: dict[str, threading.Timer] = {}
            self.g_temp = gui.add_text("air temperature (C)", f"{s.temperature_c:g}",
                                       hint="-50 to 60, as in a scene file")
            self.g_hum = gui.add_text("humidity (%)", f"{s.humidity_pct:g}",
                                      hint="0 to 100, as in a scene file")
            self.g_gammas = [gui.add_slider(f"Gamma {name}", min=0.0, max=1.0, step=0.01,
                                            initial_value=float(g))
                             for name, g in zip(SURFACES, s.gammas, strict=True)]
            choices = metric_choices(session.options)
            self.g_metric = gui.add_dropdown("metric", choices, initial_value=choices[0])
            step = s.grid_step_rad if s.grid_step_rad is not None else 0.017
            self.g_grid = gui.add_slider("grid step (deg)", min=0.25, max=5.0, step=0.05,
                                         initial_value=round(math.degrees(step), 2))
            win = s.window_m if s.window_m is not None else (0.0, 10.0)
            self.g_window_auto = gui.add_checkbox("automatic window", s.window_m is None)
            self.g_window = gui.add_multi_slider("window (m)", min=0.0, max=15.0, step=0.1,
                                                 initial_value=(float(win[0]), float(win[1])))
            self.g_model_status = gui.add_markdown("")
            if model_extra is not None:  # e.g. the room refinement (app/calibration.py)
                model_extra(gui)

            self.g_temp.on_update(lambda _e: self._field_changed("temperature", self.g_temp))
            self.g_hum.on_update(lambda _e: self._field_changed("humidity", self.g_hum))
            model_inputs: list[Any] = [*self.g_gammas, self.g_metric, self.g_grid,
                                       self.g_window, self.g_window_auto]
            for h in model_inputs:
                h.on_update(lambda _e: controls.request_model())
        with tabs.add_tab("Display"):
            self.g_max_d = gui.add_slider("max path length (m)", min=1.0, max=15.0, step=0.5,
                                          initial_value=10.0)
            self.g_max_order = gui.add_slider("max reflection order", min=0, max=8, step=1,
                                              initial_value=3)
            self.g_n_paths = gui.add_slider("paths drawn (strongest)", min=0, max=30, step=1,
                                            initial_value=6)
            self.g_legend_orders = gui.add_markdown(
                "image sources: colour = reflection order (orange 1, yellow 2, green 3, "
                "blue 4, purple 5, grey more; the base station is the grey box, order 0); "
                "size = amplitude (4 classes over 40 dB)")
            for h in (self.g_max_d, self.g_max_order, self.g_n_paths):
                h.on_update(lambda _e: controls.request_pose())
        self.show_model_status()

    # ------------------------------------------------------------------ source panel

    def _build_source_panel(self, emulator_temperature_c: float) -> None:
        c, gui = self.controls, self.gui
        if self.source_kind == "emulator":
            self.g_device_mode = gui.add_checkbox("drag the emulated device", False,
                                                  hint="off: the gizmo moves the receiver "
                                                       "(the model); on: it moves the "
                                                       "emulated device (the truth)")
            self.g_device_mode.on_update(
                lambda _e: c.set_device_mode(bool(self.g_device_mode.value)))
            self.g_snr = gui.add_slider("emulator SNR (dB)", min=0.0, max=60.0, step=1.0,
                                        initial_value=30.0)
            self.g_snr.on_update(lambda _e: c.set_source(snr_db=float(self.g_snr.value)))
            self.g_emu_temp = gui.add_slider("emulated room temperature (C)", min=-50.0,
                                             max=60.0, step=0.5,
                                             initial_value=float(emulator_temperature_c))
            self.g_emu_temp.on_update(
                lambda _e: c.set_source(temperature_c=float(self.g_emu_temp.value)))
            gui.add_markdown("the red box is the emulated device: tick the box above and "
                             "drag its gizmo to move it")
        elif self.source_kind == "replay":
            self.g_play = gui.add_button_group("replay", ("play", "pause", "step"))
            self.g_play.on_click(lambda e: c.replay_control(
                paused=e.target.value == "pause" or e.target.value == "step",
                step=e.target.value == "step"))
            self.g_speed = gui.add_slider("speed (x 10 Hz)", min=0.1, max=5.0, step=0.1,
                                          initial_value=1.0)
            self.g_speed.on_update(lambda _e: c.replay_control(speed=float(self.g_speed.value)))
            self.g_seek = gui.add_number("seek to seq", 0, min=0, step=1)
            self.g_seek_go = gui.add_button("seek")
            self.g_seek_go.on_click(lambda _e: c.replay_control(seek=int(self.g_seek.value)))

    # ------------------------------------------------------------------ model fields

    def _field_changed(self, name: str, handle: viser.GuiTextHandle) -> None:
        # every keystroke comes here: the value is checked once it has settled, so
        # typing "-100" or "35" does not apply -1 or 3 on the way
        self._restart(name, SETTLE_S, self._commit, name, handle, str(handle.value))

    def _restart(self, name: str, delay: float, fn: Callable[..., None], *args: Any) -> None:
        with self._err_lock:
            old = self._timers.pop(name, None)
            if old is not None:
                old.cancel()
            timer = threading.Timer(delay, fn, args)
            timer.daemon = True
            self._timers[name] = timer
            timer.start()

    def _commit(self, name: str, handle: viser.GuiTextHandle, text: str) -> None:
        if str(handle.value) != text:  # typed on meanwhile
            return
        fields: dict[str, Any] = {"temperature_c": self._good["temperature"],
                                  "humidity_pct": self._good["humidity"]}
        fields["temperature_c" if name == "temperature" else "humidity_pct"] = text
        try:
            t, h, _ = validate_model_fields(self.session.base_scene, gammas=self.gammas(),
                                            **fields)
        except SceneError as exc:
            good = self._good[name]
            self.controls.report(f"model {name}",
                                 f"{exc} - not applied; the model keeps {good:g}")
            self._restart(name, REVERT_AFTER_S, self._revert, name, handle, text)
            return
        self._good[name] = t if name == "temperature" else h
        self.controls.report(f"model {name}", None)
        self.controls.request_model()

    def _revert(self, name: str, handle: viser.GuiTextHandle, text: str) -> None:
        if str(handle.value) == text:  # still the bad text: show the value in use
            handle.value = f"{self._good[name]:g}"  # type: ignore[misc]

    def gammas(self) -> tuple[float, ...]:
        return tuple(float(g.value) for g in self.g_gammas)

    # ------------------------------------------------------------------ readers

    def display_limits(self) -> tuple[float, int, int]:
        return float(self.g_max_d.value), int(self.g_max_order.value), int(self.g_n_paths.value)

    def colour_scale(self) -> str:
        return str(self.g_scale.value)

    def model_settings(self) -> ModelSettings:
        """The settings in force: the last good air values and the controls' values."""
        gam = self.gammas()
        win = tuple(float(x) for x in self.g_window.value)
        return ModelSettings(
            temperature_c=self._good["temperature"], humidity_pct=self._good["humidity"],
            gammas=gam,  # type: ignore[arg-type]
            metric=str(self.g_metric.value),
            grid_step_rad=math.radians(float(self.g_grid.value)),
            window_m=None if self.g_window_auto.value else (win[0], win[-1]))

    # ------------------------------------------------------------------ writers

    def set_error(self, key: str, text: str | None) -> None:
        """Show (text) or clear (None) the error of ``key``; the banner lists the rest."""
        with self._err_lock:
            if text is None:
                self._errors.pop(key, None)
            else:
                self._errors[key] = text
            items = list(self._errors.items())
        if items:
            self.g_error.content = "  \n".join(f"**error** ({k}) - {t}" for k, t in items)
            self.g_error.visible = True
        else:
            self.g_error.visible = False
            self.g_error.content = ""

    def errors(self) -> dict[str, str]:
        with self._err_lock:
            return dict(self._errors)

    def show_status(self, text: str) -> None:
        self.g_status.content = text

    def show_model_status(self) -> None:
        s = self.session
        self.g_model_status.content = (
            f"c = {s.chain.speed_m_s:.2f} m/s, alpha = {s.chain.alpha_db_per_m:.2f} dB/m, "
            f"{len(s.ray_model.images)} images  \nlocator: {s.options}")

    def show_pose(self, pv: PoseView, mask: np.ndarray,
                  measured: tuple[np.ndarray, np.ndarray] | None) -> None:
        """The pose's texts and plot; ``measured``: (distance m, values) of the last capture."""
        pred = pv.predicted
        opts = self.session.options
        lo, hi = opts.window_m or (0.0, opts.max_window_m)
        x = pred.distance_m
        keep = (x >= lo) & (x <= hi)
        y_pred = np.asarray(pred.values, float).reshape(-1)
        if measured is not None:
            y_meas = np.interp(x, measured[0], measured[1])
        else:
            y_meas = np.zeros_like(y_pred)
        self.g_plot.data = (x[keep], y_meas[keep], y_pred[keep])
        help_text = MATCH_VALUE_HELP.get(pv.metric, "higher is better")
        self.g_match.content = ("match value of this pose: "
                                + (f"**{pv.score:.4f}**" if pv.score is not None else
                                   "- (no measured signature yet)")
                                + f"  \n({pv.metric}: {help_text})"
                                + f"  \nserver time {pv.seconds * 1e3:.1f} ms")
        self.g_pose.content = (f"receiver at {_fmt(pv.position_m)} m, axis {_fmt(pv.axis)}  \n"
                               f"{int(mask.sum())} of {len(pv.arrivals)} arrivals shown")
        a = pv.arrivals
        idx = np.flatnonzero(mask)
        self.g_arrivals.content = state.arrival_table(
            a.distance_m[idx], a.amplitude[idx], a.order[idx], a.wall_counts[idx], limit=12,
            labels=[a.obstacle_names[o] if o >= 0 else "" for o in a.obstacle[idx]])

    def show_capture(self, cv: CaptureView, match_map: np.ndarray | None, legend: str) -> None:
        res = cv.result
        msg = res.message
        lines = [f"**capture {cv.seq}: {res.status.upper()}**" + (f" - {msg}" if msg else "")]
        if res.d_los_m is not None:
            lines.append(f"d_LoS = {float(res.d_los_m):.3f} m")
        if res.position_m is not None:
            est = f"estimate {_fmt(res.position_m)} m"
            if cv.scores:
                est += f", match value {cv.scores[0]:.3f}"
            lines.append(est)
        ratios = list(res.alternatives_likelihood_ratio)
        for i, a in enumerate(res.alternatives_m, start=1):
            alt = f"alternative {i}: {_fmt(a)} m"
            if len(ratios) >= i:
                alt += f", likelihood ratio {ratios[i - 1]:.3g} : 1 against the estimate"
            if len(cv.scores) > i:
                alt += (f", match value {cv.scores[i]:.3f} "
                        f"({cv.scores[0] - cv.scores[i]:+.3f} below the estimate)")
            lines.append(alt)
        if res.alternatives_m:
            lines.append(f"(alternatives fit within the locator's likelihood ratio of "
                         f"{self.session.options.ambiguity_evidence:g})")
        if cv.truth_m is not None:
            lines.append(f"truth {_fmt(cv.truth_m)} m"
                         + (f", error **{cv.error_m * 100:.1f} cm**"
                            if cv.error_m is not None else ""))
        if res.chi2 is not None:
            fit = f"fit chi^2 {float(res.chi2):.2f} per sample"
            me = res.model_error
            if me is not None:
                fit += (f"; fitted with amplitude error {me[0] * 100:.1f} %, "
                        f"timing error x{me[1]:.2f} of the stated")
            lines.append(fit)
        lines.append(f"located in {cv.seconds * 1e3:.0f} ms")
        text = "  \n".join(lines)
        self.g_status.content = text
        self.g_capture.content = text
        if match_map is not None:
            self.heatmap.show(match_map)
        self.g_legend_text.content = legend

    def show_export(self, text: str) -> None:
        self.g_export_status.content = text

    def show_stats(self, st: SourceStats, skipped: int, no_client: int) -> None:
        d = st.decoder
        self.g_stats.content = (
            f"state **{st.state.value}**, frames {d.frames}, captures {d.captures}, "
            f"delivered {st.delivered}  \n"
            f"dropped {st.dropped_captures} (viewer skipped {skipped}, "
            f"{no_client} with no browser connected), "
            f"CRC errors {d.crc_errors}, framing errors {d.framing_errors}, "
            f"seq gaps {d.seq_gaps}, reconnects {st.reconnects}"
            + (f"  \nlast error: {st.last_error}" if st.last_error else ""))


def match_map_image(cv: CaptureView, *, scale: str, step_rad: float, center: np.ndarray,
                    draw: bool = True) -> tuple[np.ndarray | None, np.ndarray, float, float,
                                                str, list[figures.Mark]]:
    """The match map of a capture: (image or None, sphere values, vmin, vmax, legend, marks).

    ``draw=False`` skips the figure (None): a live source redraws it at most once a second.
    """
    res = cv.result
    values, vmin, vmax, legend = state.scale_values(res.match, scale)
    theta = np.asarray(res.theta, float).reshape(-1)
    phi = np.asarray(res.phi, float).reshape(-1)
    marks: list[figures.Mark] = []

    def angles(p: np.ndarray) -> tuple[float, float]:
        d = np.asarray(p, float) - center
        return (float(np.arctan2(d[1], d[0])),
                float(np.arcsin(np.clip(d[2] / np.linalg.norm(d), -1.0, 1.0))))

    if res.position_m is not None:
        marks.append(figures.Mark(*angles(res.position_m), "estimate", "estimate"))
    ratios = list(res.alternatives_likelihood_ratio)
    for i, a in enumerate(res.alternatives_m, start=1):
        lab = f"{i}"
        if len(ratios) >= i:
            lab += f" (LR {ratios[i - 1]:.2g})"
        elif len(cv.scores) > i:
            lab += f" ({cv.scores[i] - cv.scores[0]:+.2f})"
        marks.append(figures.Mark(*angles(a), lab, "alternative"))
    if cv.truth_m is not None:
        marks.append(figures.Mark(*angles(cv.truth_m), "truth", "truth"))
    if not draw or theta.size == 0 or theta.size != values.size:
        return None, values, vmin, vmax, legend, marks
    fig = figures.match_map_figure(theta, phi, values, step_rad=step_rad, vmin=vmin, vmax=vmax,
                                   scale_label=f"capture {cv.seq}: {legend}", marks=marks)
    return figures.to_rgb(fig), values, vmin, vmax, legend, marks


