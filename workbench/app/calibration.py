"""The viewer's online refinement of the room (``workbench view --refine-room``).

:class:`RoomRefinement` hands every located capture to an
:class:`~workbench.study.online.OnlineCalibrator` and runs its refits on a thread of
their own (:class:`~workbench.study.online.RefitThread`), so capture location and
drags never wait for a fit. When a refit is accepted, the viewer's model takes the
new scene revision on its slow runner: the fitted room size (the session's base
scene) and the fitted temperature and reflection factors (written into the Model
panel's fields, which stay the model in force), so later captures are located with
it; a tracked viewer (the default) keeps its track and measures with the new revision
(:meth:`~workbench.app.tracking.TrackingLayer.keep_track`). The Model panel shows
the current fit per parameter (stated, fitted +- sigma), the captures used and the
fit quality, and has a text field and a button that save the fitted scene (a
complete scene file, :meth:`OnlineCalibrator.write`); a failure is one line in the
viewer's error banner.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ParameterError
from ..scene import Room
from ..study.fitparams import FIT_PARAMETERS
from ..study.objective import CalCapture
from ..study.online import OnlineCalibrator, OnlineFit, OnlineOptions, RefitThread

if TYPE_CHECKING:
    import viser

    from ..capture import CaptureFrame
    from .session import CaptureView
    from .viewer import Viewer

__all__ = ["RoomRefinement", "fit_table"]

#: the file the save button writes when the field is left as it is
DEFAULT_OUT = "fitted-scene.toml"


def fit_table(cal: OnlineCalibrator) -> str:
    """The Model panel's markdown: the current fit, its uncertainty and the captures used."""
    cur, last = cal.current, cal.last
    head = (f"**room refinement** - revision {cal.revision}; {len(cal)} good captures in the "
            f"window of {cal.options.window} ({cal.seen} seen, {cal.refits} refits)")
    if cur is None:
        why = (f"  \nno fit yet: a refit every {cal.options.every} good captures, from "
               f"{cal.options.min_captures}" if last is None
               else f"  \nno fit accepted yet: {last.reason}")
        return head + why
    rows = ["| parameter | stated | fitted +- 1 sigma |", "|---|---|---|"]
    for n, v0 in cur.stated_values.items():
        unit = FIT_PARAMETERS[n].unit
        if n in cur.undetermined:
            fitted = "not determined (as stated)"
        else:
            fitted = f"{cur.values[n]:.5g} +- {cur.sigma[n]:.2g}"
        rows.append(f"| {n} ({unit}) | {v0:g} | {fitted} |")
    text = (head + f"  \n{len(cur.used)} captures used; chi^2 per sample {cur.chi2_stated:.3f} "
            f"(stated) -> {cur.chi2_after:.3f} (fitted)\n\n" + "\n".join(rows))
    if last is not None and not last.accepted:
        text += f"\n\nlast refit not accepted: {last.reason}"
    return text


class RoomRefinement:
    """Online refinement for one viewer (built in ``Viewer.start`` when asked for)."""

    def __init__(self, viewer: Viewer, options: OnlineOptions) -> None:
        self.viewer = viewer
        self.calibrator = OnlineCalibrator(viewer.scene, options)
        self.thread = RefitThread(self.calibrator, on_fit=self._fitted, on_error=self._failed)
        self.saved: list[Path] = []
        self.g_fit: viser.GuiMarkdownHandle | None = None
        self.g_path: viser.GuiTextHandle | None = None
        self.g_save: viser.GuiButtonHandle | None = None
        self.g_saved: viser.GuiMarkdownHandle | None = None

    # ------------------------------------------------------------------ GUI (Model tab)

    def build_gui(self, gui: Any) -> None:
        """Add the fit's text, the path field and the save button (inside the Model tab)."""
        self.g_fit = gui.add_markdown(fit_table(self.calibrator))
        self.g_path = gui.add_text("fitted scene file", DEFAULT_OUT,
                                   hint="where 'save fitted scene' writes (a scene TOML)")
        self.g_save = gui.add_button("save fitted scene")
        self.g_save.on_click(lambda _e: self.viewer.submit("save-scene", self._save_job))
        self.g_saved = gui.add_markdown("")

    def show(self) -> None:
        if self.g_fit is not None:
            self.g_fit.content = fit_table(self.calibrator)

    # ------------------------------------------------------------------ the stream

    def on_located(self, frame: CaptureFrame, cv: CaptureView) -> None:
        """A capture was located (slow runner): offer it, start a refit when one is due."""
        cap = CalCapture(samples=frame.samples, t0_s=frame.t0_ns * 1e-9, seq=frame.seq,
                         temperature_c=frame.temperature_c, humidity_pct=frame.humidity_pct)
        self.calibrator.add(cap, cv.result)
        self.thread.poke()
        self.show()

    def _fitted(self, fit: OnlineFit) -> None:
        """A refit finished (its own thread): the model takes an accepted one on the slow runner."""
        self.show()
        if not fit.accepted:
            return
        slow = self.viewer.slow
        if slow is not None:
            slow.submit("refine", lambda: self.apply(fit))

    def apply(self, fit: OnlineFit) -> None:
        """The fitted revision becomes the model: the room size in the session's base scene,
        temperature and reflection factors in the Model panel's fields."""
        viewer = self.viewer
        session, panels = viewer.session, viewer.panels
        if session is None or panels is None:
            return
        fitted = fit.scene
        base = session.base_scene
        session.base_scene = base.replace(room=Room(size_m=fitted.room.size_m,
                                                    reflection=base.room.reflection))
        if "temperature_c" in fit.stated_values and "temperature_c" not in fit.undetermined:
            t = round(float(fitted.air.temperature_c), 3)
            panels._good["temperature"] = t
            panels.g_temp.value = f"{t:g}"  # type: ignore[misc]
        for g, slider, stated in zip(fitted.room.reflection, panels.g_gammas,
                                     viewer.scene.room.reflection, strict=True):
            if g != stated:
                slider.value = round(float(g), 2)  # type: ignore[misc]
        viewer.apply_model()
        if viewer.tracking is not None:  # tracked: the track goes on with the new revision
            viewer.tracking.keep_track()
        self.show()

    def _failed(self, exc: BaseException) -> None:
        self.viewer.report("room refinement", f"a refit failed: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------------ save

    def _save_job(self) -> None:
        self.save()

    def save(self) -> Path | None:
        """Write the fitted scene to the path in the text field (the save button's job)."""
        text = str(self.g_path.value).strip() if self.g_path is not None else DEFAULT_OUT
        key = "save fitted scene"
        if not text:
            self.viewer.report(key, "give a file name for the fitted scene")
            return None
        try:
            p = self.calibrator.write(Path(text).expanduser())
        except ParameterError as exc:
            self.viewer.report(key, str(exc))
            return None
        self.viewer.report(key, None)
        self.saved.append(p)
        if self.g_saved is not None:
            self.g_saved.content = f"wrote revision {self.calibrator.revision} to {p}"
        return p
