"""Rays of the room model at many receiver positions at once (paper eqs. 1-3).

For every image source i and receiver position x the ray has

    d_i   = |x - x_i|                        path length, m
    tau_i = d_i / c                          delay, s
    a_i   = prod(Gamma^count) * D_T(theta_T) * D_R(theta_R) / d_i * 10**(-alpha d_i / 20)

where theta_T is the angle between the ray leaving the image source and the
image's (mirrored) transmitter axis, theta_R the angle between the receiver axis
and the direction the ray arrives from, D the beampattern of eq. 1, Gamma the
pressure reflection factors of the surfaces, alpha the ISO 9613-1 absorption at
the carrier (a narrow-band approximation: the burst's band is +-3 kHz wide) and
c the speed of sound. The room impulse response is then eq. 2,
h(t) = sum_i a_i delta(t - tau_i).

A scene's obstacles (:mod:`workbench.physics.obstacles`) add sources and
remove rays: each obstacle face that faces the base station is one more image
source (the base station mirrored in its plane, Gamma the obstacle's), and a
ray whose path crosses an obstacle, or an obstacle reflection whose point is
off its face, has amplitude 0. The sources are the wall images first
(``n_images`` of them), then the obstacle reflectors.

:class:`RayModel` holds everything that does not depend on the receiver
position (images, Gamma products, beam tables, c, alpha) so the locator's hot
path, :meth:`RayModel.rays` over (candidates, images), is a handful of
broadcast float32 operations and two small matrix products.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..scene import Scene
from .air import absorption_db_per_m, speed_of_sound
from .beampattern import BeamSeries, beampattern, ka_of
from .images import ImageSources, image_sources_for_box
from .obstacles import ImageCopies, ObstacleTables, image_copies, obstacle_tables

__all__ = ["RayModel", "RayBatch", "Arrivals", "arrivals", "direct_rays"]

# the ray kernel's arguments (RayModel._kernel_args): receivers, axes, the sources' positions,
# axes and gains, the two beam tables, attenuation, range limit, distance and amplitude out
_KernelArgs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                    np.ndarray, np.float32, np.float32, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class RayBatch:
    """Rays at P receiver positions from M image sources.

    distance : (P, M) float32, m. amplitude : (P, M) float32, zero for rays
    longer than the model's ``max_distance``, blocked by an obstacle, or (an
    obstacle reflection) not valid at that receiver. Columns are the model's
    sources: the ``n_images`` wall images, then the obstacle reflectors.
    """

    distance: np.ndarray
    amplitude: np.ndarray
    speed_m_s: float
    n_images: int = -1

    @property
    def delay(self) -> np.ndarray:
        """(P, M) arrival times after emission, s."""
        return self.distance / np.float32(self.speed_m_s)


@dataclass(frozen=True)
class Arrivals:
    """The rays at one receiver, sorted by path length (valid rays only).

    distance_m, delay_s, amplitude, cos_tx, cos_rx : (N,). order : (N,) int.
    image_m : (N, 3). wall_counts : (N, 6). obstacle : (N,) int, the index
    into ``obstacle_names`` of an obstacle reflection (order 1, no wall
    counts), -1 for the LoS and wall images. reflection_m : (N, 3) the
    reflection point on the obstacle face (NaN for the others).
    Blocked paths are not listed.
    """

    distance_m: np.ndarray
    delay_s: np.ndarray
    amplitude: np.ndarray
    order: np.ndarray
    image_m: np.ndarray
    wall_counts: np.ndarray
    cos_tx: np.ndarray
    cos_rx: np.ndarray
    obstacle: np.ndarray
    reflection_m: np.ndarray
    obstacle_names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.distance_m.shape[0])


@dataclass(frozen=True)
class RayModel:
    """The receiver-independent part of the ray model of a scene."""

    images: ImageSources
    gamma: np.ndarray  # (M,) float64 product of reflection factors
    tx_axes: np.ndarray  # (M, 3) mirrored transmitter axes
    tx_beam: BeamSeries
    rx_beam: BeamSeries  # the kernel pads both to one length
    speed_m_s: float
    alpha_db_per_m: float
    max_distance: float
    receiver_axis: np.ndarray  # (3,) default receiver axis of the scene
    source_m: np.ndarray  # (3, M') float32 all sources: wall images, then reflectors
    source_axes: np.ndarray  # (3, M') float32 their mirrored transmitter axes
    source_gamma: np.ndarray  # (M',) float32 their reflection-factor products
    obstacles: ObstacleTables | None = None
    copies: ImageCopies | None = None  # per wall image, obstacle copies to test
    source_base_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def n_images(self) -> int:
        """Number of wall images (the first sources; the rest are obstacle reflectors)."""
        return len(self.images)

    @property
    def n_sources(self) -> int:
        """Number of sources, M' = wall images + obstacle reflectors."""
        return int(self.source_gamma.size)

    @classmethod
    def build(
        cls,
        scene: Scene,
        *,
        max_distance: float = 15.0,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        speed_m_s: float | None = None,
    ) -> RayModel:
        """Precompute images, Gamma products and beam tables for ``scene``.

        region : (lo, hi) box that will hold every receiver asked about; the
            room by default. Images and obstacle copies are pruned to it: rays
            at receivers outside it are not guaranteed. speed_m_s : override the sound speed of the
            scene's air temperature (the locator estimates it).
        """
        air = scene.air
        c = float(speed_of_sound(air.temperature_c)) if speed_m_s is None else float(speed_m_s)
        if not c > 0:
            raise ParameterError(f"speed_m_s must be positive, got {speed_m_s!r}")
        fc = scene.signal.carrier_hz
        alpha = float(absorption_db_per_m(fc, temperature_c=air.temperature_c,
                                          humidity_pct=air.humidity_pct,
                                          pressure_kpa=air.pressure_kpa))
        imgs = image_sources_for_box(scene.base_position_m, scene.room.size_m,
                                     max_distance=max_distance, region=region)
        gam = np.asarray(scene.room.reflection, dtype=float)
        with np.errstate(divide="ignore"):
            gamma = np.prod(np.where(imgs.wall_counts > 0, gam ** imgs.wall_counts, 1.0), axis=1)
        tx_axes = imgs.mirror * np.asarray(scene.base_axis)[None, :]
        ka_t = ka_of(radius_m=scene.transmitter.piston_radius_m, frequency_hz=fc, speed_m_s=c)
        ka_r = ka_of(radius_m=scene.receiver.piston_radius_m, frequency_hz=fc, speed_m_s=c)
        pos, axes, gam_all = imgs.positions, tx_axes, gamma
        tables = copies = None
        if scene.obstacles:
            tables = obstacle_tables(scene)
            box = (np.zeros(3), np.asarray(scene.room.size_m, dtype=float)) if region is None \
                else (np.asarray(region[0], dtype=float), np.asarray(region[1], dtype=float))
            copies = image_copies(imgs.positions, np.asarray(scene.room.size_m), tables, box)
            pos = np.vstack([pos, tables.image])
            axes = np.vstack([axes, tables.axis])
            gam_all = np.concatenate([gamma, tables.gamma])
        f32 = np.float32
        return cls(images=imgs, gamma=gamma, tx_axes=tx_axes,
                   tx_beam=BeamSeries.build(ka=ka_t), rx_beam=BeamSeries.build(ka=ka_r),
                   speed_m_s=c, alpha_db_per_m=alpha, max_distance=float(max_distance),
                   receiver_axis=np.asarray(scene.receiver_axis, dtype=float),
                   source_m=np.ascontiguousarray(pos.T, dtype=f32),
                   source_axes=np.ascontiguousarray(axes.T, dtype=f32),
                   source_gamma=np.ascontiguousarray(gam_all, dtype=f32),
                   obstacles=tables, copies=copies,
                   source_base_m=tuple(float(v) for v in scene.base_position_m))  # type: ignore[arg-type]

    def source_positions(self) -> np.ndarray:
        """(M', 3) float64 positions of all sources (wall images, then reflector images)."""
        if self.obstacles is None:
            return self.images.positions
        return np.vstack([self.images.positions, self.obstacles.image])

    def source_tx_axes(self) -> np.ndarray:
        """(M', 3) float64 mirrored transmitter axes of all sources."""
        if self.obstacles is None:
            return self.tx_axes
        return np.vstack([self.tx_axes, self.obstacles.axis])

    def source_gammas(self) -> np.ndarray:
        """(M',) float64 reflection-factor products of all sources."""
        if self.obstacles is None:
            return self.gamma
        return np.concatenate([self.gamma, self.obstacles.gamma])

    def apply_obstacles(self, receivers: np.ndarray, sources: np.ndarray,
                        amplitude: np.ndarray) -> None:
        """Zero, in place, the amplitudes of blocked rays and invalid obstacle reflections.

        The scalar kernels, one receiver after another (float64 in
        :func:`arrivals`; :meth:`rays` uses the fused float32 kernel instead).
        receivers : (P, 3); sources : (3, M') the source positions; amplitude :
        (P, M'). Nothing to do without obstacles.
        """
        if self.obstacles is None or self.copies is None:
            return
        from ._obstacle_kernels import occlude_images, validate_reflectors

        t, cp = self.obstacles, self.copies
        occlude_images(receivers, sources, cp.ptr, cp.lo, cp.hi, cp.obstacle, cp.sign,
                       cp.offset, t.tri_ptr, t.tri, amplitude)
        if t.offset.size:
            validate_reflectors(receivers, np.asarray(self.source_base_m, dtype=float), sources,
                                self.n_images, t.normal, t.offset, t.face_ptr, t.face_tri, t.lo,
                                t.hi, t.tri_ptr, t.tri, amplitude)

    def _kernel_args(self, receivers: ArrayLike, receiver_axis: ArrayLike | None,
                     images: slice) -> _KernelArgs:
        """The ray kernel's arguments for receivers (P, 3) and the sources ``images`` (a slice of
        the M): float32 receivers and axes, the sources' positions, axes and gains, the beam
        tables, the air's attenuation, and the (P, M') distance and amplitude to fill."""
        from ._kernels import N_BEAM

        x = np.ascontiguousarray(np.atleast_2d(np.asarray(receivers, dtype=np.float32)))
        if x.ndim != 2 or x.shape[1] != 3:
            raise ParameterError(f"receivers must have shape (P, 3), got {x.shape}")
        v = self.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float)
        v = np.ascontiguousarray(np.broadcast_to(v, x.shape), dtype=np.float32)
        src = np.ascontiguousarray(self.source_m[:, images])
        d = np.empty((x.shape[0], src.shape[1]), dtype=np.float32)
        amp = np.empty_like(d)
        beta = self.alpha_db_per_m * np.log(10.0) / 20.0
        return (x, v, src, np.ascontiguousarray(self.source_axes[:, images]),
                np.ascontiguousarray(self.source_gamma[images]),
                self.tx_beam.padded(N_BEAM), self.rx_beam.padded(N_BEAM), np.float32(beta),
                np.float32(self.max_distance), d, amp)

    def image_rays(self, receivers: ArrayLike, image: int, *,
                   receiver_axis: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(P,) float32 distance and amplitude of one source's (image's) ray at receivers
        (P, 3): column ``image`` of :meth:`rays` in a scene without obstacles, computed alone
        (the ray kernel over that one source; obstacles are not applied)."""
        from ._kernels import rays_kernel

        args = self._kernel_args(receivers, receiver_axis, slice(image, image + 1))
        rays_kernel(*args)
        return args[-2][:, 0], args[-1][:, 0]

    def rays(self, receivers: ArrayLike, *, receiver_axis: ArrayLike | None = None) -> RayBatch:
        """Rays at many receiver positions in one array operation.

        Parameters
        ----------
        receivers : np.ndarray [shape=(P, 3)]
            Receiver positions, m.
        receiver_axis : np.ndarray [shape=(3,) or (P, 3)], optional
            Unit pointing direction(s) v_R; the scene's by default.

        Returns
        -------
        RayBatch with (P, M) float32 arrays.
        """
        from ._kernels import rays_kernel

        args = self._kernel_args(receivers, receiver_axis, slice(None))
        d, amp = args[-2], args[-1]
        if self.obstacles is None or self.copies is None:
            rays_kernel(*args)
        else:  # one fused pass: rays, occlusion, obstacle reflections
            from ._obstacle_kernels import rays_obstacles_kernel

            t, cp = self.obstacles, self.copies
            rays_obstacles_kernel(*args, cp.ptr, cp.lo32, cp.hi32, cp.is_mesh, cp.obstacle,
                                  cp.sign, cp.offset, np.asarray(self.source_base_m), t.normal,
                                  t.offset, t.face_ptr, t.face_tri, t.lo, t.hi, t.tri_ptr, t.tri)
        return RayBatch(distance=d, amplitude=amp, speed_m_s=self.speed_m_s,
                        n_images=self.n_images)


def direct_rays(m: RayModel, receiver: ArrayLike, receiver_axis: ArrayLike | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every source's ray at one receiver, float64, before occlusion (eqs. 1-3).

    Returns ``(x (3,), sources (M', 3), distance (M',), cos_tx (M',), cos_rx
    (M',), amplitude (M',))``: the amplitude a ray would have were nothing in
    its way (:func:`arrivals` then drops the blocked and the invalid ones).
    """
    x = np.asarray(receiver, dtype=float).reshape(3)
    v = m.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float).reshape(3)
    nv = np.linalg.norm(v)
    if not nv > 0:
        raise ParameterError("receiver_axis must not be the zero vector")
    v = v / nv
    img = m.source_positions()
    diff = x[None, :] - img
    d = np.sqrt(np.sum(diff**2, axis=1))
    u = diff / np.maximum(d, 1e-12)[:, None]
    cos_t = np.sum(m.source_tx_axes() * u, axis=1)
    cos_r = -(u @ v)
    dt = beampattern(np.arccos(np.clip(cos_t, -1, 1)), ka=m.tx_beam.ka)
    dr = beampattern(np.arccos(np.clip(cos_r, -1, 1)), ka=m.rx_beam.ka)
    amp = (m.source_gammas() * dt * dr / d
           * 10.0 ** (-m.alpha_db_per_m * d / 20.0))
    return x, img, d, cos_t, cos_r, amp


def arrivals(
    scene: Scene,
    receiver: ArrayLike,
    *,
    receiver_axis: ArrayLike | None = None,
    max_distance: float = 15.0,
    model: RayModel | None = None,
) -> Arrivals:
    """The arrivals at one receiver position, sorted by path length (float64).

    A direct, per-ray evaluation (no tables, no float32), used by the command
    line, the viewer and as the reference the fast :meth:`RayModel.rays` is
    tested against.
    """
    m = model or RayModel.build(scene, max_distance=max_distance)
    x, img, d, cos_t, cos_r, amp = direct_rays(m, receiver, receiver_axis)
    n_img = m.n_images
    clear = np.ones((1, d.size))  # zeroed where blocked or not a valid reflection
    m.apply_obstacles(x[None, :], np.ascontiguousarray(img.T), clear)
    keep = (d <= m.max_distance) & (clear[0] != 0)
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(d[idx], kind="stable")]
    counts = np.zeros((idx.size, 6), dtype=m.images.wall_counts.dtype)
    wall = idx < n_img
    counts[wall] = m.images.wall_counts[idx[wall]]
    order_ = counts.sum(axis=1)
    obstacle = np.full(idx.size, -1, dtype=np.int64)
    refl = np.full((idx.size, 3), np.nan)
    names: tuple[str, ...] = ()
    if m.obstacles is not None:
        t = m.obstacles
        names = t.names
        r = idx[~wall] - n_img
        obstacle[~wall] = t.obstacle[r]
        order_[~wall] = 1
        # the reflection point: where the segment image -> receiver meets the face's plane
        h_x = t.normal[r] @ x - t.offset[r]
        h_i = t.offset[r] - np.sum(t.normal[r] * t.image[r], axis=1)
        frac = h_i / (h_i + h_x)
        refl[~wall] = t.image[r] + frac[:, None] * (x[None, :] - t.image[r])
    return Arrivals(distance_m=d[idx], delay_s=d[idx] / m.speed_m_s, amplitude=amp[idx],
                    order=order_, image_m=img[idx], wall_counts=counts,
                    cos_tx=cos_t[idx], cos_rx=cos_r[idx], obstacle=obstacle, reflection_m=refl,
                    obstacle_names=names)
