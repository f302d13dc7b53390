"""The device emulator: captures synthesised by the model, as the real device sends them.

:class:`Emulator` is the core, without threads: each :meth:`Emulator.next_frames`
synthesises one capture of the receiver (fixed, or moving along a
:class:`~.path.ReceiverPath`) and returns it with its truth annotation. Its
setters are thread-safe, so a viewer may move the receiver or change the air
while another thread produces captures.

:class:`EmulatorSource` runs an emulator on a background thread at ``rate_hz``
and delivers its frames through the :class:`~workbench.capture.CaptureSource`
interface, in-process: the viewer's built-in source.

The noise of capture ``seq`` depends only on ``seed`` and ``seq`` (one noise
draw per capture, in order), so two emulators with the same seed produce the
same samples whatever happens to the bytes afterwards.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..capture import (
    AnnotationFrame,
    CaptureFrame,
    DecodeStats,
    FrameQueue,
    SourceState,
    SourceStats,
)
from ..capture.errors import CaptureError
from ..capture.source import QueuedSource
from ..physics.orientation import random_axis_in_cone
from ..physics.synthesiser import Synthesiser
from ..scene import Scene
from .errors import EmulatorError
from .imu import ImuModel
from .path import AtEnd, ReceiverPath, load_path
from .person import PersonWalk

__all__ = ["Emulator", "EmulatorSource"]

_SEQ_MOD = 2**32
_AXIS_STREAM = 0xA815  # the cone draws' own generator: the noise stays the same
#: Air ranges accepted by :meth:`Emulator.set_air` (those of the scene files).
TEMPERATURE_RANGE_C = (-50.0, 60.0)
HUMIDITY_RANGE_PCT = (0.0, 100.0)


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise EmulatorError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise EmulatorError(f"{name} must be finite, got {v}")
    return v


def _vector(name: str, value: ArrayLike) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise EmulatorError(f"{name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise EmulatorError(f"{name} must be 3 finite numbers, got {np.asarray(value).tolist()}")
    return v


def _snr(value: float | None) -> float | None:
    if value is None or (isinstance(value, float) and value == math.inf):
        return None
    return _real("snr_db", value)


@dataclass(frozen=True)
class _State:
    """What one capture is made of; replaced as a whole by the setters."""

    synth: Synthesiser  # its scene holds the current air
    receiver_m: np.ndarray | None  # None: follow the path
    path: ReceiverPath | None
    axis: np.ndarray
    snr_db: float | None


class Emulator:
    """Synthesised captures of one receiver in ``scene``, one per :meth:`next_frames`.

    Parameters
    ----------
    scene : the set-up (room, base station, air, signal).
    receiver_m : (3,) fixed receiver position, m; or give ``path``.
    receiver_axis : (3,) pointing direction; the scene's by default.
    path : a :class:`ReceiverPath` or a waypoint CSV file (see :mod:`.path`).
    at_end : what a path file does at its end: ``"loop"`` or ``"stop"``.
    rate_hz : captures per second; sets the time of capture ``seq`` on a path
        (``seq / rate_hz``) and the annotation's ``t_s``. The core does not pace.
    snr_db : peak-to-noise-RMS ratio in dB, None for no noise.
    seed : noise seed (None: fresh entropy).
    n_samples : samples per capture; 50 ms of the ADC rate by default.
    t0_s : time of sample 0 after the emission.
    gain : ADC counts per model unit; None puts each capture's peak at 70 %.
    axis_spread_deg : each capture's axis is drawn uniformly over the cone of
        this half-angle about the receiver axis (a hand-held device), from a
        generator of its own seeded by ``seed``; 0 (default) keeps the axis.
    imu : an :class:`~.imu.ImuModel`: each capture carries the orientation it
        reports for the capture's true axis (a version-2 frame); None: none.
    person : a :class:`~.person.PersonWalk`: a person walking through the world,
        where its path puts it at ``seq / rate_hz`` (checked by the caller:
        :meth:`~.person.PersonWalk.check`); the annotation gives ``person_m``.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        receiver_m: ArrayLike | None = None,
        receiver_axis: ArrayLike | None = None,
        path: ReceiverPath | str | os.PathLike[str] | None = None,
        at_end: AtEnd = "loop",
        rate_hz: float = 10.0,
        snr_db: float | None = 30.0,
        seed: int | None = None,
        n_samples: int | None = None,
        t0_s: float = 0.0,
        gain: float | None = None,
        axis_spread_deg: float = 0.0,
        imu: ImuModel | None = None,
        person: PersonWalk | None = None,
    ) -> None:
        if not isinstance(scene, Scene):
            raise EmulatorError(f"scene must be a Scene, got {type(scene).__name__}")
        if (receiver_m is None) == (path is None):
            raise EmulatorError("give exactly one of receiver_m and path")
        rate = _real("rate_hz", rate_hz)
        if not rate > 0:
            raise EmulatorError(f"rate_hz must be positive, got {rate}")
        fs = scene.signal.adc_rate_hz
        if n_samples is None:
            n_samples = int(round(0.05 * fs))
        if isinstance(n_samples, bool) or not isinstance(n_samples, int) or not 0 < n_samples <= 2**24:
            raise EmulatorError(f"n_samples must be an int in [1, 16777216], got {n_samples!r}")
        t0 = _real("t0_s", t0_s)
        if not -1.0 < t0 < 1.0:
            raise EmulatorError(f"t0_s must be within +-1 s, got {t0}")
        if gain is not None and not _real("gain", gain) > 0:
            raise EmulatorError(f"gain must be positive, got {gain}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise EmulatorError(f"seed must be a non-negative int or None, got {seed!r}")
        spread = _real("axis_spread_deg", axis_spread_deg)
        if not 0.0 <= spread <= 180.0:
            raise EmulatorError(f"axis_spread_deg must be in [0, 180], got {spread}")
        if imu is not None and not isinstance(imu, ImuModel):
            raise EmulatorError(f"imu must be an ImuModel or None, got {type(imu).__name__}")
        self._spread = spread
        self._imu = imu
        self._person = person
        self._axis_rng = np.random.default_rng(None if seed is None else [seed, _AXIS_STREAM])
        self._rate = rate
        self._n = n_samples
        self._t0_s = t0
        self._gain = None if gain is None else float(gain)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()  # guards _state
        self._gen_lock = threading.Lock()  # serialises next_frames (rng, seq)
        self._seq = 0
        axis = self._axis(scene, receiver_axis)
        rx: np.ndarray | None = None
        rpath: ReceiverPath | None = None
        if path is not None:
            rpath = self._path(scene, path, at_end)
        elif receiver_m is not None:
            rx = self._check_position(scene, receiver_m)
        self._state = _State(synth=Synthesiser(scene, n_samples=n_samples), receiver_m=rx,
                             path=rpath, axis=axis, snr_db=_snr(snr_db))

    # ------------------------------------------------------------------ validation

    @staticmethod
    def _check_position(scene: Scene, position_m: ArrayLike) -> np.ndarray:
        x = _vector("receiver position", position_m)
        size = np.asarray(scene.room.size_m, dtype=float)
        if np.any(x < 0) or np.any(x > size):
            raise EmulatorError(f"receiver {x.tolist()} is outside the room {size.tolist()}")
        if np.allclose(x, scene.base_position_m):
            raise EmulatorError(f"receiver {x.tolist()} is at the base station")
        return x

    @staticmethod
    def _axis(scene: Scene, axis: ArrayLike | None) -> np.ndarray:
        if axis is None:
            return np.asarray(scene.receiver_axis, dtype=float)
        v = _vector("receiver axis", axis)
        n = float(np.linalg.norm(v))
        if n < 1e-12:
            raise EmulatorError("receiver axis must not be the zero vector")
        return v / n

    @staticmethod
    def _path(scene: Scene, path: ReceiverPath | str | os.PathLike[str], at_end: AtEnd
              ) -> ReceiverPath:
        if isinstance(path, ReceiverPath):
            p = path
        elif isinstance(path, str | os.PathLike):
            p = load_path(path, at_end=at_end)
        else:
            raise EmulatorError(f"path must be a ReceiverPath or a file name, got {path!r}")
        p.check_inside(scene.room.size_m, avoid=scene.base_position_m)
        return p

    # ------------------------------------------------------------------ inspection

    @property
    def scene(self) -> Scene:
        """The scene with the current air."""
        return self._state.synth.scene

    @property
    def rate_hz(self) -> float:
        return self._rate

    @property
    def seq(self) -> int:
        """Sequence number of the next capture."""
        return self._seq

    @property
    def n_samples(self) -> int:
        return self._n

    @property
    def snr_db(self) -> float | None:
        return self._state.snr_db

    @property
    def path(self) -> ReceiverPath | None:
        return self._state.path

    def receiver(self, seq: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position, axis) of capture ``seq`` (the next one by default)."""
        st = self._state
        return self._position(st, self._seq if seq is None else seq).copy(), st.axis.copy()

    def _position(self, st: _State, seq: int) -> np.ndarray:
        if st.receiver_m is not None:
            return st.receiver_m
        if st.path is None:  # unreachable: the constructor and setters set one of them
            raise EmulatorError("emulator has neither a receiver position nor a path")
        return st.path.position(seq, self._rate)

    # ------------------------------------------------------------------ setters (thread-safe)

    def set_receiver(self, position_m: ArrayLike, axis: ArrayLike | None = None) -> None:
        """Put the receiver at ``position_m`` (inside the room), leaving any path.

        ``axis`` None keeps the current pointing direction. Takes effect from
        the next capture. Raises :class:`EmulatorError` for a bad pose.
        """
        with self._lock:
            st = self._state
            x = self._check_position(st.synth.scene, position_m)
            v = st.axis if axis is None else self._axis(st.synth.scene, axis)
            self._state = _State(st.synth, x, None, v, st.snr_db)

    def set_path(self, path: ReceiverPath | str | os.PathLike[str], *, at_end: AtEnd = "loop"
                 ) -> None:
        """Follow ``path`` from the next capture (its time counts from capture 0)."""
        with self._lock:
            st = self._state
            p = self._path(st.synth.scene, path, at_end)
            self._state = _State(st.synth, None, p, st.axis, st.snr_db)

    def set_air(self, temperature_c: float | None = None, humidity_pct: float | None = None) -> None:
        """Change the air (None keeps a value); rebuilds the ray model (speed, absorption)."""
        changes: dict[str, float] = {}
        for name, value, (lo, hi) in (("temperature_c", temperature_c, TEMPERATURE_RANGE_C),
                                      ("humidity_pct", humidity_pct, HUMIDITY_RANGE_PCT)):
            if value is None:
                continue
            v = _real(name, value)
            if not lo <= v <= hi:
                raise EmulatorError(f"{name} must be in [{lo}, {hi}], got {v}")
            changes[name] = v
        if not changes:
            return
        with self._lock:
            st = self._state
            synth = st.synth.with_air(**changes)
            self._state = _State(synth, st.receiver_m, st.path, st.axis, st.snr_db)

    def set_snr(self, snr_db: float | None) -> None:
        """Peak-to-noise ratio of later captures in dB (None or inf: no noise)."""
        snr = _snr(snr_db)
        with self._lock:
            st = self._state
            self._state = _State(st.synth, st.receiver_m, st.path, st.axis, snr)

    # ------------------------------------------------------------------ production

    def next_frames(self) -> tuple[AnnotationFrame, CaptureFrame]:
        """Synthesise the next capture: ``(annotation, capture)``, seq incremented.

        The annotation's data: ``seq``, ``truth_m`` (position), ``axis``,
        ``snr_db`` (None: no noise), ``temperature_c``, ``humidity_pct``,
        ``scene`` (name), ``t_s`` (``seq / rate_hz``) and ``source``.
        """
        with self._gen_lock:
            st = self._state  # one consistent snapshot for the whole capture
            seq = self._seq
            x = self._position(st, seq)
            scene = st.synth.scene
            air = scene.air
            axis = (st.axis if not self._spread
                    else random_axis_in_cone(st.axis, self._spread, self._axis_rng))
            imu = None if self._imu is None else self._imu.reading(axis)
            synth = st.synth
            if self._person is not None:  # the world with the person where it is now
                synth = synth.with_obstacles(self._person.obstacle(seq, self._rate))
            samples = synth.samples(x, axis=axis, snr_db=st.snr_db, rng=self._rng,
                                    t0_s=self._t0_s, gain=self._gain)
            self._seq = (seq + 1) % _SEQ_MOD
        data: dict[str, Any] = {
            "seq": seq,
            "truth_m": [float(c) for c in x],
            "axis": [float(c) for c in axis],
            "snr_db": st.snr_db,
            "temperature_c": float(air.temperature_c),
            "humidity_pct": float(air.humidity_pct),
            "scene": scene.name,
            "t_s": seq / self._rate,
            "source": "workbench emulate",
        }
        if self._person is not None:
            data["person_m"] = [float(c) for c in self._person.position(seq, self._rate)]
        capture = CaptureFrame(
            seq=seq, sample_rate_hz=int(scene.signal.adc_rate_hz),
            t0_ns=int(round(self._t0_s * 1e9)), samples=samples, adc_bits=12,
            temperature_c=float(air.temperature_c), humidity_pct=float(air.humidity_pct),
            orientation=imu)
        return AnnotationFrame(seq=seq, data=data), capture

    def __repr__(self) -> str:
        st = self._state
        where = "path" if st.receiver_m is None else st.receiver_m.tolist()
        return f"Emulator({st.synth.scene.name!r}, receiver={where}, rate_hz={self._rate}, seq={self._seq})"


class EmulatorSource(QueuedSource):
    """An :class:`Emulator` as a :class:`~workbench.capture.CaptureSource`, in-process.

    A background thread makes one capture every ``1 / rate_hz`` seconds (a
    drift-free schedule that does not burst to catch up after a stall) and puts
    its annotation, then the capture, into a bounded queue (a slow consumer
    loses the oldest captures, counted in ``stats.dropped_captures``).
    ``max_frames`` stops after that many captures; the source then closes once
    they are consumed. :meth:`set_receiver`, :meth:`set_air`, :meth:`set_snr`
    and :meth:`set_path` are the emulator's, thread-safe, effective from the
    next capture made. ``axis_spread_deg`` and ``imu`` are the
    :class:`Emulator`'s (random receiver axes within a cone; an emulated IMU's
    orientation in every capture).
    """

    def __init__(
        self,
        scene: Scene,
        *,
        receiver_m: ArrayLike | None = None,
        receiver_axis: ArrayLike | None = None,
        rate_hz: float = 10.0,
        snr_db: float | None = 30.0,
        seed: int | None = None,
        path: ReceiverPath | str | os.PathLike[str] | None = None,
        at_end: AtEnd = "loop",
        max_queue: int = 64,
        max_frames: int | None = None,
        n_samples: int | None = None,
        axis_spread_deg: float = 0.0,
        imu: ImuModel | None = None,
    ) -> None:
        if max_frames is not None and (
            isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 1
        ):
            raise EmulatorError(f"max_frames must be a positive int or None, got {max_frames!r}")
        self._emulator = Emulator(scene, receiver_m=receiver_m, receiver_axis=receiver_axis,
                                  path=path, at_end=at_end, rate_hz=rate_hz, snr_db=snr_db,
                                  seed=seed, n_samples=n_samples,
                                  axis_spread_deg=axis_spread_deg, imu=imu)
        self._queue = FrameQueue(max_queue)
        self._period = 1.0 / self._emulator.rate_hz
        self._max_frames = max_frames
        self._cond = threading.Condition()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = SourceState.IDLE
        self._made = 0
        self._delivered = 0
        self._last_error: str | None = None

    # ------------------------------------------------------------------ the emulator's controls

    @property
    def emulator(self) -> Emulator:
        return self._emulator

    def set_receiver(self, position_m: ArrayLike, axis: ArrayLike | None = None) -> None:
        """:meth:`Emulator.set_receiver`, from the next capture made."""
        self._emulator.set_receiver(position_m, axis)

    def set_path(self, path: ReceiverPath | str | os.PathLike[str], *, at_end: AtEnd = "loop"
                 ) -> None:
        """:meth:`Emulator.set_path`, from the next capture made."""
        self._emulator.set_path(path, at_end=at_end)

    def set_air(self, temperature_c: float | None = None, humidity_pct: float | None = None) -> None:
        """:meth:`Emulator.set_air`, from the next capture made."""
        self._emulator.set_air(temperature_c, humidity_pct)

    def set_snr(self, snr_db: float | None) -> None:
        """:meth:`Emulator.set_snr`, from the next capture made."""
        self._emulator.set_snr(snr_db)

    # ------------------------------------------------------------------ CaptureSource

    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def stats(self) -> SourceStats:
        with self._cond:
            made = self._made
            return SourceStats(
                state=self._state,
                decoder=DecodeStats(frames=2 * made, captures=made, annotations=made),
                delivered=self._delivered,
                queued=len(self._queue),
                dropped_captures=self._queue.dropped_captures,
                dropped_annotations=self._queue.dropped_annotations,
                last_error=self._last_error,
            )

    def start(self) -> None:
        """Start producing (idempotent). A stopped source cannot restart."""
        with self._cond:
            if self._state is SourceState.CLOSED:
                raise CaptureError("emulator source is closed and cannot be restarted")
            if self._thread is not None:
                return
            self._thread = threading.Thread(target=self._run, name="EmulatorSource", daemon=True)
            self._set_state(SourceState.CONNECTED)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop producing and join the thread; queued frames stay available to :meth:`get`."""
        self._stop_event.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        with self._cond:
            self._set_state(SourceState.CLOSED)
        self._queue.close()

    @property
    def running(self) -> bool:
        """True while the producer thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def __repr__(self) -> str:
        return f"EmulatorSource({self._emulator!r}, state={self._state.value})"

    # ------------------------------------------------------------------ producer thread

    def _set_state(self, state: SourceState) -> None:  # with self._cond held
        if self._state is state or self._state is SourceState.CLOSED:
            return
        self._state = state
        self._cond.notify_all()

    def _run(self) -> None:
        due = time.monotonic()
        try:
            while not self._stop_event.is_set():
                if self._max_frames is not None and self._made >= self._max_frames:
                    break
                wait = due - time.monotonic()
                if wait > 0 and self._stop_event.wait(wait):
                    break
                annotation, capture = self._emulator.next_frames()
                self._queue.put(annotation)
                self._queue.put(capture)
                with self._cond:
                    self._made += 1
                due = max(due + self._period, time.monotonic())
        except Exception as exc:  # reported through stats; the program goes on
            with self._cond:
                self._last_error = f"emulator failed: {exc!r}"
        finally:
            with self._cond:
                self._set_state(SourceState.CLOSED)
            self._queue.close()


def emulator_frames(emulator: Emulator, count: int) -> list[tuple[AnnotationFrame, CaptureFrame]]:
    """The next ``count`` captures of ``emulator`` (a convenience for tests and benchmarks)."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise EmulatorError(f"count must be a non-negative int, got {count!r}")
    return [emulator.next_frames() for _ in range(count)]
