"""The viewer's GUI panels: controls in, text, plots and images out.

:class:`Panels` builds the GUI of a :class:`~.viewer.Viewer` and has one
``show_*`` method per thing the worker jobs display. Control callbacks only
post jobs to the viewer; they never compute.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
import viser.uplot

from ..capture import SourceStats
from ..scene import SURFACES
from . import state
from .session import CaptureView, ModelSettings, PoseView, metric_choices

if TYPE_CHECKING:
    from .viewer import Viewer

__all__ = ["Panels"]


def _fmt(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in np.asarray(v).reshape(-1)) + ")"


class Panels:
    """The GUI of one viewer."""

    def __init__(self, viewer: Viewer) -> None:
        assert viewer.server is not None and viewer.session is not None
        self.viewer = viewer
        gui = viewer.server.gui
        self.gui = gui
        session = viewer.session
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
            title="signature (compensated envelope)",
            scales={"x": viser.uplot.Scale(time=False, auto=True)},
            aspect=1.6)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Receiver"):
            self.g_pose = gui.add_markdown("")
            self.g_arrivals = gui.add_markdown("")
        with tabs.add_tab("Match map"):
            self.g_capture = gui.add_markdown("no capture yet")
            self.g_heatmap = gui.add_image(np.full((90, 180, 3), 150, np.uint8),
                                           label="match over (theta, phi)", format="jpeg")
            self.g_legend = gui.add_image(state.legend_image(width=180, height=10),
                                          label="colour scale", format="png")
            self.g_legend_text = gui.add_markdown("low (left) to high (right)")
        with tabs.add_tab("Source"):
            self.g_source_kind = gui.add_markdown(f"**source:** {viewer.source_kind}")
            self._build_source_panel()
            self.g_stats = gui.add_markdown("")
        with tabs.add_tab("Model"):
            s = session.settings
            self.g_temp = gui.add_number("air temperature (C)", s.temperature_c, min=-50,
                                         max=60, step=0.5)
            self.g_hum = gui.add_number("humidity (%)", s.humidity_pct, min=0, max=100,
                                        step=1)
            self.g_gammas = [gui.add_slider(f"Gamma {name}", min=0.0, max=1.0, step=0.01,
                                            initial_value=float(g))
                             for name, g in zip(SURFACES, s.gammas, strict=True)]
            opts = session.options
            choices = metric_choices(opts) if opts is not None else ("(no locator)",)
            self.g_metric = gui.add_dropdown("metric", choices, initial_value=choices[0])
            step = s.grid_step_rad if s.grid_step_rad is not None else 0.017
            self.g_grid = gui.add_slider("grid step (deg)", min=0.25, max=5.0, step=0.05,
                                         initial_value=round(math.degrees(step), 2))
            win = s.window_m if s.window_m is not None else (0.0, 10.0)
            self.g_window_auto = gui.add_checkbox("automatic window", s.window_m is None)
            self.g_window = gui.add_multi_slider("window (m)", min=0.0, max=15.0, step=0.1,
                                                 initial_value=(float(win[0]), float(win[1])))
            self.g_model_status = gui.add_markdown("")
            def changed(_event: Any) -> None:
                viewer.submit("model", viewer.apply_model)

            self.g_temp.on_update(changed)
            self.g_hum.on_update(changed)
            for g in self.g_gammas:
                g.on_update(changed)
            self.g_metric.on_update(changed)
            self.g_grid.on_update(changed)
            self.g_window.on_update(changed)
            self.g_window_auto.on_update(changed)
        with tabs.add_tab("Display"):
            self.g_max_d = gui.add_slider("max path length (m)", min=1.0, max=15.0, step=0.5,
                                          initial_value=10.0)
            self.g_max_order = gui.add_slider("max reflection order", min=0, max=8, step=1,
                                              initial_value=3)
            self.g_n_paths = gui.add_slider("paths drawn (strongest)", min=0, max=30, step=1,
                                            initial_value=6)
            self.g_legend_orders = gui.add_markdown(
                "image sources: colour = reflection order (red 0, orange 1, yellow 2, "
                "green 3, blue 4, purple 5, grey more); size = amplitude (4 classes over "
                "40 dB)")
            for h in (self.g_max_d, self.g_max_order, self.g_n_paths):
                h.on_update(lambda _e: viewer.submit("pose", viewer._update_pose))
        self.show_model_status()

    # ------------------------------------------------------------------ source panel

    def _build_source_panel(self) -> None:
        v, gui = self.viewer, self.gui
        src = v.source
        if v.source_kind == "emulator" and src is not None:
            self.g_snr = gui.add_slider("emulator SNR (dB)", min=0.0, max=60.0, step=1.0,
                                        initial_value=30.0)
            self.g_snr.on_update(lambda _e: v.submit(
                "snr", lambda: src.set_snr(float(self.g_snr.value))))  # type: ignore[attr-defined]
            self.g_emu_temp = gui.add_number("emulated room temperature (C)", 20.0,
                                             min=-50, max=60, step=0.5)
            self.g_emu_temp.on_update(lambda _e: v.submit(
                "emu-air",
                lambda: src.set_air(temperature_c=float(self.g_emu_temp.value))))  # type: ignore[attr-defined]
            gui.add_markdown("drag the red cube to move the emulated device")
        elif v.source_kind == "replay":
            self.g_play = gui.add_button_group("replay", ("play", "pause", "step"))
            self.g_play.on_click(lambda e: v.replay_control(
                paused=e.target.value == "pause" or e.target.value == "step",
                step=e.target.value == "step"))
            self.g_speed = gui.add_slider("speed (x 10 Hz)", min=0.1, max=5.0, step=0.1,
                                          initial_value=1.0)
            self.g_speed.on_update(lambda _e: v.replay_control(speed=float(self.g_speed.value)))
            self.g_seek = gui.add_number("seek to seq", 0, min=0, step=1)
            self.g_seek_go = gui.add_button("seek")
            self.g_seek_go.on_click(lambda _e: v.submit(
                "seek", lambda: v.replay_control(seek=int(self.g_seek.value))))

    # ------------------------------------------------------------------ readers

    def display_limits(self) -> tuple[float, int, int]:
        return float(self.g_max_d.value), int(self.g_max_order.value), int(self.g_n_paths.value)

    def model_settings(self) -> ModelSettings:
        gam = tuple(float(g.value) for g in self.g_gammas)
        win = tuple(float(x) for x in self.g_window.value)
        metric = str(self.g_metric.value)
        return ModelSettings(
            temperature_c=float(self.g_temp.value), humidity_pct=float(self.g_hum.value),
            gammas=gam,  # type: ignore[arg-type]
            metric=None if metric == "(no locator)" else metric,
            grid_step_rad=math.radians(float(self.g_grid.value)),
            window_m=None if self.g_window_auto.value else (win[0], win[-1]))

    # ------------------------------------------------------------------ writers

    def show_error(self, text: str) -> None:
        self.g_error.content = f"**error** - {text}"
        self.g_error.visible = True

    def clear_error(self) -> None:
        self.g_error.visible = False

    def show_model_status(self) -> None:
        s = self.viewer.session
        if s is None:
            return
        opts = s.options
        self.g_model_status.content = (
            f"c = {s.chain.speed_m_s:.2f} m/s, alpha = {s.chain.alpha_db_per_m:.2f} dB/m, "
            f"{len(s.ray_model.images)} images"
            + (f"  \nlocator: {opts}" if opts is not None else
               f"  \n{s.locator_error or ''}"))

    def show_pose(self, pv: PoseView, mask: np.ndarray) -> None:
        pred = pv.predicted
        opts = self.viewer.session.options if self.viewer.session is not None else None
        lo, hi = getattr(opts, "window_m", None) or (0.0, getattr(opts, "max_window_m", 15.0))
        x = pred.distance_m
        keep = (x >= lo) & (x <= hi)
        meas = self.viewer.session.measured if self.viewer.session is not None else None
        y_pred = np.asarray(pred.values, float).reshape(-1)
        if meas is not None:
            y_meas = np.interp(x, meas.distance_m, np.asarray(meas.values, float).reshape(-1))
        else:
            y_meas = np.zeros_like(y_pred)
        self.g_plot.data = (x[keep], y_meas[keep], y_pred[keep])
        self.g_match.content = ("match value of this pose: "
                                + (f"**{pv.score:.4f}**" if pv.score is not None else
                                   "- (no measured signature)")
                                + f"  \nserver time {pv.seconds * 1e3:.1f} ms")
        self.g_pose.content = (f"receiver at {_fmt(pv.position_m)} m, axis {_fmt(pv.axis)}  \n"
                               f"{int(mask.sum())} of {len(pv.arrivals)} arrivals shown")
        a = pv.arrivals
        idx = np.flatnonzero(mask)
        self.g_arrivals.content = state.arrival_table(
            a.distance_m[idx], a.amplitude[idx], a.order[idx], a.wall_counts[idx], limit=12)

    def show_capture(self, cv: CaptureView, cand: np.ndarray, match: np.ndarray,
                     vmin: float | None, vmax: float | None) -> None:
        res = cv.result
        status = str(getattr(res, "status", "?"))
        msg = str(getattr(res, "message", ""))
        pos = getattr(res, "position_m", None)
        d_los = getattr(res, "d_los_m", None)
        lines = [f"**capture {cv.seq}: {status.upper()}**" + (f" - {msg}" if msg else "")]
        if d_los is not None:
            lines.append(f"d_LoS = {float(d_los):.3f} m")
        if pos is not None:
            lines.append(f"estimate {_fmt(pos)} m")
        alts = getattr(res, "alternatives_m", None) or []
        if alts:
            lines.append(f"{len(alts)} alternatives: " + ", ".join(_fmt(a) for a in alts[:4]))
        if cv.truth_m is not None:
            lines.append(f"truth {_fmt(cv.truth_m)} m"
                         + (f", error **{cv.error_m * 100:.1f} cm**"
                            if cv.error_m is not None else ""))
        chi2 = getattr(res, "chi2", None)
        if chi2 is not None:
            fit = f"fit chi^2 {float(chi2):.2f} per sample"
            me = getattr(res, "model_error", None)
            if me is not None:
                fit += (f"; fitted with amplitude error {me[0] * 100:.1f} %, "
                        f"timing error x{me[1]:.2f} of the stated")
            lines.append(fit)
        lines.append(f"located in {cv.seconds * 1e3:.0f} ms")
        text = "  \n".join(lines)
        self.g_status.content = text
        self.g_capture.content = text
        theta = np.asarray(getattr(res, "theta", np.zeros(0)), float).reshape(-1)
        phi = np.asarray(getattr(res, "phi", np.zeros(0)), float).reshape(-1)
        opts = self.viewer.session.options if self.viewer.session is not None else None
        step = float(getattr(opts, "grid_step_rad", 0.017) or 0.017)
        if theta.size and theta.size == match.size:
            grid, _ = state.heatmap_grid(theta, phi, match, step_rad=step)
            t0, p0 = float(theta.min()), float(phi.min())
            marks = []
            for p, rgb in ((cv.truth_m, (220, 0, 200)), (pos, (255, 255, 255))):
                if p is not None and cand.size:
                    i = state.nearest_index(p, cand)
                    marks.append((int(round((theta[i] - t0) / step)),
                                  int(round((phi[i] - p0) / step)), rgb))
            self.g_heatmap.image = state.heatmap_image(grid, width=360, marks=marks)
        if vmin is not None and vmax is not None:
            self.g_legend_text.content = (f"match {vmin:.3g} (left) to {vmax:.3g} (right); "
                                          "white + estimate, magenta + truth")

    def show_stats(self, st: SourceStats) -> None:
        d = st.decoder
        v = self.viewer
        self.g_stats.content = (
            f"state **{st.state.value}**, frames {d.frames}, captures {d.captures}, "
            f"delivered {st.delivered}  \n"
            f"dropped {st.dropped_captures} (viewer skipped {v.captures_skipped}), "
            f"CRC errors {d.crc_errors}, framing errors {d.framing_errors}, "
            f"seq gaps {d.seq_gaps}, reconnects {st.reconnects}"
            + (f"  \nlast error: {st.last_error}" if st.last_error else ""))
