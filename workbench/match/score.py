"""Match values and expected envelopes of poses (paper section 4.2, steps 3-6).

Every stage that compares poses with a capture calls :func:`scores`; every
stage that needs a pose's expected signature calls :func:`expected_envelopes`.
Both take the ray model and the receiver axis explicitly: ``model.rays`` is
the only source of rays (a model whose rays depend on obstacles plugs in
there), and the axis is a per-capture parameter that a later stage may fit.
The loops are compiled (:mod:`workbench.match._kernels`).
"""

from __future__ import annotations

import numpy as np

from ..dsp.chain import Signature, finish, signature_time
from ..physics.rays import RayModel
from . import _kernels as K
from .measure import MatchContext
from .pulse import PulseTable, PulseTables

__all__ = ["METRICS", "expected_envelopes", "predict", "scores"]

#: Metric names and their kernel ids.
METRICS: dict[str, int] = {"wls": K.WLS, "m1": K.M1, "m2": K.M2, "ncc": K.NCC, "xspec": K.XSPEC}


def scores(model: RayModel, x: np.ndarray, speeds: np.ndarray, ctx: MatchContext,
           table: PulseTable, metric: int, *, axis: np.ndarray, interp: bool = True,
           chunk: int = 4096) -> np.ndarray:
    """(N,) match values of poses x (N, 3) at sound speeds (N,); higher is better.

    metric : a kernel id of :data:`METRICS` (wls: -chi^2 per sample).
    interp : interpolate the pulse between sub-sample phases and take the
        carrier from trigonometry (True), or read the nearest phase and a
        lookup table (False: the grid and the scans, about half the work).
    """
    out = np.empty(x.shape[0])
    for i in range(0, x.shape[0], chunk):
        rays = model.rays(x[i:i + chunk], receiver_axis=axis)
        K.scores(rays.distance, rays.amplitude, 1.0 / speeds[i:i + chunk], ctx.t_origin_s,
                 ctx.sample_period_s, table.re, table.im, table.center, table.phases,
                 table.carrier_hz, table.cis_re, table.cis_im, ctx.comp, ctx.s, ctx.w,
                 metric, ctx.lag, interp, out[i:i + chunk])
    return out


def expected_envelopes(model: RayModel, x: np.ndarray, speed_m_s: float, *, axis: np.ndarray,
                       t_origin_s: float, table: PulseTable, comp: np.ndarray) -> np.ndarray:
    """(N, len(comp)) expected envelopes of poses x (N, 3), times ``comp`` (compensation;
    ones for none), at times t_origin_s + k * table.sample_period_s."""
    rays = model.rays(x, receiver_axis=axis)
    env = np.empty((x.shape[0], comp.size))
    K.envelopes(rays.distance, rays.amplitude, np.full(x.shape[0], 1.0 / speed_m_s),
                t_origin_s, table.sample_period_s, table.re, table.im, table.center,
                table.phases, table.carrier_hz, table.cis_re, table.cis_im, comp, env)
    return env


def predict(model: RayModel, x: np.ndarray, *, axis: np.ndarray, pulses: PulseTables,
            n_samples: int, t0_s: float = 0.0) -> Signature:
    """Expected full-rate signature of one pose x (3,), normalised like a measured one."""
    t = signature_time(n_samples, t0_s=t0_s, chain=pulses.chain)
    # the kernel's compensation is switched off (ones): finish() applies it
    env = expected_envelopes(model, np.asarray(x, dtype=float).reshape(1, 3), model.speed_m_s,
                             axis=axis, t_origin_s=float(t[0]), table=pulses.table,
                             comp=np.ones(t.size))
    return finish(env[0], t, chain=pulses.chain)
