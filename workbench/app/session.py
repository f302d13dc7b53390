"""The model side of the viewer: scene, locator and ray model, and the calls the GUI makes.

:class:`Session` owns no viser state. It turns a receiver pose into a
:class:`PoseView` (arrivals, predicted signature, match value) and a capture
into a :class:`CaptureView` (the locator's result, with the truth and the
error when an annotation gives one). The model panel's settings
(:class:`ModelSettings`) make a new scene and a new locator.
"""

from __future__ import annotations

import dataclasses
import time
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..capture import AnnotationFrame, CaptureFrame
from ..dsp.chain import Signature, build_chain
from ..dsp.expected import expected_signature
from ..physics.rays import Arrivals, RayModel, arrivals
from ..scene import Room, Scene

__all__ = ["ModelSettings", "PoseView", "CaptureView", "Session", "metric_choices"]

#: length of the signature plotted before any capture came (50 ms at 250 kHz)
DEFAULT_N_SAMPLES = 12500


@dataclass(frozen=True)
class ModelSettings:
    """What the model panel sets: air, reflection factors and locator options."""

    temperature_c: float
    humidity_pct: float
    gammas: tuple[float, float, float, float, float, float]
    metric: str | None = None
    grid_step_rad: float | None = None
    window_m: tuple[float, float] | None = None

    @classmethod
    def of(cls, scene: Scene, options: Any | None = None) -> ModelSettings:
        return cls(temperature_c=scene.air.temperature_c, humidity_pct=scene.air.humidity_pct,
                   gammas=tuple(scene.room.reflection),  # type: ignore[arg-type]
                   metric=getattr(options, "metric", None),
                   grid_step_rad=getattr(options, "grid_step_rad", None),
                   window_m=getattr(options, "window_m", None))

    def scene(self, base: Scene) -> Scene:
        """``base`` with this air and these reflection factors."""
        s = base.with_air(temperature_c=self.temperature_c, humidity_pct=self.humidity_pct)
        return s.replace(room=Room(size_m=base.room.size_m, reflection=self.gammas))

    def options(self, base: Any) -> Any:
        """``base`` (a LocateOptions) with the metric, grid and window set here."""
        changes: dict[str, Any] = {"window_m": self.window_m}  # None: the locator's own
        if self.metric is not None:
            changes["metric"] = self.metric
        if self.grid_step_rad is not None:
            changes["grid_step_rad"] = self.grid_step_rad
        return dataclasses.replace(base, **changes)


@dataclass(frozen=True)
class PoseView:
    """The model's answer for one receiver pose."""

    position_m: np.ndarray  # (3,)
    axis: np.ndarray  # (3,) unit
    arrivals: Arrivals
    predicted: Signature
    score: float | None  # match value against the measured signature, if any
    seconds: float  # server-side time of the model calls


@dataclass(frozen=True)
class CaptureView:
    """A located capture."""

    seq: int
    result: Any  # workbench.match.LocateResult
    truth_m: np.ndarray | None
    error_m: float | None
    n_samples: int
    t0_s: float
    seconds: float


def metric_choices(options: Any) -> tuple[str, ...]:
    """The metrics the locator knows (``workbench.match.METRICS``), the current one first."""
    current = str(getattr(options, "metric", ""))
    try:
        from .. import match

        names = [str(k) for k in getattr(match, "METRICS", {})]
    except ImportError:
        names = []
    if not names:  # a Literal-typed field names them too
        try:
            hint = typing.get_type_hints(type(options)).get("metric")
            names = [a for a in typing.get_args(hint) if isinstance(a, str)]
        except Exception:
            names = []
    return tuple(dict.fromkeys([current, *names]))


class Session:
    """Scene + locator + ray model; every method is called under the viewer's lock."""

    def __init__(self, scene: Scene, *, options: Any | None = None,
                 max_distance_m: float = 15.0) -> None:
        self.base_scene = scene
        self.max_distance_m = float(max_distance_m)
        self.locator: Any | None = None
        self.locator_error: str | None = None
        self._options = options
        self.settings = ModelSettings.of(scene, options)
        self.measured: Signature | None = None
        self.measured_result: Any | None = None  # the last LocateResult
        self.last_capture: tuple[CaptureFrame, AnnotationFrame | None] | None = None
        self._build(scene)

    # ------------------------------------------------------------------ model

    def _build(self, scene: Scene) -> None:
        self.scene = scene
        self.chain = build_chain(scene)
        self.ray_model = RayModel.build(scene, max_distance=self.max_distance_m)
        try:
            from ..match import LocateOptions, Locator
        except ImportError as exc:
            self.locator = None
            self.locator_error = f"the locator (workbench.match) is not available: {exc}"
            return
        opts = self._options if self._options is not None else LocateOptions()
        if self.settings.metric is None:
            self.settings = ModelSettings.of(scene, opts)
        self._options = self.settings.options(opts)
        self.locator = Locator(scene, options=self._options)
        self.locator_error = None

    @property
    def options(self) -> Any | None:
        return self._options

    def apply(self, settings: ModelSettings) -> None:
        """New air / Gammas / locator options: rebuild the scene, locator and ray model."""
        self.settings = settings
        self._build(settings.scene(self.base_scene))

    # ------------------------------------------------------------------ poses

    def pose(self, position_m: ArrayLike, axis: ArrayLike) -> PoseView:
        """Arrivals, predicted signature and match value of one receiver pose."""
        t = time.perf_counter()
        x = np.asarray(position_m, dtype=float).reshape(3)
        v = np.asarray(axis, dtype=float).reshape(3)
        v = v / np.linalg.norm(v)
        arr = arrivals(self.scene, x, receiver_axis=v, model=self.ray_model)
        n, t0 = self.capture_geometry()
        if self.locator is not None:
            pred = self.locator.predict(x, receiver_axis=v, n_samples=n, t0_s=t0)
        else:
            pred = expected_signature(self.scene, x, chain=self.chain, n_samples=n, t0_s=t0,
                                      receiver_axis=v, model=self.ray_model)
        score = None
        res = self.measured_result
        if self.locator is not None and res is not None and getattr(res, "context", 1) is not None:
            score = float(self.locator.score(res, x, receiver_axis=v))
        return PoseView(position_m=x, axis=v, arrivals=arr, predicted=pred, score=score,
                        seconds=time.perf_counter() - t)

    def capture_geometry(self) -> tuple[int, float]:
        """(n_samples, t0_s) of the last capture, or the default ones."""
        if self.last_capture is None:
            return DEFAULT_N_SAMPLES, 0.0
        frame = self.last_capture[0]
        return int(frame.samples.shape[-1]), frame.t0_ns * 1e-9

    # ------------------------------------------------------------------ captures

    def locate(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> CaptureView:
        """Run the locator on a capture (raises if there is no locator)."""
        if self.locator is None:
            raise RuntimeError(self.locator_error or "no locator")
        self.last_capture = (frame, annotation)
        t = time.perf_counter()
        t0 = frame.t0_ns * 1e-9
        res = self.locator.locate(np.asarray(frame.samples), t0_s=t0,
                                  sample_rate_hz=frame.sample_rate_hz, adc_bits=frame.adc_bits)
        self.measured = getattr(res, "signature", None)
        self.measured_result = res
        truth = None
        if annotation is not None and "truth_m" in annotation.data:
            truth = np.asarray(annotation.data["truth_m"], dtype=float).reshape(3)
        err = None
        if truth is not None and getattr(res, "position_m", None) is not None:
            err = float(np.linalg.norm(np.asarray(res.position_m) - truth))
        return CaptureView(seq=frame.seq, result=res, truth_m=truth, error_m=err,
                           n_samples=int(frame.samples.shape[-1]), t0_s=t0,
                           seconds=time.perf_counter() - t)

    def relocate(self) -> CaptureView | None:
        """Locate the last capture again (after a model change)."""
        if self.last_capture is None or self.locator is None:
            return None
        return self.locate(*self.last_capture)
