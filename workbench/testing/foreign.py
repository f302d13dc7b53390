"""A capture simulator that is not the project's: pyroomacoustics geometry, its own acoustics.

The project's synthesiser (``workbench.physics``) agrees with the project's model by
construction. This one is written separately, for tests and benchmarks:

- image sources, their orders and the product of reflection factors along each path
  come from pyroomacoustics' shoebox image source model (a test dependency), pruned
  to paths of at most ``max_distance_m`` (15 m);
- each path is unfolded through its reflection points, and obstacles (boxes and
  trimesh meshes) block any path with a segment through them; obstacle faces add
  first-order specular reflections of the direct sound;
- the per-ray amplitude is Gamma_path x D_T x D_R / d x 10^(-alpha d / 20) (the
  paper's eq. 2 with eq. 1's beampattern), but evaluated per frequency: the piston's
  ka and the ISO 9613-1 absorption follow the frequency over the burst's band
  (``narrowband=True`` takes both at the carrier, as the paper does);
- the waveform is the sampled burst through two analog resonators
  (:func:`scipy.signal.freqs`), each ray delayed exactly in the frequency domain;
- white noise at ``snr_db`` = 20 log10(peak / noise RMS) at the ADC, a random gain
  (clean peak at 20-90 % of full scale unless given), 12-bit rounding and clipping.

>>> world = World.from_scene(load_scene("dijk2003-office"))      # doctest: +SKIP
>>> cap = world.capture([2.0, 3.0, 1.2], snr_db=30, seed=1)      # doctest: +SKIP
>>> Locator(scene).locate(cap.samples, t0_s=cap.t0_s)            # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sfft

from ..errors import ParameterError
from ..scene import Air, Room, Scene, Signal, Transducer
from . import _acoustics as ac
from ._geometry import (
    BoxObstacle,
    ImageSet,
    MeshObstacle,
    Obstacle,
    obstacle_reflections,
    pra_images,
    segments_blocked,
    unfold,
)

__all__ = ["Resonator", "World", "ForeignCapture", "Rays", "BoxObstacle", "MeshObstacle",
           "random_world", "mismatched_office", "random_axis_in_cone", "tilted", "walk",
           "random_positions", "furnished_office", "person", "capture_set"]

Vec3 = tuple[float, float, float]


def _vec(v: ArrayLike, n: int = 3) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size != n or not np.all(np.isfinite(a)):
        raise ParameterError(f"expected {n} finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


def _unit(v: ArrayLike) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(a)
    if not n > 0:
        raise ParameterError(f"an axis must not be the zero vector, got {v!r}")
    return a / n


@dataclass(frozen=True)
class Resonator:
    """A transducer: second-order resonance (centre, Q) and a circular piston aperture."""

    center_hz: float = 40000.0
    q: float = 12.0
    piston_radius_m: float = 0.005


@dataclass(frozen=True)
class Rays:
    """The arrivals at one receiver (for inspection and tests), sorted by path length.

    length_m, gamma, cos_tx, cos_rx : (N,). order : (N,) reflection order (-1 for
    an obstacle reflection). source_m : (N, 3) image position (the mirrored source for
    obstacle reflections). wall_counts : (N, 6) reflections per surface from the
    unfolded path. label : per ray, e.g. "z0 x1" or "obstacle:table".
    blocked_m : lengths of the room paths that obstacles blocked.
    """

    length_m: np.ndarray
    gamma: np.ndarray
    cos_tx: np.ndarray
    cos_rx: np.ndarray
    order: np.ndarray
    source_m: np.ndarray
    wall_counts: np.ndarray
    label: tuple[str, ...]
    blocked_m: np.ndarray
    los_blocked: bool


@dataclass(frozen=True)
class ForeignCapture:
    """One simulated capture: raw ADC samples as the project's Locator takes them.

    samples : (n,) int16, signed 12-bit values. Sample k is at t0_s + k / sample_rate_hz
    after emission. position_m, axis : the truth. gain : ADC counts per model unit.
    extra_obstacles : the per-capture obstacles it was synthesised with.
    """

    samples: np.ndarray
    sample_rate_hz: float
    t0_s: float
    position_m: np.ndarray
    axis: np.ndarray
    snr_db: float | None
    gain: float
    los_blocked: bool
    n_rays: int
    extra_obstacles: tuple[Obstacle, ...] = ()


@dataclass(frozen=True, eq=False)
class World:
    """The true state of a room that the foreign simulator synthesises captures in.

    Surfaces of ``reflection`` in workbench.scene.SURFACES order (x0 x1 y0 y1 z0 z1),
    pressure reflection factors. Axes are normalised on construction.
    """

    room_m: Vec3 = (3.73, 7.70, 2.97)
    reflection: tuple[float, ...] = (1.0,) * 6
    temperature_c: float = 20.0
    humidity_pct: float = 50.0
    pressure_kpa: float = 101.325
    base_position_m: Vec3 = (0.95, 0.04, 2.95)
    base_axis: Vec3 = (0.0, 0.8, -0.6)
    receiver_axis: Vec3 = (0.0, -1.0, 0.0)
    transmitter: Resonator = field(default_factory=Resonator)
    receiver: Resonator = field(default_factory=Resonator)
    carrier_hz: float = 40000.0
    burst_cycles: int = 10
    adc_rate_hz: int = 250000
    n_samples: int = 12500
    adc_bits: int = 12
    obstacles: tuple[Obstacle, ...] = ()
    max_distance_m: float = 15.0
    narrowband: bool = False
    sound_speed_m_s: float | None = None  # override the ISO formula of the temperature

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "room_m", _vec(self.room_m))
        set_(self, "reflection", _vec(self.reflection, 6))
        set_(self, "base_position_m", _vec(self.base_position_m))
        set_(self, "base_axis", tuple(_unit(self.base_axis)))
        set_(self, "receiver_axis", tuple(_unit(self.receiver_axis)))
        set_(self, "obstacles", tuple(self.obstacles))
        if min(self.room_m) <= 0:
            raise ParameterError(f"room_m must be positive, got {self.room_m}")
        if not all(0 <= g <= 1 for g in self.reflection):
            raise ParameterError(f"reflection factors must be in [0, 1], got {self.reflection}")
        if not all(0 < p < s for p, s in zip(self.base_position_m, self.room_m, strict=True)):
            raise ParameterError(f"base station {self.base_position_m} is not inside the room")
        if self.carrier_hz >= self.adc_rate_hz / 2:
            raise ParameterError("carrier_hz must be below the ADC Nyquist rate")
        for ob in self.obstacles:
            if not isinstance(ob, BoxObstacle | MeshObstacle):
                raise ParameterError(f"obstacles must be BoxObstacle or MeshObstacle, got {ob!r}")
            if ob.contains(np.asarray(self.base_position_m)):
                raise ParameterError(f"the base station is inside obstacle {ob.name!r}")

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_scene(cls, scene: Scene, **overrides: Any) -> World:
        """The world a scene describes (resonator transducers only), with fields overridden.

        The scene's obstacles (boxes and meshes) become this simulator's own obstacles.
        """
        for t in (scene.transmitter, scene.receiver):
            if t.kind != "resonator":
                raise ParameterError("the foreign simulator models resonator transducers only, "
                                     f"got kind={t.kind!r}")
        kw: dict[str, Any] = dict(
            room_m=scene.room.size_m, reflection=scene.room.reflection,
            temperature_c=scene.air.temperature_c, humidity_pct=scene.air.humidity_pct,
            pressure_kpa=scene.air.pressure_kpa, base_position_m=scene.base_position_m,
            base_axis=scene.base_axis, receiver_axis=scene.receiver_axis,
            transmitter=Resonator(scene.transmitter.center_hz, scene.transmitter.q,
                                  scene.transmitter.piston_radius_m),
            receiver=Resonator(scene.receiver.center_hz, scene.receiver.q, scene.receiver.piston_radius_m),
            carrier_hz=scene.signal.carrier_hz, burst_cycles=scene.signal.burst_cycles,
            adc_rate_hz=scene.signal.adc_rate_hz, n_samples=int(round(0.05 * scene.signal.adc_rate_hz)))
        obstacles: list[Obstacle] = []
        for ob in getattr(scene, "obstacles", ()):  # the scene's furniture, as this simulator's own
            if ob.kind == "box":
                obstacles.append(BoxObstacle(ob.min_m, ob.max_m, reflection=ob.reflection, name=ob.name))
            else:
                import trimesh

                mesh = trimesh.Trimesh(vertices=np.asarray(ob.vertices, float), faces=np.asarray(ob.faces),
                                       process=False)
                obstacles.append(MeshObstacle(mesh, reflection=ob.reflection, name=ob.name))
        kw["obstacles"] = tuple(obstacles)
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ParameterError(f"unknown World field {sorted(unknown)[0]!r}")
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes: Any) -> World:
        """A copy with some fields changed (the copy has its own caches)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def mismatched_office(cls, scene: Scene | None = None) -> World:
        """Issue 10's mismatched office; see :func:`mismatched_office`."""
        return mismatched_office(scene)

    def as_scene(self, base_scene: Scene) -> Scene:
        """A workbench Scene with this world's true room-wide parameters.

        The obstacles are the base scene's (the world's are not converted back); the receiver axis
        is the world's default axis, the signature rate the base scene's.
        """
        def tr(r: Resonator) -> Transducer:
            return Transducer(kind="resonator", piston_radius_m=r.piston_radius_m,
                              center_hz=r.center_hz, q=r.q)

        sig = Signal(carrier_hz=self.carrier_hz, burst_cycles=self.burst_cycles,
                     adc_rate_hz=self.adc_rate_hz, signature_rate_hz=base_scene.signal.signature_rate_hz)
        g = self.reflection
        room = Room(size_m=self.room_m, reflection=(g[0], g[1], g[2], g[3], g[4], g[5]))
        return base_scene.replace(
            name=f"{base_scene.name} (true world)", room=room,
            air=Air(self.temperature_c, self.humidity_pct, self.pressure_kpa),
            base_position_m=self.base_position_m, base_axis=self.base_axis,
            receiver_axis=self.receiver_axis, transmitter=tr(self.transmitter),
            receiver=tr(self.receiver), signal=sig)

    # ------------------------------------------------------------------ cached parts

    @functools.cached_property
    def images(self) -> ImageSet:
        """pyroomacoustics' image sources of this world (computed once per World)."""
        return pra_images(np.asarray(self.room_m), np.asarray(self.reflection),
                          np.asarray(self.base_position_m), max_distance=self.max_distance_m)

    @property
    def speed_m_s(self) -> float:
        if self.sound_speed_m_s is not None:
            return float(self.sound_speed_m_s)
        return ac.iso_sound_speed(self.temperature_c)

    @functools.cached_property
    def _spectrum(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(nfft, band bins (K,), W(f) = U H_T H_R at those bins (K,)) at the ADC rate."""
        fs = float(self.adc_rate_hz)
        nfft = sfft.next_fast_len(self.n_samples + 4096)
        f = np.arange(nfft // 2 + 1) * fs / nfft
        w = (ac.burst_dtft(nfft, carrier_hz=self.carrier_hz, cycles=self.burst_cycles, rate_hz=fs)
             * ac.resonator_response(f, center_hz=self.transmitter.center_hz, q=self.transmitter.q,
                                     carrier_hz=self.carrier_hz)
             * ac.resonator_response(f, center_hz=self.receiver.center_hz, q=self.receiver.q,
                                     carrier_hz=self.carrier_hz))
        w[0] = 0.0
        if nfft % 2 == 0:
            w[-1] = 0.0  # no energy at Nyquist: keeps the real signal exact
        bins = np.flatnonzero(np.abs(w) > 1e-5 * np.abs(w).max())
        return nfft, bins, w[bins]

    # ------------------------------------------------------------------ rays

    def rays(self, position_m: ArrayLike, *, extra_obstacles: tuple[Obstacle, ...] = ()) -> Rays:
        """Every path of at most ``max_distance_m`` from the base station to ``position_m``."""
        x = np.asarray(_vec(position_m))
        size = np.asarray(self.room_m)
        if not np.all((x > 0) & (x < size)):
            raise ParameterError(f"receiver {x.tolist()} is not inside the room {list(self.room_m)}")
        obstacles = tuple(self.obstacles) + tuple(extra_obstacles)
        for ob in obstacles:
            if ob.contains(x):
                raise ParameterError(f"receiver {x.tolist()} is inside obstacle {ob.name!r}")
        src = np.asarray(self.base_position_m)
        axis_t = np.asarray(self.base_axis)
        im = self.images
        d_vec = x[None, :] - im.positions
        length = np.linalg.norm(d_vec, axis=1)
        keep = np.flatnonzero((length <= self.max_distance_m) & (im.gamma > 0))
        lengths, gammas, cos_t, cos_r, orders, sources, counts, labels, blocked = \
            [], [], [], [], [], [], [], [], []
        los_blocked = False
        for i in keep:
            pts, walls = unfold(im.positions[i], x, size)
            if walls.size != im.order[i]:
                raise RuntimeError(f"unfolding found {walls.size} reflections for an image of order "
                                   f"{im.order[i]}")
            poly = np.vstack([src, pts, x])
            if obstacles and segments_blocked(poly[:-1], poly[1:], obstacles).any():
                blocked.append(length[i])
                los_blocked |= im.order[i] == 0
                continue
            first = poly[1] - poly[0]
            last = poly[-1] - poly[-2]
            lengths.append(length[i])
            gammas.append(im.gamma[i])
            cos_t.append(float(first @ axis_t / np.linalg.norm(first)))
            cos_r.append(last / np.linalg.norm(last))  # arrival direction, resolved per capture
            orders.append(int(im.order[i]))
            sources.append(im.positions[i])
            counts.append(np.bincount(walls, minlength=6))
            labels.append(" ".join(("x0", "x1", "y0", "y1", "z0", "z1")[w] for w in walls) or "LoS")
        for r in obstacle_reflections(src, x, obstacles):
            if r.reflection == 0 or r.length_m > self.max_distance_m:
                continue
            first = r.point - src
            last = x - r.point
            lengths.append(r.length_m)
            gammas.append(r.reflection)
            cos_t.append(float(first @ axis_t / np.linalg.norm(first)))
            cos_r.append(last / np.linalg.norm(last))
            orders.append(-1)
            sources.append(x - last / np.linalg.norm(last) * r.length_m)  # the mirrored source
            counts.append(np.zeros(6, dtype=int))
            labels.append(f"obstacle:{r.name}")
        order = np.argsort(lengths, kind="stable")
        arrive = np.asarray(cos_r, float).reshape(-1, 3)[order]
        return Rays(length_m=np.asarray(lengths, float)[order], gamma=np.asarray(gammas, float)[order],
                    cos_tx=np.asarray(cos_t, float)[order], cos_rx=arrive,
                    order=np.asarray(orders, int)[order],
                    source_m=np.asarray(sources, float).reshape(-1, 3)[order],
                    wall_counts=np.asarray(counts, int).reshape(-1, 6)[order],
                    label=tuple(labels[k] for k in order), blocked_m=np.sort(np.asarray(blocked, float)),
                    los_blocked=bool(los_blocked))

    # ------------------------------------------------------------------ capture

    def carrier_amplitudes(self, rays: Rays, *, axis: ArrayLike | None = None) -> np.ndarray:
        """(N,) amplitude of each ray at the carrier: Gamma D_T D_R / d 10^(-alpha d / 20) (eqs. 1-2).

        The narrow-band amplitude the project's ray model states per ray (for comparing ray
        lists); the captures themselves use the per-frequency form.
        """
        v = np.asarray(self.receiver_axis) if axis is None else _unit(axis)
        c = self.speed_m_s
        k = 2 * np.pi * self.carrier_hz / c
        alpha = float(ac.iso9613_alpha_db_per_m(self.carrier_hz, temperature_c=self.temperature_c,
                                                humidity_pct=self.humidity_pct,
                                                pressure_kpa=self.pressure_kpa))
        d = rays.length_m
        dt = ac.piston_casing_pattern(rays.cos_tx, k * self.transmitter.piston_radius_m)
        dr = ac.piston_casing_pattern(-(rays.cos_rx @ v) if d.size else np.zeros(0),
                                      k * self.receiver.piston_radius_m)
        return np.asarray(rays.gamma * dt * dr / d * 10.0 ** (-alpha * d / 20.0), dtype=float)

    def clean_capture(self, position_m: ArrayLike, *, axis: ArrayLike | None = None, t0_s: float = 0.0,
                      extra_obstacles: tuple[Obstacle, ...] = (), amp_step: int = 16
                      ) -> tuple[np.ndarray, Rays]:
        """Noise-free capture in model units (float64, (n_samples,)) and the rays it holds.

        amp_step : the per-ray amplitude (beampatterns, absorption) is evaluated on every
        amp_step-th frequency bin and interpolated; 1 evaluates it at every bin.
        """
        rays = self.rays(position_m, extra_obstacles=extra_obstacles)
        v = np.asarray(self.receiver_axis) if axis is None else _unit(axis)
        fs = float(self.adc_rate_hz)
        nfft, bins, w = self._spectrum
        f = bins * fs / nfft
        c = self.speed_m_s
        if self.narrowband:
            f_eval = np.full(1, self.carrier_hz)
        else:
            f_eval = f
        # The ray amplitudes vary slowly over frequency: evaluate them on every amp_step-th
        # band bin and interpolate linearly (error ~1e-5 of a ray's amplitude at 16; tested).
        n_b = bins.size
        seg: np.ndarray | None = None
        wt: np.ndarray | None = None
        if not self.narrowband and amp_step > 1 and n_b > 2 * amp_step:
            c_idx = np.unique(np.append(np.arange(0, n_b, amp_step), n_b - 1))
            f_eval = f[c_idx]
            j = np.arange(n_b)
            seg = np.minimum(np.searchsorted(c_idx, j, side="right") - 1, c_idx.size - 2)
            wt = (j - c_idx[seg]) / (c_idx[seg + 1] - c_idx[seg])
        alpha = ac.iso9613_alpha_db_per_m(f_eval, temperature_c=self.temperature_c,
                                          humidity_pct=self.humidity_pct, pressure_kpa=self.pressure_kpa)
        k = 2 * np.pi * f_eval / c
        acc = np.zeros(n_b, dtype=complex)
        cos_rx = -(rays.cos_rx @ v) if len(rays.length_m) else np.zeros(0)
        ka_t = k[None, :] * self.transmitter.piston_radius_m
        ka_r = k[None, :] * self.receiver.piston_radius_m
        for s in range(0, rays.length_m.size, 32):
            d = rays.length_m[s:s + 32, None]
            dt = ac.piston_casing_pattern(rays.cos_tx[s:s + 32, None], ka_t)
            dr = ac.piston_casing_pattern(cos_rx[s:s + 32, None], ka_r)
            amp = rays.gamma[s:s + 32, None] * dt * dr / d * 10.0 ** (-alpha[None, :] * d / 20.0)
            if seg is not None and wt is not None:
                amp = amp[:, seg] * (1.0 - wt) + amp[:, seg + 1] * wt
            tau = d / c - t0_s
            acc += np.sum(amp * np.exp(-2j * np.pi * f[None, :] * tau), axis=0)
        spec = np.zeros(nfft // 2 + 1, dtype=complex)
        spec[bins] = w * acc
        y = sfft.irfft(spec, nfft) * fs  # continuous spectrum -> samples
        return y[: self.n_samples], rays

    def capture(self, position_m: ArrayLike, *, axis: ArrayLike | None = None, snr_db: float | None = 30.0,
                seed: int | np.random.Generator | None = None, t0_s: float | tuple[float, float] = 0.0,
                extra_obstacles: tuple[Obstacle, ...] = (), gain: float | None = None,
                headroom: float | tuple[float, float] = (0.2, 0.9)) -> ForeignCapture:
        """One capture at ``position_m``: int16 samples of a signed ``adc_bits`` ADC.

        axis : receiver axis (the world's by default). snr_db : peak of the clean
        capture over the noise RMS, at the ADC (None: no noise, rounding only).
        t0_s : time of the first sample after emission, s; a pair (lo, hi) draws it
        uniformly (e.g. (0, 200e-6): sampling starts 0-200 us after emission).
        gain : ADC counts per model unit; by default the clean peak is put at
        ``headroom`` of full scale, a pair drawing it uniformly (an unknown gain).
        extra_obstacles : obstacles for this capture only (a person, the holder's body).
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        t0 = float(rng.uniform(*t0_s)) if isinstance(t0_s, tuple) else float(t0_s)
        v = np.asarray(self.receiver_axis) if axis is None else _unit(axis)
        clean, rays = self.clean_capture(position_m, axis=v, t0_s=t0, extra_obstacles=extra_obstacles)
        full = 2 ** (self.adc_bits - 1) - 1
        peak = float(np.max(np.abs(clean)))
        if gain is None:
            h = float(rng.uniform(*headroom)) if isinstance(headroom, tuple) else float(headroom)
            gain = h * full / peak if peak > 0 else 1.0
        y = clean * gain
        if snr_db is not None:
            y = y + rng.normal(0.0, peak * gain / 10.0 ** (snr_db / 20.0), size=y.shape)
        samples = np.clip(np.rint(y), -full - 1, full).astype(np.int16)
        return ForeignCapture(samples=samples, sample_rate_hz=float(self.adc_rate_hz), t0_s=t0,
                              position_m=np.asarray(position_m, float).reshape(3).copy(), axis=v,
                              snr_db=snr_db, gain=float(gain), los_blocked=rays.los_blocked,
                              n_rays=int(rays.length_m.size), extra_obstacles=tuple(extra_obstacles))


# ---------------------------------------------------------------------- worlds


def _load(name: str) -> Scene:
    from ..scene import load_scene

    return load_scene(name)


def mismatched_office(scene: Scene | None = None) -> World:
    """Issue 10's mismatched office, exactly.

    The shipped ``dijk2003-office`` scene (or ``scene``) with 21.5 C, 35 % RH, a room of
    3.74 x 7.69 x 2.975 m, a floor of Gamma 0.7, the transmitter resonance at 40.4 kHz and
    a receiver Q of 10. Per-capture parts of that test (the ~6 deg tilt, SNR 24 dB,
    sampling 0-200 us after emission) are options of :meth:`World.capture`.
    """
    base = World.from_scene(scene or _load("dijk2003-office"))
    refl = list(base.reflection)
    refl[4] = 0.7
    return base.replace(temperature_c=21.5, humidity_pct=35.0, room_m=(3.74, 7.69, 2.975),
                        reflection=tuple(refl),
                        transmitter=dataclasses.replace(base.transmitter, center_hz=40400.0),
                        receiver=dataclasses.replace(base.receiver, q=10.0))


def tilted(axis: ArrayLike, angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """``axis`` tilted by exactly ``angle_deg`` in a uniformly random direction."""
    a = _unit(axis)
    r = rng.normal(size=3)
    r -= (r @ a) * a
    r /= np.linalg.norm(r)
    t = np.radians(angle_deg)
    return np.cos(t) * a + np.sin(t) * r


def random_axis_in_cone(axis: ArrayLike, spread_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector uniformly distributed over the cone of half-angle ``spread_deg`` about ``axis``."""
    if not 0 <= spread_deg <= 180:
        raise ParameterError(f"spread_deg must be in [0, 180], got {spread_deg}")
    cos_t = rng.uniform(np.cos(np.radians(spread_deg)), 1.0)
    return tilted(axis, float(np.degrees(np.arccos(cos_t))), rng)


def random_world(scene: Scene, rng: np.random.Generator, *, scale: float = 1.0) -> World:
    """A world drawn at random around the scene's parameters (each uniform, times ``scale``).

    temperature +-1.5 C, humidity +-15 % RH (clipped to 0-100), each room dimension
    +-1 cm, each reflection factor +-0.1 (clipped to [0, 1]), each transducer's centre
    +-1 % and Q +-2, and the base station's axis tilted by 0.5-1.5 deg in a random
    direction.
    """
    base = World.from_scene(scene)

    def u(h: float) -> float:
        return float(rng.uniform(-h, h)) * scale

    def tr(r: Resonator) -> Resonator:
        return Resonator(center_hz=r.center_hz * (1 + u(0.01)), q=max(r.q + u(2.0), 1.0),
                         piston_radius_m=r.piston_radius_m)

    size = tuple(s + u(0.01) for s in base.room_m)
    refl = tuple(float(np.clip(g + u(0.1), 0.0, 1.0)) for g in base.reflection)
    tilt = float(rng.uniform(0.5, 1.5)) * scale
    return base.replace(
        temperature_c=base.temperature_c + u(1.5),
        humidity_pct=float(np.clip(base.humidity_pct + u(15.0), 0.0, 100.0)),
        room_m=size, reflection=refl, transmitter=tr(base.transmitter), receiver=tr(base.receiver),
        base_axis=tuple(tilted(base.base_axis, tilt, rng)))


# ---------------------------------------------------------------------- positions


def _free(world: World, p: np.ndarray, clearance: float, extra: tuple[Obstacle, ...] = ()) -> bool:
    for ob in tuple(world.obstacles) + tuple(extra):
        if isinstance(ob, BoxObstacle):
            if np.all(p > np.asarray(ob.min_m) - clearance) and np.all(p < np.asarray(ob.max_m) + clearance):
                return False
        else:  # a mesh: its bounding box, grown by the clearance (conservative)
            lo, hi = np.asarray(ob.mesh.bounds, float)
            if np.all(p > lo - clearance) and np.all(p < hi + clearance):
                return False
    return True


def random_positions(world: World, n: int, rng: np.random.Generator, *,
                     heights_m: tuple[float, float] = (1.0, 1.6), margin_m: float = 0.2,
                     clearance_m: float = 0.05) -> np.ndarray:
    """(n, 3) uniform random receiver positions, ``margin_m`` from the walls, clear of obstacles."""
    size = np.asarray(world.room_m)
    out: list[np.ndarray] = []
    while len(out) < n:
        p = np.array([rng.uniform(margin_m, size[0] - margin_m),
                      rng.uniform(margin_m, size[1] - margin_m), rng.uniform(*heights_m)])
        if _free(world, p, clearance_m):
            out.append(p)
    return np.array(out).reshape(n, 3)


def walk(world: World, n: int, rate_hz: float, speed_mps: float, rng: np.random.Generator, *,
         height_m: float = 1.2, margin_m: float = 0.4) -> np.ndarray:
    """(n, 3) positions of a smooth walk sampled at ``rate_hz``, at about ``speed_mps``.

    The heading turns smoothly (its rate a slowly varying random process), the walker
    turns away from walls (``margin_m``) and obstacles, and the hand height sways by a
    few centimetres about ``height_m``.
    """
    if n <= 0 or rate_hz <= 0 or speed_mps < 0:
        raise ParameterError("walk needs n > 0, rate_hz > 0 and speed_mps >= 0")
    size = np.asarray(world.room_m)
    dt = 1.0 / rate_hz
    lo, hi = np.full(2, margin_m), size[:2] - margin_m
    if np.any(hi <= lo):
        raise ParameterError("the room is too small for the walk's margin")
    p = None
    for _ in range(1000):
        cand = np.array([*rng.uniform(lo, hi), height_m])
        if _free(world, cand, 0.2):
            p = cand[:2]
            break
    if p is None:
        raise ParameterError("found no free starting point for the walk")
    heading = rng.uniform(0, 2 * np.pi)
    turn = 0.0
    phase = rng.uniform(0, 2 * np.pi)
    out = np.empty((n, 3))
    for i in range(n):
        z = height_m + 0.03 * np.sin(2 * np.pi * 0.9 * i * dt + phase)
        out[i] = (p[0], p[1], z)
        turn = 0.9 * turn + rng.normal(0.0, 0.6) * np.sqrt(dt)
        for _ in range(16):
            step = speed_mps * dt * np.array([np.cos(heading + turn * dt), np.sin(heading + turn * dt)])
            nxt = p + step
            if np.all(nxt >= lo) and np.all(nxt <= hi) and _free(world, np.array([*nxt, z]), 0.2):
                break
            heading += np.pi / 4 + rng.uniform(0, np.pi / 4)
        else:
            nxt = p
        heading += turn * dt
        p = nxt
    return out


def furnished_office(scene: Scene | None = None, *, mesh_shelf: bool = True) -> World:
    """Issue 13's furnished office: the shipped office (or ``scene``) with three pieces of furniture.

    A table top 1.2 x 0.8 m at 0.72-0.76 m (Gamma 0.6), a cabinet 0.45 x 1.2 x 1.9 m
    against the x = Lx wall (Gamma 0.5) and a low shelf 0.3 x 1.0 x 0.8 m against the
    x = 0 wall (Gamma 0.5; a trimesh box when ``mesh_shelf``, to exercise the mesh path).
    """
    import trimesh

    base = World.from_scene(scene or _load("dijk2003-office"))
    lx = base.room_m[0]
    table = BoxObstacle((1.4, 3.2, 0.72), (2.6, 4.0, 0.76), reflection=0.6, name="table")
    cabinet = BoxObstacle((lx - 0.47, 5.4, 0.0), (lx - 0.02, 6.6, 1.9), reflection=0.5, name="cabinet")
    lo, hi = (0.02, 4.4, 0.0), (0.32, 5.4, 0.8)
    shelf: Obstacle = (MeshObstacle(trimesh.creation.box(bounds=np.array([lo, hi])), 0.5, "shelf")
                       if mesh_shelf else BoxObstacle(lo, hi, reflection=0.5, name="shelf"))
    return base.replace(obstacles=(table, cabinet, shelf))


def person(x_m: float, y_m: float, *, facing: str = "y", reflection: float = 0.3,
           name: str = "person") -> BoxObstacle:
    """A standing person as a 0.45 x 0.30 x 1.80 m box centred at (x, y) on the floor.

    facing : "y" puts the 0.30 m depth along y (the body faces +-y), "x" along x.
    """
    w, d = (0.45, 0.30) if facing == "y" else (0.30, 0.45)
    return BoxObstacle((x_m - w / 2, y_m - d / 2, 0.0), (x_m + w / 2, y_m + d / 2, 1.80),
                       reflection=reflection, name=name)


def capture_set(world: World, n: int, seed: int | np.random.Generator, *,
                snr_db: float | tuple[float, float] = (24.0, 30.0), tilt_deg: float = 0.0,
                axis_spread_deg: float = 0.0, t0_s: float | tuple[float, float] = 0.0,
                heights_m: tuple[float, float] = (1.0, 1.6),
                extra_obstacles: tuple[Obstacle, ...] = ()) -> list[ForeignCapture]:
    """n captures at random positions (:func:`random_positions`) of ``world``, reproducible from ``seed``.

    snr_db : a value or a (lo, hi) range drawn uniformly per capture. tilt_deg : the world's
    receiver axis tilted by exactly this angle in a random direction; axis_spread_deg :
    uniform within that cone instead (issue 11). t0_s : as in :meth:`World.capture`.
    The gain is unknown (clean peak at 20-90 % of full scale).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    axis0 = np.asarray(world.receiver_axis)
    out = []
    for p in random_positions(world, n, rng, heights_m=heights_m):
        snr = float(rng.uniform(*snr_db)) if isinstance(snr_db, tuple) else float(snr_db)
        if axis_spread_deg > 0:
            ax = random_axis_in_cone(axis0, axis_spread_deg, rng)
        else:
            ax = tilted(axis0, tilt_deg, rng) if tilt_deg else axis0
        out.append(world.capture(p, axis=ax, snr_db=snr, seed=rng, t0_s=t0_s,
                                 extra_obstacles=extra_obstacles))
    return out


def holder_capture(world: World, rng: np.random.Generator, *, towards: bool) -> ForeignCapture:
    """One capture with a person 0.35-0.6 m from the receiver on the horizontal line
    receiver -> base station (``towards``: between them, LoS blocked; else behind the
    receiver, LoS clear), at a random position and SNR 24-30 dB (issue 13's holder)."""
    base = np.asarray(world.base_position_m)
    size = np.asarray(world.room_m)
    while True:
        p = random_positions(world, 1, rng)[0]
        h = base[:2] - p[:2]
        if np.linalg.norm(h) < 0.8:
            continue
        u = h / np.linalg.norm(h) * (1.0 if towards else -1.0)
        c = p[:2] + float(rng.uniform(0.35, 0.6)) * u
        facing = "y" if abs(u[1]) >= abs(u[0]) else "x"
        body = person(float(c[0]), float(c[1]), facing=facing, name="holder")
        if not (np.all(c > 0.25) and np.all(c < size[:2] - 0.25)) or body.contains(base) \
                or body.contains(p):
            continue
        cap = world.capture(p, snr_db=float(rng.uniform(24.0, 30.0)), seed=rng,
                            extra_obstacles=(body,))
        if cap.los_blocked == towards:
            return cap
