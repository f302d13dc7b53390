"""The model side of the viewer: scene, locator and ray model, and the calls the GUI makes.

:class:`Session` owns no viser state. It turns a receiver pose into a
:class:`PoseView` (arrivals, predicted signature, match value) and a capture
into a :class:`CaptureView` (the locator's result, with the truth and the
error when an annotation gives one). The model panel's settings
(:class:`ModelSettings`) make a new scene and a new locator.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..capture import AnnotationFrame, CaptureFrame
from ..dsp.chain import Chain, Signature, build_chain
from ..match import METRICS, LocateOptions, LocateResult, Locator
from ..physics.paths import RayPaths, ray_paths
from ..physics.rays import Arrivals, RayModel, arrivals
from ..scene import SURFACES, Room, Scene, parse_scene

__all__ = ["ModelSettings", "PoseView", "CaptureView", "Session", "metric_choices",
           "validate_model_fields", "MATCH_VALUE_HELP"]

#: length of the signature plotted before any capture came (50 ms at 250 kHz)
DEFAULT_N_SAMPLES = 12500

#: what the match value of a pose is, per metric (the GUI says it next to the number)
MATCH_VALUE_HELP = {
    "wls": "-chi^2/K: the weighted squared misfit per window sample, negated; "
           "higher is better, 0 is a perfect fit, about -1 fits to the noise",
    "m1": "the paper's M_1 match (eq. 4) on unit-RMS signatures; higher is better",
    "m2": "the paper's M_2 match (eq. 4) on unit-RMS signatures; higher is better",
    "ncc": "normalised cross-correlation; higher is better",
    "xspec": "peak of the cross-correlation within the allowed lag; higher is better",
}


def validate_model_fields(base: Scene, *, temperature_c: Any, humidity_pct: Any,
                          gammas: tuple[Any, ...]) -> tuple[float, float, tuple[float, ...]]:
    """The model panel's fields checked by the scene file's own rules (:func:`parse_scene`).

    Values may be numbers or the text typed into a field. Raises
    :class:`~workbench.errors.SceneError` with the scene loader's message (key,
    allowed range, the value) for the first bad one.
    """
    def num(x: Any) -> Any:
        if isinstance(x, str):
            try:
                return float(x.strip())
            except ValueError:
                return x.strip()  # the loader says "expected a number, got 'abc'"
        return x

    data = {"room": {"size_m": [float(v) for v in base.room.size_m],
                     "reflection": {k: num(g) for k, g in zip(SURFACES, gammas, strict=True)}},
            "air": {"temperature_c": num(temperature_c), "humidity_pct": num(humidity_pct),
                    "pressure_kpa": float(base.air.pressure_kpa)},
            "base_station": {"position_m": [float(v) for v in base.base_position_m],
                             "axis": [float(v) for v in base.base_axis]},
            "receiver": {"axis": [float(v) for v in base.receiver_axis]}}
    s = parse_scene(data, source="model panel")
    return s.air.temperature_c, s.air.humidity_pct, tuple(s.room.reflection)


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
    def of(cls, scene: Scene, options: LocateOptions | None = None) -> ModelSettings:
        return cls(temperature_c=scene.air.temperature_c, humidity_pct=scene.air.humidity_pct,
                   gammas=tuple(scene.room.reflection),  # type: ignore[arg-type]
                   metric=options.metric if options is not None else None,
                   grid_step_rad=options.grid_step_rad if options is not None else None,
                   window_m=options.window_m if options is not None else None)

    def scene(self, base: Scene) -> Scene:
        """``base`` with this air and these reflection factors."""
        s = base.with_air(temperature_c=self.temperature_c, humidity_pct=self.humidity_pct)
        return s.replace(room=Room(size_m=base.room.size_m, reflection=self.gammas))

    def options(self, base: LocateOptions) -> LocateOptions:
        """``base`` with the metric, grid and window set here."""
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
    metric: str = "wls"


@dataclass(frozen=True)
class CaptureView:
    """A located capture.

    ``scores``: the match value (:meth:`Locator.score`) of the estimate and of
    each alternative, in that order (empty without an estimate).
    """

    seq: int
    result: LocateResult
    truth_m: np.ndarray | None
    error_m: float | None
    n_samples: int
    t0_s: float
    seconds: float
    scores: tuple[float, ...] = ()


def metric_choices(options: LocateOptions) -> tuple[str, ...]:
    """The metrics the locator knows (``workbench.match.METRICS``), the current one first."""
    return tuple(dict.fromkeys([str(options.metric), *METRICS]))


@dataclass(frozen=True)
class _Model:
    """One consistent set of model objects (swapped whole when the settings change)."""

    scene: Scene
    chain: Chain
    ray_model: RayModel
    locator: Locator
    options: LocateOptions


def capture_view(frame: CaptureFrame, annotation: AnnotationFrame | None, res: LocateResult,
                 locator: Locator, seconds: float) -> CaptureView:
    """The view of a located capture: the annotation's truth and the error from it, and the
    match values of the estimate and the alternatives at the result's axis (the fitted one,
    when it was fitted). Used for single captures and tracked ones (:mod:`.tracking`)."""
    truth = None
    if annotation is not None and "truth_m" in annotation.data:
        truth = np.asarray(annotation.data["truth_m"], dtype=float).reshape(3)
    err = None
    if truth is not None and res.position_m is not None:
        err = float(np.linalg.norm(np.asarray(res.position_m) - truth))
    scores: tuple[float, ...] = ()
    if res.position_m is not None and res.context is not None:
        scores = tuple(float(locator.score(res, p, receiver_axis=res.axis))
                       for p in [res.position_m, *res.alternatives_m])
    return CaptureView(seq=frame.seq, result=res, truth_m=truth, error_m=err,
                       n_samples=int(frame.samples.shape[-1]), t0_s=frame.t0_ns * 1e-9,
                       seconds=seconds, scores=scores)


class Session:
    """Scene + locator + ray model.

    The viewer calls :meth:`pose` from its fast worker and :meth:`locate` /
    :meth:`apply` from its slow one, concurrently: each call works on one
    snapshot of the model (:class:`_Model`, replaced whole by :meth:`apply`),
    and the measured signature and result are replaced together under a lock.
    """

    def __init__(self, scene: Scene, *, options: LocateOptions | None = None,
                 max_distance_m: float = 15.0) -> None:
        self.base_scene = scene
        self.max_distance_m = float(max_distance_m)
        base = options if options is not None else LocateOptions()
        self.settings = ModelSettings.of(scene, base)
        self._lock = threading.Lock()
        self._measured: tuple[Signature | None, LocateResult | None] = (None, None)
        self.last_capture: tuple[CaptureFrame, AnnotationFrame | None] | None = None
        self._model = self._build(scene, base)

    # ------------------------------------------------------------------ model

    def _build(self, scene: Scene, base: LocateOptions) -> _Model:
        opts = self.settings.options(base)
        return _Model(scene=scene, chain=build_chain(scene),
                      ray_model=RayModel.build(scene, max_distance=self.max_distance_m),
                      locator=Locator(scene, options=opts), options=opts)

    @property
    def scene(self) -> Scene:
        return self._model.scene

    @property
    def chain(self) -> Chain:
        return self._model.chain

    @property
    def ray_model(self) -> RayModel:
        return self._model.ray_model

    @property
    def locator(self) -> Locator:
        return self._model.locator

    @property
    def options(self) -> LocateOptions:
        return self._model.options

    @property
    def measured(self) -> Signature | None:
        """The last located capture's signature."""
        return self._measured[0]

    @property
    def measured_result(self) -> LocateResult | None:
        """The last LocateResult."""
        return self._measured[1]

    def apply(self, settings: ModelSettings) -> None:
        """New air / Gammas / locator options: rebuild the scene, locator and ray model."""
        model = self._build(settings.scene(self.base_scene), self._model.options)
        self.settings = settings
        self._model = model

    def set_base_scene(self, scene: Scene) -> None:
        """A new base scene (an obstacle moved in the viewer): rebuild as :meth:`apply` does."""
        model = self._build(self.settings.scene(scene), self._model.options)
        self.base_scene = scene
        self._model = model

    # ------------------------------------------------------------------ poses

    def paths(self, position_m: ArrayLike, axis: ArrayLike) -> RayPaths:
        """Every path of a pose, clear and blocked (:func:`~workbench.physics.paths.ray_paths`)."""
        model = self._model
        return ray_paths(model.scene, position_m, receiver_axis=axis, model=model.ray_model)

    def pose(self, position_m: ArrayLike, axis: ArrayLike) -> PoseView:
        """Arrivals, predicted signature and match value of one receiver pose."""
        t = time.perf_counter()
        model = self._model
        x = np.asarray(position_m, dtype=float).reshape(3)
        v = np.asarray(axis, dtype=float).reshape(3)
        v = v / np.linalg.norm(v)
        arr = arrivals(model.scene, x, receiver_axis=v, model=model.ray_model)
        n, t0 = self.capture_geometry()
        pred = model.locator.predict(x, receiver_axis=v, n_samples=n, t0_s=t0)
        score = None
        res = self._measured[1]
        if res is not None and res.context is not None:
            score = float(model.locator.score(res, x, receiver_axis=v))
        return PoseView(position_m=x, axis=v, arrivals=arr, predicted=pred, score=score,
                        seconds=time.perf_counter() - t,
                        metric=res.metric if res is not None else model.options.metric)

    def capture_geometry(self) -> tuple[int, float]:
        """(n_samples, t0_s) of the last capture, or the default ones."""
        last = self.last_capture
        if last is None:
            return DEFAULT_N_SAMPLES, 0.0
        frame = last[0]
        return int(frame.samples.shape[-1]), frame.t0_ns * 1e-9

    # ------------------------------------------------------------------ captures

    def locate(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> CaptureView:
        """Run the locator on a capture."""
        model = self._model
        t = time.perf_counter()
        t0 = frame.t0_ns * 1e-9
        res = model.locator.locate(np.asarray(frame.samples), t0_s=t0,
                                   sample_rate_hz=frame.sample_rate_hz, adc_bits=frame.adc_bits,
                                   orientation=frame.orientation)
        with self._lock:
            self.last_capture = (frame, annotation)
            self._measured = (res.signature, res)
        return capture_view(frame, annotation, res, model.locator, time.perf_counter() - t)

    def remember(self, frame: CaptureFrame, annotation: AnnotationFrame | None,
                 result: LocateResult) -> None:
        """Keep a capture located elsewhere (the tracker, :mod:`.tracking`) as the last one:
        its signature is the measured one of the plot and the match value."""
        with self._lock:
            self.last_capture = (frame, annotation)
            self._measured = (result.signature, result)

    def relocate(self) -> CaptureView | None:
        """Locate the last capture again (after a model change)."""
        last = self.last_capture
        if last is None:
            return None
        return self.locate(*last)
