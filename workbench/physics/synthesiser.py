"""The synthesiser: a scene's model turned into raw captures, the counterpart of the locator.

:class:`Synthesiser` builds once what does not depend on the receiver (the
ray model's image sources and beam tables, the per-ray waveform's oversampled
table) and then makes one capture per call with
:func:`~workbench.physics.synth.synthesise_capture` (paper eqs. 2-3).
:meth:`Synthesiser.capture` returns a :class:`Capture`: the samples together
with the truth they were made from, so a capture can be located
(``Locator(scene).locate(capture)``) and the answer scored without carrying
the truth around separately. :meth:`Synthesiser.samples` is the same
synthesis with a caller's running random generator, for the device emulator
and the evaluation sets, which draw many captures from one stream.

Why here, in the physics layer: everything a capture needs is physics (the
ray model and the transducers' waveform, :mod:`workbench.physics.synth`); the
signature chain's template *is* ``ray_waveform(scene)`` too, so nothing from
:mod:`workbench.dsp` is needed. The locator (match layer) may depend on this
module; the capture layer (bytes and frames) does not, and a recorded
:class:`~workbench.capture.CaptureFrame` offers the same ``samples`` and
``sample_rate_hz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..scene import Obstacle, Scene
from .rays import RayModel
from .synth import OVERSAMPLE, oversampled_template, synthesise_capture
from .transducer import ray_waveform

__all__ = ["Capture", "Synthesiser"]


@dataclass(frozen=True, eq=False)
class Capture:
    """One synthesised capture and the truth it was made from.

    The first three fields are what any capture has (and what
    :meth:`workbench.match.Locator.locate` reads); the rest record how it was
    made. New optional fields go at the end with a default, so positional
    construction keeps working.

    Attributes
    ----------
    samples : np.ndarray [shape=(n,), int16]
        Raw ADC samples, read-only; sample ``k`` is at ``t0_s + k / sample_rate_hz``.
    sample_rate_hz : int
        ADC rate, Hz.
    t0_s : float
        Time of sample 0 after the emission, s.
    position_m : np.ndarray [shape=(3,)]
        True receiver position, m.
    axis : np.ndarray [shape=(3,)]
        True receiver pointing direction (unit vector).
    snr_db : float or None
        Peak-to-noise-RMS ratio of the synthesis, dB (None: no noise).
    seed : int
        Seed of the noise; ``None`` given to :meth:`Synthesiser.capture` is
        replaced by the fresh entropy drawn, so every capture can be remade.
        None only for captures made with a caller's generator.
    temperature_c, humidity_pct : float
        Air of the scene that synthesised the capture.
    scene : str
        Name of that scene.
    """

    samples: np.ndarray
    sample_rate_hz: int
    t0_s: float
    position_m: np.ndarray
    axis: np.ndarray
    snr_db: float | None
    seed: int | None
    temperature_c: float = 20.0
    humidity_pct: float = 50.0
    scene: str = ""

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.samples.shape[0])

    @property
    def duration_s(self) -> float:
        """Length of the capture, s."""
        return self.n_samples / self.sample_rate_hz

    def error_m(self, position_m: ArrayLike | None) -> float:
        """Distance from ``position_m`` to the true position, m (nan for None).

        Examples
        --------
        >>> import workbench as wb
        >>> cap = wb.Synthesiser(wb.load_scene("dijk2003-office")).capture([2.6, 1.7, 1.27], seed=1)
        >>> cap.error_m([2.6, 1.7, 1.28])
        0.01...
        """
        if position_m is None:
            return math.nan
        return float(np.linalg.norm(np.asarray(position_m, dtype=float) - self.position_m))


def _vector3(name: str, value: ArrayLike) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be 3 finite numbers, got {value!r}")
    return v


class Synthesiser:
    """Raw captures of one scene's model: the counterpart of :class:`~workbench.match.Locator`.

    Parameters
    ----------
    scene : Scene
        The world the captures are made in (it may differ from the scene a
        locator is given, to study model mismatch).
    n_samples : int, optional
        Samples per capture; 50 ms at the scene's ADC rate by default
        (12,500 at 250 kHz).
    max_distance_m : float
        Longest ray synthesised, m.
    exact : bool
        Use the frequency-domain :func:`~workbench.physics.synth.clean_capture`
        (about 30x slower) instead of the time-domain table (error below 1e-4
        of the peak).

    Raises
    ------
    ParameterError
        For a non-positive ``n_samples`` or ``max_distance_m``.

    Examples
    --------
    >>> import workbench as wb
    >>> synth = wb.Synthesiser(wb.load_scene("dijk2003-office"))
    >>> cap = synth.capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
    >>> cap.samples.shape, cap.sample_rate_hz, cap.seed
    ((12500,), 250000, 1)
    >>> bool((synth.capture([2.6, 1.7, 1.27], seed=1).samples == cap.samples).all())
    True
    """

    def __init__(self, scene: Scene, *, n_samples: int | None = None, max_distance_m: float = 15.0,
                 exact: bool = False) -> None:
        if not isinstance(scene, Scene):
            raise ParameterError(f"scene must be a Scene, got {type(scene).__name__}")
        fs = scene.signal.adc_rate_hz
        n = int(round(0.05 * fs)) if n_samples is None else n_samples
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 < n <= 2**24:
            raise ParameterError(f"n_samples must be an int in [1, 16777216], got {n_samples!r}")
        if not (math.isfinite(max_distance_m) and max_distance_m > 0):
            raise ParameterError(f"max_distance_m must be positive, got {max_distance_m!r}")
        self._scene = scene
        self._n = int(n)
        self._max_distance = float(max_distance_m)
        self._exact = bool(exact)
        self._model = RayModel.build(scene, max_distance=self._max_distance)
        self._template = ray_waveform(scene)
        self._template.setflags(write=False)
        self._table = oversampled_template(self._template, factor=OVERSAMPLE)

    @property
    def scene(self) -> Scene:
        """The scene the captures are made in."""
        return self._scene

    @property
    def n_samples(self) -> int:
        """Samples per capture."""
        return self._n

    @property
    def model(self) -> RayModel:
        """The ray model of :attr:`scene` (read-only use)."""
        return self._model

    def with_air(self, **changes: float) -> Synthesiser:
        """A synthesiser of the same scene with other air, e.g. ``temperature_c=21.5``.

        Only the ray model is rebuilt (sound speed and absorption); the per-ray
        waveform does not depend on the air and is shared.

        Parameters
        ----------
        **changes : float
            Fields of :class:`~workbench.scene.Air`.

        Returns
        -------
        Synthesiser
        """
        new = object.__new__(Synthesiser)
        new.__dict__.update(self.__dict__)
        new._scene = self._scene.with_air(**changes)
        new._model = RayModel.build(new._scene, max_distance=self._max_distance)
        return new

    def with_obstacles(self, *extra: Obstacle) -> Synthesiser:
        """A synthesiser of the scene with more obstacles (a person walking through the world).

        The ray model is rebuilt; the per-ray waveform is shared. The obstacles
        are checked as :meth:`~workbench.scene.Scene.with_obstacles` does.
        """
        new = object.__new__(Synthesiser)
        new.__dict__.update(self.__dict__)
        new._scene = self._scene.with_obstacles(*extra)
        new._model = RayModel.build(new._scene, max_distance=self._max_distance)
        return new

    def _check(self, rx: ArrayLike, axis: ArrayLike | None) -> tuple[np.ndarray, np.ndarray]:
        x = _vector3("receiver position", rx)
        size = np.asarray(self._scene.room.size_m, dtype=float)
        if np.any(x < 0) or np.any(x > size):
            raise ParameterError(f"receiver {x.tolist()} is outside the room {size.tolist()}")
        if np.allclose(x, self._scene.base_position_m):
            raise ParameterError(f"receiver {x.tolist()} is at the base station")
        if axis is None:
            v = np.asarray(self._scene.receiver_axis, dtype=float)
        else:
            # validated, not normalised: the ray model normalises (once, so that the
            # samples are bit for bit those of synthesise_capture with the same axis)
            v = _vector3("receiver axis", axis)
            if float(np.linalg.norm(v)) < 1e-12:
                raise ParameterError("receiver axis must not be the zero vector")
        return x, v

    def samples(self, rx: ArrayLike, *, axis: ArrayLike | None = None, snr_db: float | None = 30.0,
                rng: np.random.Generator | int | None = None, t0_s: float = 0.0,
                gain: float | None = None, headroom: float = 0.7,
                n_samples: int | None = None) -> np.ndarray:
        """The raw samples of one capture, drawing the noise from ``rng``.

        Parameters
        ----------
        rx : array_like [shape=(3,)]
            Receiver position, m (inside the room).
        axis : array_like [shape=(3,)], optional
            Receiver pointing direction (any non-zero length); the scene's by default.
        snr_db : float or None
            Peak-to-noise-RMS ratio in dB (see :mod:`workbench.physics.synth`),
            None for no noise.
        rng : numpy.random.Generator or int or None
            Source of the noise; a Generator is advanced (one normal draw per
            sample), so a caller can make a reproducible stream of captures.
        t0_s : float
            Time of sample 0 after the emission, s.
        gain : float, optional
            ADC counts per model unit; None puts the clean peak at ``headroom``
            of full scale.
        headroom : float
            Fraction of full scale for the clean peak when ``gain`` is None.
        n_samples : int, optional
            Capture length; the synthesiser's by default.

        Returns
        -------
        np.ndarray [shape=(n_samples,), int16]

        Raises
        ------
        ParameterError
            For a receiver outside the room or at the base station, or a bad axis.

        Examples
        --------
        A stream of captures from one generator, as the emulator makes them:

        >>> import numpy as np, workbench as wb
        >>> synth = wb.Synthesiser(wb.load_scene("dijk2003-office"))
        >>> rng = np.random.default_rng(0)
        >>> first, second = (synth.samples([2.6, 1.7, 1.27], rng=rng) for _ in range(2))
        >>> first.dtype, bool((first == second).all())  # same pose, new noise
        (dtype('int16'), False)
        """
        x, v = self._check(rx, axis)
        if snr_db is not None and not math.isfinite(snr_db):
            raise ParameterError(f"snr_db must be finite or None, got {snr_db!r}")
        if not math.isfinite(t0_s):
            raise ParameterError(f"t0_s must be finite, got {t0_s!r}")
        return synthesise_capture(
            self._scene, x, n_samples=self._n if n_samples is None else n_samples, t0_s=t0_s,
            receiver_axis=v, snr_db=snr_db, gain=gain, rng=rng, max_distance=self._max_distance,
            model=self._model, template=self._template, table=self._table, headroom=headroom,
            exact=self._exact)

    def capture(self, rx: ArrayLike, *, axis: ArrayLike | None = None, snr_db: float | None = 30.0,
                seed: int | None = None, t0_s: float = 0.0) -> Capture:
        """One capture of a receiver at ``rx``, with its truth.

        Parameters
        ----------
        rx : array_like [shape=(3,)]
            Receiver position, m (inside the room).
        axis : array_like [shape=(3,)], optional
            Receiver pointing direction; the scene's by default.
        snr_db : float or None
            Peak-to-noise-RMS ratio in dB, None for no noise.
        seed : int, optional
            Noise seed; None draws fresh entropy (recorded in ``Capture.seed``).
        t0_s : float
            Time of sample 0 after the emission, s.

        Returns
        -------
        Capture
            Samples with the clean peak at 70 % of the 12-bit full scale.

        Raises
        ------
        ParameterError
            For a receiver outside the room or at the base station, a bad axis,
            seed or SNR.

        Examples
        --------
        >>> import workbench as wb
        >>> scene = wb.load_scene("dijk2003-office")
        >>> cap = wb.Synthesiser(scene).capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
        >>> cap.position_m.tolist(), cap.snr_db, cap.t0_s
        ([2.6, 1.7, 1.27], 30.0, 0.0)
        """
        if seed is None:
            seed = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        elif isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ParameterError(f"seed must be a non-negative int or None, got {seed!r}")
        x, v = self._check(rx, axis)
        y = self.samples(x, axis=v, snr_db=snr_db, rng=np.random.default_rng(int(seed)), t0_s=t0_s)
        v = v / np.linalg.norm(v)
        for arr in (y, x, v):
            arr.setflags(write=False)
        air = self._scene.air
        return Capture(samples=y, sample_rate_hz=int(self._scene.signal.adc_rate_hz),
                       t0_s=float(t0_s), position_m=x, axis=v,
                       snr_db=None if snr_db is None else float(snr_db), seed=int(seed),
                       temperature_c=float(air.temperature_c), humidity_pct=float(air.humidity_pct),
                       scene=self._scene.name)

    def __repr__(self) -> str:
        return f"Synthesiser({self._scene.name!r}, n_samples={self._n})"

