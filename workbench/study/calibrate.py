"""Calibration: the room-wide parameters fitted to a recording (paper sections 4.2 and 6).

Every capture in a room shares its parameters, so the captures can correct
them. Two modes:

* **Survey** (captures annotated with their true positions): the parameters
  and each capture's receiver tilt (two small angles, a nuisance) are fitted
  jointly, positions fixed.
* **Self** (no positions): each capture is located with the current scene
  (:class:`~workbench.match.Locator`), then the parameters, every capture's
  position and tilt are fitted jointly (bundle adjustment, with a sparse
  Jacobian); the captures are located again with the fitted scene, those
  positions start the next round, and the fit is repeated. Only ``ok`` captures
  take part. The sound speed lies in a valley: a speed (1 + e) times higher is
  explained by every distance from the base station (1 + e) times longer, the
  positions and the fitted walls (x = Lx, y = Ly, the ceiling) scaled about it
  (:func:`along_valley`); only the walls through the origin (x = 0, the floor)
  and rays off several surfaces speak against it. The temperature is therefore
  found by a profile along that valley, each capture's position and tilt fitted
  again at every grid temperature; when the far walls are fitted too, the
  temperature along the valley and the walls off it are profiled jointly
  (:func:`_profile_valley`; one at a time they were a coordinate descent in the
  valley, :func:`_profile_temperature` without them), and the room's
  stated sizes enter as a prior (a tape measure's 1 cm,
  :data:`~workbench.study.fitparams.PRIOR_SIGMA`), which alone holds the
  temperature to about 0.7 C in the paper's office (docs/calibration.md).

Both minimise the weighted residuals of :mod:`workbench.study.objective` with
``scipy.optimize.least_squares`` (trust-region reflective, bounds, finite
differences grouped by the Jacobian's sparsity). Robustness: after each fit,
a capture whose chi^2 per sample is more than 3 times the median is
down-weighted by that ratio (a Cauchy-like weight), beyond 10 times it is
rejected, and the fit is repeated: a wrong capture does not drag the room.

Every parameter but the temperature has a Gaussian prior about its stated value
(one residual row each). Uncertainty: the posterior's curvature at the
solution: the data's J^T J (per-capture nuisances marginalised through a Schur
complement) divided by the reduced chi^2 when above 1 and by the correlation
length of the signature's samples (adjacent samples are not independent: the
pulse spans several), plus the priors' precision. A parameter
whose 1-sigma uncertainty exceeds its resolution
(:mod:`workbench.study.fitparams`) is reported as not determined, reset to its
stated value, and the rest fitted again without it.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from ..errors import ParameterError
from ..match import LocateOptions, Locator
from ..scene import Scene
from .corepool import CorePool, chunks, one_blas_thread
from .fitparams import (
    FIT_PARAMETERS,
    apply_offsets,
    expand_fit,
    scene_is_physical,
    stated_value,
    tilt,
)
from .objective import CalCapture, Measured, Predictor, measure, residual, speed, stated_chain

__all__ = ["CalibrationResult", "calibrate", "captures_from_frames", "CalibrationError"]

#: Minimum number of usable captures per mode.
MIN_CAPTURES = {"survey": 5, "self": 10}


class CalibrationError(ParameterError):
    """The recording cannot support a calibration."""


@dataclass
class CalibrationResult:
    scene: Scene
    stated: Scene
    mode: str
    values: dict[str, float]
    sigma: dict[str, float]
    stated_values: dict[str, float]
    undetermined: dict[str, str]
    tied: list[list[str]]
    chi2_before: float
    chi2_after: float
    used: list[int]
    rejected: dict[int, str]
    positions: dict[int, list[float]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    evaluations: int = 0
    #: Each fitted parameter's uncertainty in parts (natural units): ``noise`` (the
    #: curvature over the noise model), ``spread`` (jackknife over the captures, with the
    #: prior's share) and ``fixed: NAME`` (a fixed parameter at its tolerance); ``sigma``
    #: is their honest total (:func:`_uncertainty`).
    sigma_parts: dict[str, dict[str, float]] = field(default_factory=dict)
    #: Self mode's profiles, per parameter one (grid, cost) pair per round: the temperature
    #: along the valley and the far walls' sizes, each capture's pose refitted at every point.
    profiles: dict[str, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    #: Self mode's joint profiles of the temperature and the far walls, one per round
    #: (:func:`_profile_valley`).
    valley_profiles: list[ValleyProfile] = field(default_factory=list)
    #: The processes that shared the work, and the CPU seconds of those other than this one.
    workers: int = 1
    worker_cpu_s: float = 0.0
    #: Survey mode: each move to a neighbouring carrier cycle tried (:func:`_ripple_moves`):
    #: parameter, from, to (natural units), the check's adjusted chi^2, the costs, kept.
    moves: list[dict[str, Any]] = field(default_factory=list)

    def report(self) -> dict[str, Any]:
        """A JSON-serialisable report."""
        return {
            "mode": self.mode, "scene": self.stated.name,
            "parameters": {n: {"stated": self.stated_values[n], "fitted": self.values.get(n),
                               "sigma": _finite(self.sigma.get(n)), "unit": FIT_PARAMETERS[n].unit,
                               "sigma_parts": {k: _finite(v) for k, v in
                                               self.sigma_parts.get(n, {}).items()},
                               "determined": n not in self.undetermined,
                               **({"reason": self.undetermined[n]} if n in self.undetermined else {})}
                           for n in self.stated_values},
            "tied": self.tied, "chi2_per_sample_before": self.chi2_before,
            "chi2_per_sample_after": self.chi2_after, "captures_used": self.used,
            "captures_rejected": {str(k): v for k, v in self.rejected.items()},
            "positions_m": {str(k): v for k, v in self.positions.items()},
            "warnings": self.warnings, "elapsed_s": round(self.elapsed_s, 2),
            "evaluations": self.evaluations, "moves": self.moves}

    def header(self) -> list[str]:
        """Comment lines for the fitted scene file."""
        lines = [f"Calibrated by `workbench calibrate` ({self.mode} mode) from {len(self.used)} "
                 f"captures of scene {self.stated.name!r}.",
                 f"Fit quality (weighted chi^2 per sample): before {self.chi2_before:.3f}, "
                 f"after {self.chi2_after:.3f}."]
        return lines + header_lines(self)


def header_lines(fit: Any) -> list[str]:
    """The header lines of a fitted scene file after its first two: each parameter fitted
    ± its uncertainty (or as stated, and why), the tied groups, the captures used and
    rejected, the warnings. ``fit``: a :class:`CalibrationResult` or an online fit (the
    same fields: stated_values, values, sigma, undetermined, tied, used, rejected,
    warnings)."""
    lines = []
    for n, v0 in fit.stated_values.items():
        unit = FIT_PARAMETERS[n].unit
        if n in fit.undetermined:
            lines.append(f"  {n} = {v0:g} {unit} (as stated: {fit.undetermined[n]})")
        else:
            parts = getattr(fit, "sigma_parts", {}).get(n)
            why = ""
            if parts:
                fixed = float(np.sqrt(sum(v**2 for k, v in parts.items() if k.startswith("fixed"))))
                why = (f"; from the noise {parts['noise']:.2g}, the captures' spread "
                       f"{parts['spread']:.2g}, the fixed parameters {fixed:.2g}"
                       + (f", the valley's priors {parts['valley']:.2g}" if "valley" in parts
                          else "")
                       + (f", the profile's vertex {parts['profile']:.2g}" if "profile" in parts
                          else "")
                       + (f", the tie's split {parts['split']:.2g}" if "split" in parts else "")
                       + (f", the carrier's ripple {parts['ripple']:.2g}" if "ripple" in parts
                          else "")
                       + (f", the correlated noise {parts['correlated noise']:.2g}"
                          if "correlated noise" in parts else ""))
            lines.append(f"  {n} = {fit.values[n]:.6g} +- {fit.sigma[n]:.2g} {unit} "
                         f"(stated {v0:g}{why})")
    for group in fit.tied:
        lines.append(f"  tied (eq. 3 is symmetric in h_T and h_R): {', '.join(group)}")
    for m in getattr(fit, "moves", []):
        unit = FIT_PARAMETERS[m["parameter"]].unit
        lines.append(f"Moved {m['parameter']} a carrier cycle, from {m['from']:.6g} to "
                     f"{m['to']:.6g} {unit} (the neighbour cost {-m['check_chi2']:.3g} less in "
                     f"chi^2; refitted, cost {m['cost_before']:.6g} -> {m['cost_after']:.6g})"
                     if m["kept"] else
                     f"Not moved: {m['parameter']} refitted from a cheaper-looking carrier cycle "
                     f"went from {m['from']:.6g} to {m['to']:.6g} {unit} but cost more "
                     f"({m['cost_before']:.6g} -> {m['cost_after']:.6g}); kept {m['from']:.6g}")
    lines.append("Captures used (seq): " + _ranges(fit.used))
    if fit.rejected:
        lines.append("Captures rejected (seq): " + _ranges(sorted(fit.rejected)))
    return lines + ["warning: " + w for w in fit.warnings]


def _finite(v: float | None) -> float | None:
    """JSON has no infinity: an unbounded uncertainty is reported as null."""
    return v if v is not None and np.isfinite(v) else None


def _ranges(seqs: Sequence[int]) -> str:
    out: list[list[int]] = []
    for s in sorted(seqs):
        if out and out[-1][1] == s - 1:
            out[-1][1] = s
        else:
            out.append([s, s])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out) or "none"


def captures_from_frames(frames: Sequence[Any]) -> list[CalCapture]:
    """Captures of a decoded recording, each with its truth annotation when there is one."""
    from ..capture import AnnotationFrame, CaptureFrame

    truths: dict[int, np.ndarray] = {}
    for fr in frames:
        if isinstance(fr, AnnotationFrame):
            t = fr.data.get("truth_m")
            if isinstance(t, list) and len(t) == 3 and all(isinstance(v, int | float) for v in t):
                truths[fr.seq] = np.asarray(t, dtype=float)
    out = []
    for fr in frames:
        if isinstance(fr, CaptureFrame):
            out.append(CalCapture(samples=np.asarray(fr.samples), t0_s=fr.t0_ns * 1e-9, seq=fr.seq,
                                  truth_m=truths.get(fr.seq), temperature_c=fr.temperature_c,
                                  humidity_pct=fr.humidity_pct))
    return out


def capture_scene(scene: Scene, cap: CalCapture) -> Scene:
    """The scene for one capture: its frame's measured air overrides the scene's."""
    ch = {}
    if cap.temperature_c is not None:
        ch["temperature_c"] = float(cap.temperature_c)
    if cap.humidity_pct is not None:
        ch["humidity_pct"] = float(np.clip(cap.humidity_pct, 0.0, 100.0))
    return scene.with_air(**ch) if ch else scene


class _Problem:
    """The stacked residuals of many captures, as a function of one vector x."""

    def __init__(self, stated: Scene, caps: list[CalCapture], meas: list[Measured],
                 positions: np.ndarray, variables: list[list[str]], free_positions: bool,
                 predictor: Predictor, counter: Callable[[], None] | None) -> None:
        self.stated = stated
        self.caps = caps
        self.meas = meas
        self.p0 = np.array(positions, dtype=float)
        self.variables = variables
        self.free_positions = free_positions
        self.per = 5 if free_positions else 2
        self.predictor = predictor
        self.counter = counter
        self.weights = np.ones(len(caps))
        self.located_at = stated  # the scene the positions p0 were located with
        self.rx_axis = np.asarray(stated.receiver_axis, dtype=float)
        self.n_global = len(variables)
        self.rows = np.cumsum([0] + [m.size for m in meas])
        #: The priors (:data:`~workbench.study.fitparams.PRIOR_SIGMA`) in the fit's units:
        #: the variables that have one, and 1 / sigma of each.
        prior = [FIT_PARAMETERS[vs[0]].scale / FIT_PARAMETERS[vs[0]].prior_sigma
                 for vs in variables]
        self.prior_idx = np.array([i for i, p in enumerate(prior) if p > 0], dtype=int)
        self.prior_inv = np.array([prior[i] for i in self.prior_idx], dtype=float)
        #: The prior rows' weight against the data's: sqrt of how many samples make one
        #: independent one (the data overcount their information by that much).
        self.prior_weight = 1.0
        #: A change applied to every scene the problem builds (a fixed parameter moved by
        #: its tolerance, :func:`_uncertainty`); None for none.
        self.modify: Callable[[Scene], Scene] | None = None
        #: Worker processes that share the captures of each evaluation (:meth:`per_capture`);
        #: None: this process.
        self.pool: CorePool | None = None

    def __getstate__(self) -> dict[str, Any]:
        # sent to a worker process (corepool): the progress counter stays here (the
        # worker counts its evaluations and returns the count); the predictor goes without
        # its caches (memos of deterministic builds, rebuilt there)
        state = dict(self.__dict__)
        state["counter"] = None
        state["pool"] = None
        state["predictor"] = Predictor(self.predictor.chain, max_distance_m=self.predictor.max_distance_m)
        return state

    def values(self, xg: np.ndarray) -> dict[str, float]:
        out: dict[str, float] = {}
        for v, names in zip(xg, self.variables, strict=True):
            for n in names:
                out[n] = stated_value(self.stated, n) + float(v) * FIT_PARAMETERS[n].scale
        return out

    def scene(self, xg: np.ndarray) -> Scene:
        s = apply_offsets(self.stated, self.values(xg))
        return self.modify(s) if self.modify is not None else s

    def poses(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Receiver positions and axes. With free positions, a capture's position is its
        located one scaled about the base station by the ratio of the sound speeds (a
        located position's LoS distance is c t: a warmer room puts it further out), plus
        its own offset; so the temperature does not have to drag every position with it."""
        loc = x[self.n_global:].reshape(len(self.caps), self.per)
        pos = self.p0
        if self.free_positions:
            sc = self.scene(x[:self.n_global])
            bs = np.asarray(self.stated.base_position_m)
            ratio = np.array([capture_speed(sc, c) / capture_speed(self.located_at, c)
                              for c in self.caps])
            pos = bs + (self.p0 - bs) * ratio[:, None] + 0.01 * loc[:, :3]
        axes = np.array([tilt(tuple(self.rx_axis), 2.0 * a, 2.0 * b) for a, b in loc[:, -2:]])
        return pos, axes

    def per_capture(self, x: np.ndarray) -> list[np.ndarray]:
        """Each capture's residuals (unweighted) at ``x``; with a pool, the captures are
        shared among its workers (each residual is computed as here)."""
        n = len(self.caps)
        if (self.pool is not None and self.pool.workers > 1 and self.modify is None
                and n >= 2 * self.pool.workers):
            ng, per = self.n_global, self.per
            pieces = [(self.subset(idx), np.concatenate(
                [x[:ng]] + [x[ng + i * per:ng + (i + 1) * per] for i in idx]))
                for idx in chunks(n, -(-n // self.pool.workers))]
            out = [r for part in self.pool.imap(_residual_piece, pieces) for r in part]
            if self.counter:
                self.counter()
            return out
        sc = self.scene(x[:self.n_global])
        pos, axes = self.poses(x)
        out = []
        for cap, m, p, a in zip(self.caps, self.meas, pos, axes, strict=True):
            e = self.predictor.envelope(capture_scene(sc, cap), p, a, m)
            out.append(residual(m, e))
        if self.counter:
            self.counter()
        return out

    def data(self, x: np.ndarray) -> np.ndarray:
        """The captures' weighted residuals, stacked."""
        parts = self.per_capture(x)
        return np.concatenate([r * np.sqrt(w) for r, w in zip(parts, self.weights, strict=True)])

    def prior(self, x: np.ndarray) -> np.ndarray:
        """One row per parameter with a prior: its offset from the stated value in sigmas."""
        return self.prior_weight * self.prior_inv * x[self.prior_idx]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([self.data(x), self.prior(x)])

    def sparsity(self, *, data_only: bool = False) -> sparse.csr_matrix:
        n = len(self.caps)
        m = int(self.rows[-1])
        n_prior = 0 if data_only else self.prior_idx.size
        s = sparse.lil_matrix((m + n_prior, self.n_global + n * self.per), dtype=np.int8)
        s[:m, :self.n_global] = 1
        for i in range(n):
            c0 = self.n_global + i * self.per
            s[self.rows[i]:self.rows[i + 1], c0:c0 + self.per] = 1
        for k, j in enumerate(self.prior_idx[:n_prior]):
            s[m + k, j] = 1
        return s.tocsr()

    def subset(self, idx: Sequence[int]) -> _Problem:
        """The same problem on some of the captures (same variables, weights, priors)."""
        idx = list(idx)
        sub = _Problem(self.stated, [self.caps[i] for i in idx], [self.meas[i] for i in idx],
                       self.p0[idx], self.variables, self.free_positions, self.predictor,
                       self.counter)
        sub.weights = self.weights[idx].copy()
        sub.located_at = self.located_at
        sub.prior_weight = self.prior_weight
        return sub

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = [], []
        for names in self.variables:
            p = FIT_PARAMETERS[names[0]]
            v0 = stated_value(self.stated, names[0])
            lo.append((p.lower - v0) / p.scale if np.isfinite(p.lower) else -np.inf)
            hi.append((p.upper - v0) / p.scale if np.isfinite(p.upper) else np.inf)
        n = len(self.caps) * self.per
        lo_a, hi_a = np.array(lo), np.array(hi)
        # a value at its bound (e.g. Gamma = 1) must still be inside for the solver
        hi_a = np.where(hi_a <= 0, 1e-9, hi_a)
        lo_a = np.where(lo_a >= 0, -1e-9, lo_a)
        return (np.concatenate([lo_a, np.full(n, -10.0)]), np.concatenate([hi_a, np.full(n, 10.0)]))


def _residual_piece(sub: _Problem, x: np.ndarray) -> list[np.ndarray]:
    """:meth:`_Problem.per_capture` of some captures (in a worker process)."""
    return sub.per_capture(x)


def _variables(names: list[str], warnings: list[str]) -> tuple[list[list[str]], list[list[str]]]:
    """Free variables (tied groups) for the chosen names."""
    variables: list[list[str]] = []
    tied: list[list[str]] = []
    done: set[str] = set()
    for n in names:
        if n in done:
            continue
        if n.startswith("transducers."):
            field_ = n.rsplit(".", 1)[1]
            pair = [f"transducers.transmitter.{field_}", f"transducers.receiver.{field_}"]
            if all(p in names for p in pair):
                variables.append(pair)
                tied.append(pair)
                done.update(pair)
                continue
        variables.append([n])
        done.add(n)
    return variables, tied


def _pulse_width(chain: Any) -> float:
    """Signature samples per independent sample: sum(p) / max(p) of one ray's |z|^2."""
    from ..dsp.chain import baseband

    y = np.zeros(chain.template.size * 4)
    y[:chain.template.size] = chain.template
    p = np.abs(baseband(y, chain=chain)) ** 2
    return float(np.sum(p) / np.max(p))


#: How far inside its upper bound a variable is held while finite differences are taken
#: (in the fit's units): scipy's forward step (``diff_step`` 0.05) does not turn round at
#: an upper bound that is nearer than the lower one is far, so a reflection factor
#: stated at 1 (its bound) had a zero Jacobian column: never fitted, and reported as
#: undetermined. It starts at 0.994 instead.
_INSIDE = 0.06


def _inside(prob: _Problem, x: np.ndarray) -> np.ndarray:
    lo, hi = prob.bounds()
    return np.clip(x, lo + 1e-12, np.maximum(hi - _INSIDE, lo + 1e-12))


def _fit(prob: _Problem, x0: np.ndarray, *, max_nfev: int) -> np.ndarray:
    lo, hi = prob.bounds()
    x0 = _inside(prob, x0)
    res = least_squares(prob, x0, jac_sparsity=prob.sparsity(), bounds=(lo, hi), method="trf",
                        tr_solver="lsmr", x_scale=1.0, diff_step=0.05, max_nfev=max_nfev,
                        xtol=1e-4, ftol=1e-5)
    return np.asarray(res.x)


#: Scans of the timing parameters, whose landscape ripples (see :func:`_scan`): the
#: half-width and the step of the coarse and the fine grid, in each one's units.
_SCANS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "temperature_c": ((4.0, 0.1), (0.12, 0.02)),
    **{f"room.size_m.{a}": ((0.03, 0.001), (0.0015, 0.00025)) for a in "xyz"},
}


def _scan(prob: _Problem, x: np.ndarray, *, narrow: bool = False,
          narrow_names: Sequence[str] = (), skip: Sequence[str] = ()) -> np.ndarray:
    """Grid scans of temperature and room size, one at a time, each kept at its best value.

    Overlapping rays add with their carrier phases, so the objective ripples with a
    period of half a wavelength of path (4.3 mm): 2 mm of room size, 0.3 C of
    temperature at 8 m. A local search from the stated value stalls in a ripple;
    a scan over the plausible range (then a finer one about the best) does not.
    ``narrow``: only the fine grid about the current value.
    """
    x = x.copy()
    for i, names in enumerate(prob.variables):
        if names[0] not in _SCANS or names[0] in skip:
            continue
        scale = FIT_PARAMETERS[names[0]].scale
        lo, hi = prob.bounds()
        grids = _SCANS[names[0]][1:] if narrow or names[0] in narrow_names else _SCANS[names[0]]
        for half, step in grids:
            centre = x[i]
            offsets = np.arange(-half, half + step / 2, step) / scale
            cand = np.clip(centre + offsets, lo[i] + 1e-9, hi[i] - 1e-9)
            x[i] = cand[int(np.argmin(_costs_along(prob, x, i, cand)))]
    return x


def _costs_along(prob: _Problem, x: np.ndarray, i: int, values: np.ndarray) -> np.ndarray:
    """(n,): the cost at ``x`` with its entry ``i`` set to each of ``values``, every other
    entry held (the scans of :func:`_scan` and :func:`_ripple`)."""
    y = x.copy()
    out = np.empty(len(values))
    for j, v in enumerate(values):
        y[i] = v
        f = prob(y)
        out[j] = float(f @ f)
    return out


def _fit_nuisances(prob: _Problem, x: np.ndarray, *, max_nfev: int) -> np.ndarray:
    """The per-capture variables (position offset, tilt) fitted with the globals held."""
    ng = prob.n_global
    lo, hi = prob.bounds()
    jac = prob.sparsity(data_only=True)[:, ng:]

    def f(z: np.ndarray) -> np.ndarray:
        return prob.data(np.concatenate([x[:ng], z]))

    z0 = np.clip(x[ng:], lo[ng:] + 1e-12, hi[ng:] - 1e-12)
    res = least_squares(f, z0, jac_sparsity=jac, bounds=(lo[ng:], hi[ng:]), method="trf",
                        tr_solver="lsmr", x_scale=1.0, diff_step=0.05, max_nfev=max_nfev,
                        xtol=1e-4, ftol=1e-5)
    return np.concatenate([x[:ng], res.x])


def _refit_piece(sub: _Problem, starts: list[np.ndarray], nfev: int, *, here: bool = False
                 ) -> tuple[list[float], int]:
    """A profile's costs at ``starts`` (each capture's pose refitted with the globals held,
    :func:`_fit_nuisances`) and the evaluations it took. ``here``: in this process, counting
    on ``sub``'s own counter (else in a worker, which counts for itself)."""
    n = [0]
    if not here:
        sub = copy.copy(sub)

        def count() -> None:
            n[0] += 1
        sub.counter = count
    costs = []
    for y in starts:
        f = sub(_fit_nuisances(sub, y, max_nfev=nfev))
        costs.append(float(f @ f))
    return costs, n[0]


def _refit_costs(sub: _Problem, starts: list[np.ndarray], nfev: int, pool: CorePool | None
                 ) -> np.ndarray:
    """:func:`_refit_piece` over every start, the starts shared among ``pool``'s workers
    (they are independent: one design point each)."""
    if pool is None or pool.workers == 1:
        return np.array(_refit_piece(sub, starts, nfev, here=True)[0])
    size = -(-len(starts) // (2 * pool.workers))
    costs: list[float] = []
    for c, n in pool.imap(_refit_piece, [(sub, [starts[i] for i in idx], nfev)
                                         for idx in chunks(len(starts), size)]):
        costs += c
        for _ in range(n if sub.counter else 0):
            sub.counter()  # type: ignore[misc]
    return np.array(costs)


def along_valley(prob: _Problem, xg: np.ndarray, temperature_c: float) -> np.ndarray:
    """Globals ``xg`` moved to ``temperature_c`` along the valley of the sound speed.

    With the positions free, a sound speed (1 + e) times higher is explained almost as
    well by every distance from the base station (1 + e) times longer: the positions
    scale about it (``_Problem.poses`` does that), and so do the walls the fit moves
    (x = Lx, y = Ly and the ceiling, each a distance L - b from the base station). The
    walls through the origin cannot move, which is what the data have against the
    scaled geometry. This moves the fitted sizes with the temperature.
    """
    xg = xg.copy()
    values = prob.values(xg)
    it = [i for i, vs in enumerate(prob.variables) if vs == ["temperature_c"]]
    if not it:
        return xg
    t_now = values["temperature_c"]
    ratio = speed(temperature_c) / speed(t_now)
    bs = np.asarray(prob.stated.base_position_m)
    xg[it[0]] += (temperature_c - t_now) / FIT_PARAMETERS["temperature_c"].scale
    for i, vs in enumerate(prob.variables):
        if vs[0].startswith("room.size_m."):
            a = "xyz".index(vs[0][-1])
            new = bs[a] + (values[vs[0]] - bs[a]) * ratio
            xg[i] += (new - values[vs[0]]) / FIT_PARAMETERS[vs[0]].scale
    return xg


#: The temperature profile of self mode: the coarse grid's half-width and step (degC),
#: the captures it uses, and the per-capture fits' evaluations.
_PROFILE = {"half": 3.0, "step": 0.5, "captures": 24, "nfev": 8}


def _profile_temperature(prob: _Problem, x: np.ndarray, *, half: float, step: float,
                         pool: CorePool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Profile of the cost over the temperature along the valley (:func:`along_valley`),
    each capture's position and tilt fitted again at every temperature.

    A scan with the positions held (as :func:`_scan` does) sees mostly the positions'
    mismatch and ripples with the carrier; a profile sees what the data say about the
    sound speed. It runs on a subset of the captures (spread over the set) and returns
    the globals at the best grid temperature (a parabola through it and its
    neighbours), the grid and the costs (data chi^2 + prior, in the fit's units).
    """
    sub, xs = _profile_subset(prob, x, int(_PROFILE["captures"]))
    t0 = prob.values(x[:prob.n_global])["temperature_c"]
    grid = t0 + np.arange(-half, half + step / 2, step)
    starts = []
    for t in grid:
        y = xs.copy()
        y[:prob.n_global] = along_valley(sub, xs[:prob.n_global], float(t))
        starts.append(y)
    c = _refit_costs(sub, starts, int(_PROFILE["nfev"]), pool)
    k = int(np.argmin(c))
    best = float(grid[k])
    if 0 < k < grid.size - 1:  # the parabola's vertex through the best and its neighbours
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        if den > 0:
            best += float(np.clip(0.5 * step * (c[k - 1] - c[k + 1]) / den, -step, step))
    xg = along_valley(prob, x[:prob.n_global], best)
    return np.concatenate([xg, x[prob.n_global:]]), grid, c


#: The room-size profile of self mode (:func:`_profile_size`): each round's grid half-width
#: and step (m), the captures it uses and the per-capture fits' evaluations.
_SIZE_GRIDS: tuple[tuple[float, float], ...] = ((0.02, 0.005), (0.01, 0.0025))
_SIZE_CAPTURES = 24
_SIZE_NFEV = 8

#: The room sizes self mode profiles (the ceiling, 2 cm above the base station, has its
#: first-order echo with the line of sight: a scan with the positions held finds it).
_SIZE_PROFILED = ("room.size_m.x", "room.size_m.y")


def _profile_size(prob: _Problem, x: np.ndarray, name: str, *, half: float, step: float,
                  pool: CorePool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Profile of the cost over one room size, each capture's position and tilt fitted
    again at every grid value (on a subset of the captures, as the temperature's).

    Issue 10's self-mode bias (the far wall x = Lx 7-14 mm short on foreign walks): a
    scan with the positions held (:func:`_scan`) has a sharp minimum at the size the
    positions and tilts were last fitted with, since a capture's sub-millimetre pose
    fits the carrier's phases of that room (dev walk 2101, 25 captures at the true
    globals: held, the cost rose 1300-2400 within 2.5 mm of the size the poses belong
    to; with the poses refitted the profile is a smooth bowl and the poses move less
    than 1 mm per cm of wall). So the captures located with the stated room held the
    wall at the stated size, and the local fit cannot cross the 2 mm ripples. The
    profile's best value is the vertex of a least-squares parabola through all grid
    points (a ripple of a few hundred on the bowl would move a three-point one), kept
    within the grid. Returns the globals and nuisances with the size at that value (the
    nuisances as they were), the grid (m) and the costs.
    """
    i = next(k for k, vs in enumerate(prob.variables) if vs == [name])
    scale = FIT_PARAMETERS[name].scale
    sub, xs = _profile_subset(prob, x, _SIZE_CAPTURES)
    now = prob.values(x[:prob.n_global])[name]
    lo, hi = prob.bounds()
    offsets = np.arange(-half, half + step / 2, step)
    starts = []
    for d in offsets:
        y = xs.copy()
        y[i] = float(np.clip(x[i] + d / scale, lo[i] + 1e-9, hi[i] - 1e-9))
        starts.append(y)
    c = _refit_costs(sub, starts, _SIZE_NFEV, pool)
    best, _ = profile_vertex(offsets, c)
    out = x.copy()
    out[i] = float(np.clip(x[i] + best / scale, lo[i] + 1e-9, hi[i] - 1e-9))
    return out, now + offsets, c


#: The joint profile of self mode (:func:`_profile_valley`): per round the half-widths of its
#: design, the temperature's (degC, along the valley) and the far walls' (m, off it).
_VALLEY_GRIDS: tuple[tuple[float, float], ...] = ((2.0, 0.015), (1.0, 0.0075))


#: The far walls profiled once more on their own after the last joint profile, at its
#: temperature: the joint surface is dominated by the temperature's steep sides and put
#: the wall x 5.7 mm short on a 12-capture walk of this project's simulator where a wall's
#: own profile at a right temperature is within 0.1-4 mm (docs/calibration.md, round 5).
#: Not y: its echo lies mostly beyond the window (7.66 m from the base station), its own
#: profile was flat or did not curve on dev walks 2101 and 3201, and the prior (part of the
#: joint surface) holds it.
_SIZE_POLISHED = ("room.size_m.x",)


def _valley_design(n_sizes: int) -> np.ndarray:
    """The design points of the joint profile in units of its half-widths: a full 3-level
    factorial over the temperature and the sizes, plus the temperature's half steps at the
    centre (the direction the valley makes shallow)."""
    axes = [np.array([-1.0, 0.0, 1.0])] * (1 + n_sizes)
    full = np.array(np.meshgrid(*axes, indexing="ij")).reshape(1 + n_sizes, -1).T
    extra = np.zeros((2, 1 + n_sizes))
    extra[:, 0] = (-0.5, 0.5)
    return np.vstack([full, extra])


def _quadratic_terms(u: np.ndarray) -> np.ndarray:
    """(n, d) points -> (n, 1 + d + d(d+1)/2) columns: 1, u_i, u_i u_j (i <= j)."""
    d = u.shape[1]
    cols = [np.ones(len(u))] + [u[:, i] for i in range(d)]
    cols += [u[:, i] * u[:, j] for i in range(d) for j in range(i, d)]
    return np.column_stack(cols)


def _gradient_hessian(b: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """A quadratic's coefficients (those of :func:`_quadratic_terms`) -> its gradient at
    the origin and its Hessian."""
    g = b[1:1 + d]
    h = np.zeros((d, d))
    k = 1 + d
    for i in range(d):
        for j in range(i, d):
            h[i, j] += b[k] if i != j else 2 * b[k]
            h[j, i] = h[i, j]
            k += 1
    return g, h


def _quadratic_fit(u: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares quadratic's coefficients through ``costs`` at ``u`` (n, d) and their
    covariance (from the points' scatter about the surface)."""
    a = _quadratic_terms(u)
    if len(u) <= a.shape[1]:
        raise ParameterError("a quadratic surface needs more points than coefficients")
    beta, *_ = np.linalg.lstsq(a, costs, rcond=None)
    resid = costs - a @ beta
    s2 = float(resid @ resid) / (len(u) - a.shape[1])
    return beta, s2 * np.linalg.pinv(a.T @ a)


def _delta_cov(f: Callable[[np.ndarray], np.ndarray], beta: np.ndarray,
               cov_beta: np.ndarray) -> np.ndarray:
    """The covariance of ``f(beta)`` by the delta method (central differences)."""
    cols = []
    for k in range(beta.size):
        e = np.zeros(beta.size)
        e[k] = 1e-6 * max(1.0, abs(beta[k]))
        cols.append((f(beta + e) - f(beta - e)) / (2 * e[k]))
    jac = np.column_stack(cols)
    return jac @ cov_beta @ jac.T


#: A surface curves along a set of coordinates: the smallest eigenvalue of its Hessian above
#: this fraction of the whole Hessian's largest (in the design's half-width units, over
#: which a direction with eigenvalue e rises e/2 from the centre to the box's edge).
_CURVE_TOL = 1e-3


def surface_vertex(u: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """The minimum of the least-squares quadratic through costs at points ``u`` (n, d), its
    covariance (the coefficients' covariance from the points' scatter about the surface,
    propagated by the delta method) and whether the surface is a bowl (positive definite
    Hessian, its smallest eigenvalue above :data:`_CURVE_TOL` times its largest: a bowl
    flat along one direction is none). Not a bowl: the best point, an infinite covariance
    and False (:func:`partial_vertex` then keeps the directions that curve)."""
    u, costs = np.asarray(u, dtype=float), np.asarray(costs, dtype=float)
    d = u.shape[1]
    beta, cov_beta = _quadratic_fit(u, costs)

    def vertex(b: np.ndarray) -> np.ndarray:
        g, h = _gradient_hessian(b, d)
        return -np.linalg.solve(h, g)

    best = u[int(np.argmin(costs))].copy()
    try:
        v = vertex(beta)
    except np.linalg.LinAlgError:
        return best, np.full((d, d), np.inf), False
    eig = np.linalg.eigvalsh(_gradient_hessian(beta, d)[1])
    if eig[0] <= _CURVE_TOL * max(float(eig[-1]), 0.0):
        return best, np.full((d, d), np.inf), False
    return v, _delta_cov(vertex, beta, cov_beta), True


@dataclass
class PartialVertex:
    """:func:`partial_vertex`'s answer, in the coordinates ``w`` it was asked about: the
    minimum (the held coordinates at their hold values), its covariance (infinite in the
    held rows and columns), which coordinates are held, and the Hessian's eigenvalues."""

    vertex: np.ndarray
    cov: np.ndarray
    held: np.ndarray
    eigenvalues: np.ndarray


def partial_vertex(w: np.ndarray, costs: np.ndarray, hold: np.ndarray, *, prefer: int = 0,
                   tol: float = _CURVE_TOL) -> PartialVertex:
    """The minimum of the least-squares quadratic through ``costs`` at points ``w`` (n, d)
    over the coordinates along which it curves, the others held at ``hold`` (d,).

    The kept set is the largest set of coordinates whose Hessian block is positive
    definite (its smallest eigenvalue above ``tol`` times the largest of the whole
    Hessian); among sets of one size, those with coordinate ``prefer`` first, then the
    one that curves most. A bowl keeps every coordinate (the vertex of
    :func:`surface_vertex`); a bowl flat along one axis or a saddle holds that axis and
    keeps the others at their minimum given it (the conditional vertex
    ``H_kk w_k = -(g_k + H_kh w_h)``); nothing curving holds all. The kept coordinates'
    covariance is the delta method's on the coefficients, as in :func:`surface_vertex`.
    Coordinates are axes: hold the ones the caller can leave as they were.
    """
    w, costs = np.asarray(w, dtype=float), np.asarray(costs, dtype=float)
    hold = np.asarray(hold, dtype=float)
    d = w.shape[1]
    beta, cov_beta = _quadratic_fit(w, costs)
    _, h = _gradient_hessian(beta, d)
    eig = np.linalg.eigvalsh(h)
    floor = tol * max(float(np.max(np.abs(eig))), 1e-300)
    best: tuple[int, bool, float, tuple[int, ...]] | None = None
    for size in range(d, 0, -1):
        for keep in combinations(range(d), size):
            low = float(np.linalg.eigvalsh(h[np.ix_(keep, keep)])[0])
            if low > floor:
                cand = (size, prefer in keep, low, keep)
                if best is None or cand[:3] > best[:3]:
                    best = cand
        if best is not None:
            break
    held = np.ones(d, dtype=bool)
    out = hold.copy()
    cov = np.full((d, d), np.inf)
    if best is None:
        return PartialVertex(out, cov, held, eig)
    k = list(best[3])
    o = [i for i in range(d) if i not in k]
    held[k] = False

    def vertex(b: np.ndarray) -> np.ndarray:
        g_, h_ = _gradient_hessian(b, d)
        return -np.linalg.solve(h_[np.ix_(k, k)], g_[k] + h_[np.ix_(k, o)] @ hold[o])

    out[k] = vertex(beta)
    cov[np.ix_(k, k)] = _delta_cov(vertex, beta, cov_beta)
    return PartialVertex(out, cov, held, eig)


@dataclass
class ValleyProfile:
    """One joint profile: the design (temperature in degC, sizes in m, absolute values), the
    costs, the names of its coordinates, the vertex (absolute) and its covariance (in the
    design's units: degC and m), and whether the costs made a bowl. Not a bowl: ``held``
    names the coordinates along which the surface does not curve, held at their stated
    values (infinite in ``cov``); the others are at their minimum given them
    (:func:`partial_vertex`)."""

    names: list[str]
    points: np.ndarray
    costs: np.ndarray
    vertex: np.ndarray
    cov: np.ndarray
    bowl: bool
    held: list[str] = field(default_factory=list)


def _profile_valley(prob: _Problem, x: np.ndarray, *, half_t: float, half_s: float,
                    pool: CorePool | None = None) -> tuple[np.ndarray, ValleyProfile]:
    """The temperature and the far walls profiled *jointly*, each capture's pose refitted at
    every design point (issue 10's self mode, round 5).

    A higher sound speed is matched almost exactly by the geometry scaled about the base
    station (:func:`along_valley`): along the valley Lx moves 4.7 mm and Ly 13 mm per
    degC. Profiled one at a time (the temperature with the walls held off the valley,
    then each wall with the temperature held), the profiles are a coordinate descent in
    a narrow tilted valley: each lands where the other left it (held-out walk 3201: the
    temperature 1.3 C low and Lx 10.9 mm short, on one line of the valley). Here the
    coordinates are the temperature *along* the valley (the sizes moving with it) and
    each far wall's offset *off* it; a quadratic surface through a 3-level factorial
    design (:func:`_valley_design`) gives their joint minimum (:func:`surface_vertex`).
    Returns x at the vertex (clipped to the design box), and the profile. When the costs
    make no bowl, the absolute temperature and sizes that curve are kept at their minimum
    with the others held at their stated values (:func:`partial_vertex`; the profile's
    ``held``), and the best design point when none curves.
    """
    names = ["temperature_c"] + [n for n in _SIZE_PROFILED if [n] in prob.variables]
    idx = [next(k for k, vs in enumerate(prob.variables) if vs == [n]) for n in names]
    sub, xs = _profile_subset(prob, x, _SIZE_CAPTURES)
    ng = prob.n_global
    design = _valley_design(len(names) - 1)
    half = np.array([half_t] + [half_s] * (len(names) - 1))
    t_now = prob.values(x[:ng])["temperature_c"]
    lo, hi = prob.bounds()

    def point(u: np.ndarray) -> np.ndarray:
        xg = along_valley(prob, x[:ng], t_now + float(u[0]) * half_t)
        for k, i in enumerate(idx[1:], start=1):
            xg[i] += float(u[k]) * half_s / FIT_PARAMETERS[names[k]].scale
        return np.clip(xg, lo[:ng] + 1e-9, hi[:ng] - 1e-9)

    starts = []
    for u in design:
        y = xs.copy()
        y[:ng] = point(u)
        starts.append(y)
    c = _refit_costs(sub, starts, _SIZE_NFEV, pool)
    v, cov_u, bowl = surface_vertex(design, c)
    # the design's coordinates (along the valley, off it) to the absolute ones: the sizes
    # move with the temperature along the valley
    per_t = (along_valley(prob, x[:ng], t_now + 1.0) - x[:ng])
    m = np.diag(half)
    for k, i in enumerate(idx[1:], start=1):
        m[k, 0] = per_t[i] * FIT_PARAMETERS[names[k]].scale * half_t
    held: list[str] = []
    if bowl:
        v = np.clip(v, -1.0, 1.0)
        cov = m @ cov_u @ m.T
    else:
        # no bowl (held-out walk 3501: flat along Ly): keep what curves
        centre = np.array([prob.values(point(np.zeros(len(names))))[n] for n in names])
        stated = np.array([prob.values(np.zeros(ng))[n] for n in names])
        v, cov, keep = valley_partial(design, c, m, half, centre, stated)
        held = [n for n, k in zip(names, keep, strict=True) if not k]
    xg = point(v)
    vals = prob.values(xg)
    absolute = np.array([vals[n] for n in names])
    pts = np.array([[prob.values(point(u))[n] for n in names] for u in design])
    out = x.copy()
    out[:ng] = xg
    return out, ValleyProfile(names, pts, c, absolute, cov, bowl, held)


def valley_partial(design: np.ndarray, costs: np.ndarray, m: np.ndarray, half: np.ndarray,
                   centre: np.ndarray, stated: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A joint profile that makes no bowl (:func:`surface_vertex`), kept where it curves.

    ``design`` (n, d) are the profile's points in its own coordinates (the temperature
    along the valley, each size off it, in half-widths), ``m`` (d, d) maps them to the
    absolute offsets from ``centre`` (degC, m; the sizes move with the temperature along
    the valley), ``half`` (d,) are the half-widths and ``stated`` (d,) the stated values.
    The quadratic is taken in the *absolute* coordinates (in half-widths about the
    centre), so a held coordinate is one the scene can leave as stated: those along which
    it does not curve are held at their stated values (within the design's box) and the
    others go to their minimum given them (:func:`partial_vertex`, the temperature kept
    first). Held-out walk 3501: flat along Ly (eigenvalue -2.9 against 1205 and 1891).

    Returns the point in the design's coordinates (the kept ones within the box; the best
    design point when nothing curves), its covariance in absolute units (infinite in the
    held rows and columns) and which coordinates are kept.
    """
    to_w = np.diag(1.0 / half) @ m
    pv = partial_vertex(design @ to_w.T, costs, np.clip((stated - centre) / half, -1.0, 1.0))
    if pv.held.all():  # nothing curves: the best design point
        return design[int(np.argmin(costs))].copy(), pv.cov, ~pv.held
    v = np.linalg.solve(to_w, np.clip(pv.vertex, -1.0, 1.0))
    return v, pv.cov * np.outer(half, half), ~pv.held


def valley_undetermined(vp: ValleyProfile) -> dict[str, str]:
    """The names a last joint profile leaves undetermined, with the reason: none for a
    bowl, the held ones otherwise (:func:`valley_partial`)."""
    if vp.bowl:
        return {}
    kept = [k for k in vp.names if k not in vp.held]
    why = ("not determined by this recording: the joint profile of the temperature and the "
           "far walls (the sound speed's valley) has no minimum")
    if kept:
        why += f" along it (held at the stated value; {', '.join(kept)} kept at their minimum given it)"
    return {n: why for n in vp.held}


def profile_vertex(grid: np.ndarray, costs: np.ndarray) -> tuple[float, float]:
    """The best value of a rippled profile and its uncertainty: the vertex of the
    least-squares parabola through every (grid, cost) point, kept within the grid, and the
    vertex's standard error from the parabola's coefficients (their covariance scaled by the
    points' scatter about it, the delta method on -b / 2a). The scatter is the ripple, so
    the error says how well this grid locates the bowl's bottom; it is infinite when the
    costs do not curve upwards (the best grid point is then returned)."""
    grid, costs = np.asarray(grid, dtype=float), np.asarray(costs, dtype=float)
    best = float(grid[int(np.argmin(costs))])
    if grid.size < 4:
        return best, float("inf")
    coef, cov = np.polyfit(grid, costs, 2, cov=True)
    a, b = float(coef[0]), float(coef[1])
    if a <= 0:
        return best, float("inf")
    v = -b / (2 * a)
    d = np.array([b / (2 * a * a), -1 / (2 * a)])
    sd = float(np.sqrt(max(float(d @ cov[:2, :2] @ d), 0.0)))
    return float(np.clip(v, grid[0], grid[-1])), sd


def _profile_subset(prob: _Problem, x: np.ndarray, n: int) -> tuple[_Problem, np.ndarray]:
    """A profile's captures (at most ``n`` of the live ones, spread over the set) and
    their part of ``x``."""
    live = np.flatnonzero(prob.weights > 0)
    pick = live[np.unique(np.linspace(0, live.size - 1, min(n, live.size)).round().astype(int))]
    per = prob.per
    xs = np.concatenate([x[:prob.n_global]] + [x[prob.n_global + i * per:prob.n_global + (i + 1) * per]
                                               for i in pick])
    return prob.subset(pick.tolist()), xs


def _measured(scene: Scene, caps: Sequence[CalCapture], positions: np.ndarray
              ) -> tuple[list[Measured], Predictor]:
    """Each capture's measured signature (its window placed about the line of sight from
    ``positions``, (n, 3) m) through the stated scene's chain, and a predictor long enough
    for every window."""
    chain = stated_chain(scene)
    bs = np.asarray(scene.base_position_m)
    c0 = chain.speed_m_s
    meas = [measure(cap, float(np.linalg.norm(p - bs)) * c0 / float(capture_speed(scene, cap)),
                    chain=chain) for cap, p in zip(caps, positions, strict=True)]
    pulse_m = chain.template.size / chain.adc_rate_hz * c0
    far = max(float(np.max([(m.k1 + 1) * chain.decimation / chain.adc_rate_hz * c0 + c0 * m.t0_s
                            for m in meas])) + pulse_m, 1.0)
    return meas, Predictor(chain, max_distance_m=far)


def _chi2(prob: _Problem, x: np.ndarray) -> np.ndarray:
    return np.array([float(np.sum(r * r)) / r.size for r in prob.per_capture(x)])


def _jacobian(prob: _Problem, x: np.ndarray) -> tuple[sparse.csr_matrix, np.ndarray]:
    """The data's Jacobian (finite differences, grouped by sparsity) and residuals at ``x``."""
    from scipy.optimize._numdiff import approx_derivative

    lo, hi = prob.bounds()
    x = _inside(prob, x)
    jac = approx_derivative(prob.data, x, method="2-point", rel_step=0.05,
                            sparsity=prob.sparsity(data_only=True), bounds=(lo, hi))
    return sparse.csr_matrix(jac), prob.data(x)


def _sigma(prob: _Problem, x: np.ndarray, width: float, *,
           jacobian: tuple[sparse.csr_matrix, np.ndarray] | None = None) -> np.ndarray:
    """1-sigma uncertainty of each global variable (dimensionless units), from the noise model.

    The posterior's curvature at ``x``: the data's Gauss-Newton information, its
    per-capture nuisances (position, tilt) marginalised through the Schur complement
    of their blocks and divided by s2 (the reduced chi^2 when above 1, times the
    samples per independent sample ``width``), plus the priors' precision. This
    describes the noise only: it knows nothing of the model's mismatch to the world
    (:func:`_uncertainty` adds the spread over captures and the fixed parameters').
    """
    jac, f = jacobian if jacobian is not None else _jacobian(prob, x)
    dof = max(f.size - x.size, 1)
    s2 = max(float(f @ f) / dof, 1.0) * width
    # cov_gg = (A - sum_i B_i D_i^-1 B_i^T)^-1, A = J_g^T J_g, B_i = J_g^T J_i, D_i = J_i^T J_i.
    ng = prob.n_global
    jg = jac[:, :ng].toarray()
    schur = jg.T @ jg
    for i in range(len(prob.caps)):
        c0 = ng + i * prob.per
        ji = jac[:, c0:c0 + prob.per].toarray()
        rows = np.flatnonzero(np.any(ji != 0, axis=1))
        if rows.size == 0:
            continue
        ji, jgi = ji[rows], jg[rows]
        d_i = ji.T @ ji
        b_i = jgi.T @ ji
        schur -= b_i @ np.linalg.pinv(d_i, rcond=1e-10, hermitian=True) @ b_i.T
    info = 0.5 * (schur + schur.T) / s2
    precision = np.zeros(ng)
    precision[prob.prior_idx] = prob.prior_inv**2
    info[np.diag_indices(ng)] += precision
    scale = np.sqrt(np.maximum(np.diag(info), 1e-300))
    corr = info / np.outer(scale, scale)
    try:
        cov = np.linalg.pinv(corr, rcond=1e-10, hermitian=True) / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        return np.full(ng, np.inf)
    d = np.diag(cov)
    zero = (np.diag(jg.T @ jg) <= 1e-300) & (precision == 0)
    return np.where(zero | ~np.isfinite(d) | (d <= 0), np.inf, np.sqrt(np.abs(d)))


@dataclass
class Uncertainty:
    """1-sigma uncertainties of the globals (the fit's units), and their parts.

    noise: the curvature over the noise model (:func:`_sigma`); spread: the delete-one
    jackknife over captures plus the priors' share; fixed: the parameters the fit holds
    fixed, moved by their tolerances (name -> shift of every global per sigma); total:
    sqrt(spread^2 + fixed^2), at least the noise's.
    """

    noise: np.ndarray
    spread: np.ndarray
    fixed: dict[str, np.ndarray]
    total: np.ndarray
    captures: int
    #: Self mode: the uncertainty with the data's hold along the sound speed's valley
    #: removed (:func:`valley_free_cov`), None when there is no valley; total is at least it.
    valley: np.ndarray | None = None
    #: The terms added in the eighth session (docs/calibration.md, "Uncertainties that
    #: cover"), each (n_global,) in the fit's units, zero where it does not apply: ``split``
    #: (a tied pair: each transducer's own value off the pair's, sigma_prior / sqrt 2),
    #: ``ripple`` (survey mode's room sizes: the neighbouring carrier cycles' minima,
    #: :func:`_ripple`) and ``correlated noise`` (the noise's term with the residuals' own
    #: correlation time, a floor). total = sqrt(max(spread^2 + fixed^2, noise^2,
    #: correlated noise^2) + split^2 + ripple^2), at least the valley's.
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    #: What the total was before those terms: max(sqrt(spread^2 + fixed^2), noise), at least
    #: the valley's (the bench prints both, the same run).
    previous: np.ndarray | None = None
    #: Warnings for the report (a lower cost one carrier cycle away).
    notes: list[str] = field(default_factory=list)
    #: The neighbouring carrier cycles :func:`_ripple` found cheaper than the fit, each
    #: (its adjusted chi^2 increment, negative; the global's index; the point, every
    #: capture's tilt refitted there): where :func:`_ripple_moves` restarts the fit.
    lower: list[tuple[float, int, np.ndarray]] = field(default_factory=list)


#: Parameters of the model that no fit moves, with the tolerance (1 sigma) of their
#: stated values: the humidity is rarely measured (a room is at 20-80 %RH); each
#: transducer's beam pattern, an ideal piston whose radius stands for a datasheet's beam
#: angle (known to about 10 %: ``piston_radius`` is relative).
CONSIDER_SIGMA: dict[str, float] = {"humidity_pct": 15.0, "piston_radius": 0.10}


def _setter(name: str, value: float) -> Callable[[Scene], Scene]:
    return lambda s: apply_offsets(s, {name: value})


def _radius_setter(which: str, factor: float) -> Callable[[Scene], Scene]:
    def change(s: Scene) -> Scene:
        tr = getattr(s, which)
        return s.replace(**{which: dataclasses.replace(tr, piston_radius_m=tr.piston_radius_m * factor)})
    return change


def _considered(prob: _Problem) -> dict[str, Callable[[Scene], Scene]]:
    """The fixed parameters of ``prob``, each a change of the scene by its tolerance: the
    humidity (unless every frame measured it), each transducer's beam pattern (its piston
    radius), every fittable parameter not fitted (but
    the base station, whose stated position and axis define the frame the room is fitted
    in) at its prior, and for each tied transducer pair the split the tie forbids (each
    transducer has its own tolerance; their difference is unseen at first order, since
    eq. 3 is symmetric in h_T and h_R, so the change is a finite one of 1 sigma)."""
    out: dict[str, Callable[[Scene], Scene]] = {}
    if not all(c.humidity_pct is not None for c in prob.caps):
        dh = CONSIDER_SIGMA["humidity_pct"]
        out["humidity_pct"] = lambda s: s.with_air(humidity_pct=float(np.clip(
            s.air.humidity_pct + dh if s.air.humidity_pct + dh <= 100 else s.air.humidity_pct - dh,
            0.0, 100.0)))
    # The beam patterns: the ceiling, 2 cm above the base station, is fitted from its
    # echo's interference with the line of sight, and that echo leaves the transmitter
    # backwards: the ratio of the two rays' amplitudes is the beam pattern's. Held at its
    # stated radius it was in no term of the ceiling's +- (held-out walk 3203: +- 0.045 mm,
    # printed 0.0000, with the ceiling 0.3 mm off, z -6.7; 0.1-0.5 mm off on every foreign
    # walk); the transmitter's radius 10 % larger moves it 0.38 mm (10 foreign captures).
    for which in ("transmitter", "receiver"):
        out[f"transducers.{which}.piston_radius_m"] = _radius_setter(
            which, 1.0 + CONSIDER_SIGMA["piston_radius"])
    fitted = {n for vs in prob.variables for n in vs}
    for n, p in FIT_PARAMETERS.items():
        if n in fitted or n.startswith("base_station.") or not np.isfinite(p.prior_sigma):
            continue
        if n.startswith("transducers."):
            which = n.split(".")[1]
            if getattr(prob.stated, which).kind != "resonator":
                continue
        v0 = stated_value(prob.stated, n)
        v = v0 + p.prior_sigma if v0 + p.prior_sigma <= p.upper else v0 - p.prior_sigma
        out[n] = _setter(n, v)
    for group in (vs for vs in prob.variables if len(vs) == 2 and vs[0].startswith("transducers.")):
        half = FIT_PARAMETERS[group[0]].prior_sigma / np.sqrt(2.0)

        def split(s: Scene, group: list[str] = group, half: float = half) -> Scene:
            return apply_offsets(s, {group[0]: stated_value(s, group[0]) + half,
                                     group[1]: stated_value(s, group[1]) - half})
        out["split of " + " and ".join(group)] = split
    return out


def _uncertainty(prob: _Problem, x: np.ndarray, width: float) -> Uncertainty:
    """The honest uncertainty of the globals at ``x`` (see :mod:`workbench.study.uncertainty`):
    the noise model's curvature, the spread over the captures (delete-one jackknife,
    each capture's nuisances projected out of its block) and the fixed parameters'
    tolerances, in the objective's own weighting (data over ``width``, priors)."""
    from .uncertainty import consider_shifts, correlation_time, jackknife_cov, project_out

    jac, f = _jacobian(prob, x)
    noise = _sigma(prob, x, width, jacobian=(jac, f))
    ng = prob.n_global
    x_in = _inside(prob, x)
    live = [i for i in range(len(prob.caps)) if prob.weights[i] > 0]
    changes = _considered(prob)
    columns: dict[str, np.ndarray] = {}
    for name, change in changes.items():
        prob.modify = change
        try:
            columns[name] = prob.data(x_in) - f
        finally:
            prob.modify = None
    jg_all = jac[:, :ng].toarray()
    jgs, rs, cols = [], [], {n: [] for n in columns}  # type: ignore[var-annotated]
    for i in live:
        r0, r1 = int(prob.rows[i]), int(prob.rows[i + 1])
        c0 = ng + i * prob.per
        ji = jac[r0:r1, c0:c0 + prob.per].toarray()
        parts = project_out(ji, jg_all[r0:r1], f[r0:r1], *[c[r0:r1] for c in columns.values()])
        jgs.append(parts[0] / np.sqrt(width))
        rs.append(parts[1] / np.sqrt(width))
        for n, c in zip(columns, parts[2:], strict=True):
            cols[n].append(c / np.sqrt(width))
    precision = np.zeros(ng)
    precision[prob.prior_idx] = prob.prior_inv**2
    if len(live) < 2:
        inf = np.full(ng, np.inf)
        return Uncertainty(noise, inf, {}, inf, len(live))
    cov, h = jackknife_cov(jgs, rs, prior_precision=precision,
                           prior_gradient=precision * x_in[:ng])
    fixed = {n: consider_shifts(h, jgs, c) for n, c in cols.items()}
    spread = np.sqrt(np.maximum(np.diag(cov), 0.0))
    var = np.diag(cov) + sum((d**2 for d in fixed.values()), np.zeros(ng))
    total = np.maximum(np.sqrt(np.maximum(var, 0.0)), noise)
    valley = None
    it = [i for i, vs in enumerate(prob.variables) if vs == ["temperature_c"]]
    fitted = {vs[0] for vs in prob.variables}
    if prob.free_positions and it and {f"room.size_m.{a}" for a in "xyz"} <= fitted:
        # the valley is flat to first order only when every wall the box can move moves
        # with the sound speed; a size held fixed speaks at first order (and is a fixed
        # parameter above)
        t_now = prob.values(x_in[:ng])["temperature_c"]
        v = along_valley(prob, x_in[:ng], t_now + 1.0) - x_in[:ng]
        c_v = valley_free_cov(h - np.diag(precision), precision, v)
        valley = np.sqrt(np.maximum(np.diag(c_v), 0.0))
        total = np.maximum(total, valley)
    previous = np.where(np.isfinite(noise), total, np.inf)
    # -- the terms of the eighth session (docs/calibration.md, "Uncertainties that cover")
    # the residuals' own correlation time, against the pulse's width the noise term assumes
    dof = max(f.size - x.size, 1)
    s2 = max(float(f @ f) / dof, 1.0) * width
    tau = correlation_time([f[int(prob.rows[i]):int(prob.rows[i + 1])] for i in live])
    noise_corr = noise * np.sqrt(max(1.0, float(f @ f) / dof * tau / s2))
    # a tied pair: each transducer's own value is off the pair's by half their difference
    split = np.zeros(ng)
    for k, vs in enumerate(prob.variables):
        if len(vs) == 2:
            split[k] = FIT_PARAMETERS[vs[0]].prior_sigma / FIT_PARAMETERS[vs[0]].scale / np.sqrt(2.0)
    lower: list[tuple[float, int, np.ndarray]] = []
    ripple, notes = _ripple(prob, x, s2, robust=np.maximum(spread, noise), naive=noise,
                            names=() if prob.free_positions else _RIPPLE_HELD, lower=lower)
    base = np.sqrt(np.maximum(np.maximum(var, noise**2), noise_corr**2))
    total = np.sqrt(base**2 + split**2 + ripple**2)
    if valley is not None:
        total = np.maximum(total, valley)
    total = np.where(np.isfinite(noise), total, np.inf)
    return Uncertainty(noise, spread, fixed, total, len(live), valley,
                       extra={"split": split, "ripple": ripple, "correlated noise": noise_corr},
                       previous=previous, notes=notes, lower=sorted(lower, key=lambda t: t[0]))


#: The carrier cycles :func:`_ripple` looks at on each side of a fitted room size: offsets
#: from 0.6 to 1.4 periods (half a wavelength of the carrier) in 0.1, the cost with the
#: poses held; the best of each side again with each capture's tilt refitted when its
#: adjusted increment is below ``_RIPPLE_REFIT`` (above it its weight is below e^-25).
_RIPPLE_GRID = np.arange(0.6, 1.45, 0.1)
#: The sizes :func:`_ripple` checks when the positions are known (survey). With free
#: positions (self mode, online) none: a scan with the poses held is steep there (each
#: capture's pose fits the carrier's phases of the room it was fitted with), so it would
#: find no neighbour whatever the data say; the far walls have their profile's term. Tried
#: for the ceiling on online dev walk 3601: no neighbour found, its z -10 to -13 unchanged.
_RIPPLE_HELD = ("room.size_m.x", "room.size_m.y", "room.size_m.z")
_RIPPLE_REFIT = 50.0
_RIPPLE_NFEV = 8


def _ripple(prob: _Problem, x: np.ndarray, s2: float, *, robust: np.ndarray,
            naive: np.ndarray, names: Sequence[str] = _RIPPLE_HELD,
            lower: list[tuple[float, int, np.ndarray]] | None = None
            ) -> tuple[np.ndarray, list[str]]:
    """Room sizes ``names``: the spread over the neighbouring carrier cycles' minima.

    Overlapping rays add with their carrier phases, so the cost over a room size has a
    local minimum every half wavelength P = c / (2 f) (4.3 mm), and the fit can settle
    one off (held-out survey 3711: room y 4.8 mm off, +- 0.2 mm; its cost 5 mm nearer the
    truth was lower by 70 in chi^2 units). For each fitted size the cost is scanned on
    0.6-1.4 P each side with the poses held, the best of each side refitted with each
    capture's pose (:func:`_fit_nuisances`: the tilt; with free positions the position
    too); its increment over the fitted cost, in the
    noise model's chi^2 units (``s2``: the reduced chi^2 times the samples per
    independent sample) and divided by (robust / naive)^2 for the parameter (the
    jackknife's variance over the noise's: the adjusted likelihood ratio), weighs the
    neighbour in :func:`~workbench.study.uncertainty.ripple_sd`. Returns the term per
    global (fit units; 0 for the others) and a warning per size whose neighbour costs
    less (and, into ``lower`` when given, its increment, index and point, the tilts refitted
    when that was cheaper). Cost: 9 evaluations per side and size, plus a tilt refit when it
    matters.
    """
    from .uncertainty import ripple_sd

    ng = prob.n_global
    out = np.zeros(ng)
    notes: list[str] = []
    chain = prob.predictor.chain
    period = chain.speed_m_s / (2.0 * chain.carrier_hz)
    lo, hi = prob.bounds()
    x = _inside(prob, x)
    f0 = prob(x)
    c0 = float(f0 @ f0)
    for k, vs in enumerate(prob.variables):
        if vs[0] not in names or not np.isfinite(naive[k]) or naive[k] <= 0:
            continue
        scale = FIT_PARAMETERS[vs[0]].scale
        adjust = (naive[k] / max(robust[k], naive[k])) ** 2
        offsets, dchi2 = [], []
        for side in (-1.0, 1.0):
            vals = x[k] + side * np.asarray(_RIPPLE_GRID) * period / scale
            vals = vals[(lo[k] < vals) & (vals < hi[k])]
            if not vals.size:
                continue
            costs = np.nan_to_num(_costs_along(prob, x, k, vals), nan=np.inf)
            j = int(np.argmin(costs))
            if not np.isfinite(costs[j]):
                continue
            best, best_c = x.copy(), float(costs[j])
            best[k] = vals[j]
            d = (best_c - c0) / s2 * adjust
            if d < _RIPPLE_REFIT:
                z = _fit_nuisances(prob, best, max_nfev=_RIPPLE_NFEV)
                fz = prob(z)
                dz = (float(fz @ fz) - c0) / s2 * adjust
                if dz < d:
                    best, d = z, dz
            offsets.append(float(best[k] - x[k]))
            dchi2.append(d)
            if d < 0 and lower is not None:
                lower.append((d, k, best))
            if d < 0:
                v = prob.values(best[:ng])[vs[0]]
                notes.append(f"{vs[0]}: the cost is lower one carrier cycle away, at {v:.4f} "
                             f"{FIT_PARAMETERS[vs[0]].unit} (by {-d:.3g} in chi^2): the fit may "
                             f"be in a wrong ripple; its +- includes the distance")
        out[k] = ripple_sd(np.array(offsets), np.array(dchi2))
    return out, notes


#: Survey mode moves the fit to a neighbouring carrier cycle when :func:`_ripple` finds its
#: adjusted chi^2 increment (the same scaling its weight uses) below -_MOVE_CHI2: a
#: likelihood ratio above e^2 (about 7.4) for the neighbour, the 2-sigma line of one
#: parameter's profile likelihood. Stated, not tuned: the neighbours found on surveys were
#: 6.4 (3711), 25 (3741), 16 (3751) below, none else below 0. At most _MOVES_MAX moves.
_MOVE_CHI2 = 4.0
_MOVES_MAX = 3


def _ripple_moves(prob: _Problem, x: np.ndarray, width: float, unc: Uncertainty, *,
                  max_nfev: int) -> tuple[np.ndarray, Uncertainty, list[dict[str, Any]]]:
    """Survey mode: move the fit to a cheaper neighbouring carrier cycle.

    Where :func:`_ripple`'s check (``unc.lower``) finds a room size's neighbouring cycle
    clearly cheaper (adjusted increment below -_MOVE_CHI2, after its tilt refit), the full
    fit is restarted from that neighbour and kept when its cost is lower than the current
    fit's; then checked again (so two cycles off is reached in two moves), at most
    _MOVES_MAX times. Returns the fit, its uncertainty and each move tried
    (parameter, from, to, the check's adjusted increment, the costs, kept). Cost: one
    fit and one uncertainty per move; nothing when no neighbour is cheaper.
    """
    ng = prob.n_global
    moves: list[dict[str, Any]] = []
    for _ in range(_MOVES_MAX):
        cand = [c for c in unc.lower if c[0] < -_MOVE_CHI2]
        if not cand:
            break
        d, k, start = cand[0]
        name = prob.variables[k][0]
        t0 = time.perf_counter()
        f0 = prob(_inside(prob, x))
        y = _fit(prob, start, max_nfev=max_nfev)
        fy = prob(_inside(prob, y))
        c0, cy = float(f0 @ f0), float(fy @ fy)
        kept = cy < c0
        moves.append({"parameter": name, "from": float(prob.values(x[:ng])[name]),
                      "to": float(prob.values(y[:ng])[name]), "check_chi2": float(d),
                      "cost_before": c0, "cost_after": cy, "kept": kept})
        if kept:
            x = y
            unc = _uncertainty(prob, x, width)
        moves[-1]["seconds"] = round(time.perf_counter() - t0, 2)
        if not kept:
            break
    return x, unc, moves


def valley_free_cov(h_data: np.ndarray, precision: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The covariance when the data say nothing along direction ``v`` and the priors do.

    In self mode the data hold the sound speed's valley (:func:`along_valley`: the
    temperature, the far walls and every position scaled together) only through
    second-order effects (rays off several surfaces, overlapping rays' interference,
    absorption), which is where a model differs from the world: on foreign walks the
    fitted temperature was 0.5-1.1 C off while the data claimed 0.01-0.1 C, and the
    captures agreed with each other (their jackknife spread was as small). So the
    stated uncertainty takes the valley coordinate as a nuisance for the data (the
    Schur complement of the data's information ``h_data`` about v,
    h - (h v)(h v)^T / v^T h v) and lets only the priors ``precision`` (diagonal) hold
    it: in the paper's office the rooms' 1 cm give the temperature about 0.7 C.
    """
    hv = h_data @ v
    den = float(v @ hv)
    h_perp = h_data - np.outer(hv, hv) / den if den > 0 else h_data
    return np.linalg.pinv(h_perp + np.diag(precision), rcond=1e-12, hermitian=True)


#: The reasons :func:`_relocate` rejects a capture for (the start of the message).
_LOCATE_REJECTS = ("not located with the fitted scene", "located with the fitted scene away")


def _robust(prob: _Problem, chi2: np.ndarray, rejected: dict[int, str], *,
            keep_relocated: bool = False) -> None:
    """Robust weights from each capture's chi^2 against the median of those in the fit: out
    (weight 0, rejected) beyond 10x, down-weighted as 3/ratio beyond 3x, else 1; a capture
    back within 10x is admitted again. ``keep_relocated``: a capture :func:`_relocate` has
    rejected stays out (the last round: its pose was not fitted with the others, and no
    relocation follows to check it again). Before round 2's eighth session the last round's
    weights re-admitted them, so the uncertainty and the report's captures used counted
    captures the fit had not used (self-mode walk 3506: 80 listed, 68 fitted; branch farwall)."""
    held = {c.seq for c, w in zip(prob.caps, prob.weights, strict=True)
            if keep_relocated and w == 0 and rejected.get(c.seq, "").startswith(_LOCATE_REJECTS)}
    med = float(np.median(chi2[prob.weights > 0])) if np.any(prob.weights > 0) else 1.0
    for i, q in enumerate(chi2):
        if prob.caps[i].seq in held:
            continue
        ratio = q / med if med > 0 else 1.0
        if ratio > 10:
            prob.weights[i] = 0.0
            rejected[prob.caps[i].seq] = f"chi2 {ratio:.1f} x the median: does not fit"
        else:
            prob.weights[i] = min(1.0, 3.0 / ratio) if ratio > 0 else 1.0
            rejected.pop(prob.caps[i].seq, None)


#: Below this many captures ``calibrate`` runs in one process unless asked otherwise: the
#: workers' start (an import of the package each) costs more than they save.
_POOL_MIN_CAPTURES = 20


def calibrate(scene: Scene, captures: Sequence[CalCapture], *, fit: Sequence[str] | None = None,
              mode: str | None = None, rounds: int = 1, max_nfev: int = 10, max_captures: int = 80,
              progress: Callable[[str, int], None] | None = None,
              locate_options: LocateOptions | None = None,
              workers: int | None = None, move_cycles: bool = False) -> CalibrationResult:
    """Fit the scene's room-wide parameters to ``captures`` (see the module docstring).

    mode : "survey" (every used capture needs ``truth_m``), "self", or None:
        survey when every capture has a truth annotation, else self.
    max_captures : at most this many usable captures are fitted, spread evenly over
        the recording (the others are listed as not needed): a walk's neighbouring
        captures say nearly the same, and the cost grows with their number.
    progress : called with (stage, count) as the work goes.
    workers : processes that share the independent pieces of the work (the captures of
        each evaluation, their locates, self mode's profile points;
        :mod:`workbench.study.corepool`); None: one per core (one process below
        20 captures), 1: this process only. The result does not depend on it.
    move_cycles : survey mode: where the ripple check finds a room size's neighbouring
        carrier cycle clearly cheaper, restart the fit there (:func:`_ripple_moves`). Off
        by default: on the three foreign dev surveys it moved (3711, 3741, 3751) it put room
        y within 0.2 mm of the truth, but the separate set's median got worse on all three
        (by 0.07-0.21 cm) and a move costs 18-45 % more evaluations; without it the check
        still warns and widens the size's +- (docs/calibration.md, eighth session).
    Raises :class:`CalibrationError` when the recording cannot support a fit.
    """
    if workers is None and len(captures) < _POOL_MIN_CAPTURES:
        workers = 1
    with CorePool(workers) as pool, one_blas_thread():
        res = _calibrate(scene, captures, fit=fit, mode=mode, rounds=rounds, max_nfev=max_nfev,
                         max_captures=max_captures, progress=progress,
                         locate_options=locate_options, pool=pool, move_cycles=move_cycles)
    res.workers = pool.workers
    res.worker_cpu_s = pool.worker_cpu_s
    if pool.broken:
        res.warnings.append(pool.broken)
    return res


def _calibrate(scene: Scene, captures: Sequence[CalCapture], *, fit: Sequence[str] | None,
               mode: str | None, rounds: int, max_nfev: int, max_captures: int,
               progress: Callable[[str, int], None] | None,
               locate_options: LocateOptions | None, pool: CorePool,
               move_cycles: bool = False) -> CalibrationResult:
    t_start = time.perf_counter()
    caps = list(captures)
    if not caps:
        raise CalibrationError("the recording holds no captures")
    if mode is None:
        mode = "survey" if all(c.truth_m is not None for c in caps) else "self"
    if mode not in MIN_CAPTURES:
        raise ParameterError(f"mode must be 'survey' or 'self', got {mode!r}")
    names = expand_fit(fit)
    warnings: list[str] = []
    if "temperature_c" in names and all(c.temperature_c is not None for c in caps):
        names.remove("temperature_c")
        warnings.append("temperature_c is not fitted: every frame carries its measured temperature")
    for which in ("transmitter", "receiver"):
        if getattr(scene, which).kind != "resonator":
            dropped = [n for n in names if n.startswith(f"transducers.{which}.")]
            names = [n for n in names if n not in dropped]
            if dropped:
                warnings.append(f"the {which} is a measured response: its center_hz and q are "
                                "not fitted")
    stated_values = {n: stated_value(scene, n) for n in names}
    chain = stated_chain(scene)
    rejected: dict[int, str] = {}
    count = [0]

    def tick(stage: str) -> Callable[[], None]:
        def f() -> None:
            count[0] += 1
            if progress:
                progress(stage, count[0])
        return f

    # -- initial positions -------------------------------------------------------------
    scene_t = scene  # the scene the captures were located with (self mode)
    located_at = scene
    x_temp = 0.0
    if mode == "survey":
        missing = [c.seq for c in caps if c.truth_m is None]
        if missing:
            raise CalibrationError(f"survey mode needs a truth annotation for every capture; "
                                   f"{len(missing)} have none (first seq {missing[0]}); use --self")
        used = caps
        pos0 = np.array([c.truth_m for c in caps], dtype=float)
    else:
        used, pos0, speeds = _locate_all(scene, caps, rejected, locate_options, tick("locate"),
                                         pool)
        # The locator fits each capture's sound speed too (with a +-1 C prior about the
        # scene's temperature): their median is where the temperature scan starts. The
        # captures are located again there until it settles (at most 3 times), so that
        # the positions the fit starts from belong to that temperature.
        if "temperature_c" in names and speeds.size:
            for _ in range(3):
                t_new = _temperature_of(float(np.median(speeds)))
                if abs(t_new - scene_t.air.temperature_c) < 0.1:
                    break
                scene_t = scene_t.with_air(temperature_c=t_new)
                used, pos0, speeds = _locate_all(scene_t, caps, rejected, locate_options,
                                                 tick("locate"), pool)
            x_temp = (scene_t.air.temperature_c - scene.air.temperature_c) / FIT_PARAMETERS[
                "temperature_c"].scale
            located_at = scene_t
    if len(used) < MIN_CAPTURES[mode]:
        raise CalibrationError(f"{len(used)} usable captures: {mode} calibration needs at least "
                               f"{MIN_CAPTURES[mode]}")
    if len(used) > max_captures:
        spread = np.unique(np.linspace(0, len(used) - 1, max_captures).round().astype(int))
        for i in set(range(len(used))) - set(spread.tolist()):
            rejected[used[i].seq] = f"not needed: the fit uses {max_captures} captures spread over the set"
        used = [used[i] for i in spread]
        pos0 = pos0[spread]
    meas, predictor = _measured(scene, used, pos0)
    variables, tied = _variables(names, warnings)
    width = _pulse_width(chain)

    def problem(vs: list[list[str]], p0: np.ndarray) -> _Problem:
        pr = _Problem(scene, used, meas, p0, vs, mode == "self", predictor, tick("fit"))
        pr.prior_weight = float(np.sqrt(width))
        pr.pool = pool
        return pr

    prob = problem(variables, pos0)
    prob.located_at = located_at
    x = np.zeros(prob.n_global + len(used) * prob.per)
    chi2_before_caps = _chi2(prob, x)
    if x_temp:
        x[[i for i, v in enumerate(variables) if v == ["temperature_c"]]] = x_temp
    undetermined: dict[str, str] = {}
    sig = np.zeros(0)
    unc = Uncertainty(sig, sig, {}, sig, 0)  # set in the last round
    profile_t = mode == "self" and ["temperature_c"] in variables
    profiles: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    valley_profiles: list[ValleyProfile] = []
    own_last: set[str] = set()  # the sizes profiled on their own in the last round
    moves: list[dict[str, Any]] = []  # survey mode: to a cheaper carrier cycle
    for rnd in range(rounds + 1):
        # self mode scans coarse again after the captures were located anew: their
        # positions were off by centimetres before, and so may the far walls be
        # self mode: the far walls are profiled with the poses refitted (_profile_size), not
        # scanned with them held (a held scan keeps the wall where the poses were located)
        profiled = [n for n in _SIZE_PROFILED if [n] in prob.variables] if mode == "self" else []
        x = _scan(prob, x, narrow=rnd > 0 and mode == "survey",
                  narrow_names=("temperature_c",) if x_temp else (),
                  skip=(("temperature_c",) if profile_t else ()) + tuple(profiled))
        x = _fit(prob, x, max_nfev=max_nfev)
        joint = profile_t and ["temperature_c"] in prob.variables and bool(profiled)
        if joint:
            # self mode: the temperature along the sound speed's valley and the far walls
            # off it, profiled together (_profile_valley)
            half_t, half_s = _VALLEY_GRIDS[min(rnd, len(_VALLEY_GRIDS) - 1)]
            x, vp = _profile_valley(prob, x, half_t=half_t, half_s=half_s, pool=pool)
            valley_profiles.append(vp)
        elif profile_t and ["temperature_c"] in prob.variables:
            # self mode: the sound speed's valley (see along_valley), profiled
            half, step = ((_PROFILE["half"], _PROFILE["step"]) if rnd == 0
                          else (4 * _PROFILE["step"] / 2, _PROFILE["step"] / 2))
            x, grid, costs = _profile_temperature(prob, x, half=half, step=step, pool=pool)
            profiles.setdefault("temperature_c", []).append((grid, costs))
        # after the last joint profile the wall x is profiled once more on its own, at the
        # joint temperature (_SIZE_POLISHED)
        polish = [n for n in profiled if n in _SIZE_POLISHED] if joint and rnd == rounds else []
        own = ([] if joint else profiled) + polish
        own_last = set(own) if rnd == rounds else set()
        for n in own:
            half_m, step_m = _SIZE_GRIDS[min(rnd, len(_SIZE_GRIDS) - 1)]
            x, grid, costs = _profile_size(prob, x, n, half=half_m, step=step_m, pool=pool)
            profiles.setdefault(n, []).append((grid, costs))
        if profiled or (profile_t and ["temperature_c"] in prob.variables):
            x = _fit(prob, x, max_nfev=max_nfev)
        final = rnd == rounds
        _robust(prob, _chi2(prob, x), rejected, keep_relocated=final)
        if rnd >= rounds - 1:
            if final:
                unc = _uncertainty(prob, x, width)
                if mode == "survey" and move_cycles:  # a cheaper carrier cycle (_ripple_moves)
                    x, unc, moves = _ripple_moves(prob, x, width, unc, max_nfev=max_nfev)
                sig = unc.noise
            else:
                sig = _sigma(prob, x, width)
            bad = [i for i, vs in enumerate(prob.variables)
                   if sig[i] * FIT_PARAMETERS[vs[0]].scale > FIT_PARAMETERS[vs[0]].resolution]
            if bad and not final:  # reset them and fit the others again without them
                for i in bad:
                    for n in prob.variables[i]:
                        s_ = sig[i] * FIT_PARAMETERS[n].scale
                        undetermined[n] = ("not determined by this recording: uncertainty "
                                           f"{s_:.3g} {FIT_PARAMETERS[n].unit} > "
                                           f"{FIT_PARAMETERS[n].resolution:g}")
                keep = [i for i in range(prob.n_global) if i not in bad]
                prob_new = problem([prob.variables[i] for i in keep], prob.p0)
                prob_new.weights = prob.weights
                prob_new.located_at = prob.located_at
                x = np.concatenate([x[keep], x[prob.n_global:]])
                prob = prob_new
        if final:
            break
        if mode == "self":
            x = _relocate(prob, x, scene, rejected, locate_options, tick("locate"), pool)
    values = prob.values(x[:prob.n_global])  # sig, unc: computed at this x in the last round
    sigma: dict[str, float] = {}
    parts: dict[str, dict[str, float]] = {}
    uncertain: list[str] = []
    for i, vs in enumerate(prob.variables):
        for n in vs:
            sc = FIT_PARAMETERS[n].scale
            noise = float(sig[i] * sc)
            sigma[n] = float(unc.total[i] * sc)
            parts[n] = {"noise": noise, "spread": float(unc.spread[i] * sc),
                        **{f"fixed: {k}": float(abs(d[i]) * sc) for k, d in unc.fixed.items()},
                        **({"valley": float(unc.valley[i] * sc)} if unc.valley is not None else {}),
                        **{k: float(v[i] * sc) for k, v in unc.extra.items() if v[i] > 0}}
            # self mode: how well the profile that placed the value locates its bowl (the
            # carrier's ripple on it), added to the total in quadrature: the wall's own
            # profile in the last round (the polished wall x after the joint one, or every
            # profiled wall without it), else the last joint profile (infinite when it
            # made no bowl)
            if n in own_last:
                grid, cost = profiles[n][-1]
                vertex_sd = profile_vertex(grid - grid[grid.size // 2], cost)[1]
            elif valley_profiles and n in valley_profiles[-1].names:
                vp = valley_profiles[-1]
                k = vp.names.index(n)
                vertex_sd = float(np.sqrt(vp.cov[k, k]))  # infinite when held
            else:
                vertex_sd = None
            if vertex_sd is not None:
                parts[n]["profile"] = vertex_sd
                sigma[n] = float(np.hypot(sigma[n], vertex_sd))
            # determined: by the recording's information (the noise's curvature); the
            # stated +- is the honest total, which may still exceed the resolution
            if noise > FIT_PARAMETERS[n].resolution:
                undetermined[n] = (f"not determined by this recording: uncertainty {noise:.3g} "
                                   f"{FIT_PARAMETERS[n].unit} > {FIT_PARAMETERS[n].resolution:g}")
            elif sigma[n] > FIT_PARAMETERS[n].resolution:
                uncertain.append(f"{n}: fitted, but its uncertainty {sigma[n]:.3g} "
                                 f"{FIT_PARAMETERS[n].unit} (the captures' spread, the fixed "
                                 f"parameters, a tied pair's split, the carrier's ripple, in "
                                 f"self mode the valley) exceeds its resolution "
                                 f"{FIT_PARAMETERS[n].resolution:g}")
    if valley_profiles:
        # the data and the priors together make no bowl along the valley: the temperature
        # and the walls along which it does not curve are not decided by this recording
        # (held at their stated values); the others are kept (held-out walk 3501)
        for n, why_ in valley_undetermined(valley_profiles[-1]).items():
            undetermined[n] = why_
            uncertain[:] = [u for u in uncertain if not u.startswith(n + ":")]
    fitted_values = {n: v for n, v in values.items() if n not in undetermined}
    out_scene = apply_offsets(scene, fitted_values)
    why = scene_is_physical(out_scene)
    if why:
        raise CalibrationError(f"the fit gives an impossible scene ({why}); nothing written")
    chi2_after_caps = _chi2(prob, x)
    w = prob.weights > 0
    if not w.any():
        raise CalibrationError("every capture was rejected as not fitting")
    sizes = np.array([m.size for m in meas])
    before = float(np.sum(chi2_before_caps[w] * sizes[w]) / np.sum(sizes[w]))
    after = float(np.sum(chi2_after_caps[w] * sizes[w]) / np.sum(sizes[w]))
    if after > before * 1.001:
        raise CalibrationError(f"the fit does not improve on the stated scene (chi^2 per sample "
                               f"{before:.3f} -> {after:.3f}); nothing written")
    if "temperature_c" not in names and any(c.temperature_c is not None for c in caps):
        temps = [c.temperature_c for c in caps if c.temperature_c is not None]
        out_scene = out_scene.with_air(temperature_c=float(np.median(temps)))
        warnings.append(f"temperature_c set to the frames' median measured {np.median(temps):.2f} C")
    for n, why_ in undetermined.items():
        warnings.append(f"{n}: {why_}; left as stated")
    warnings += unc.notes + uncertain
    pos, _ = prob.poses(x)
    positions = ({c.seq: [round(float(v), 4) for v in p] for c, p in zip(used, pos, strict=True)}
                 if mode == "self" else {})
    return CalibrationResult(
        scene=out_scene, stated=scene, mode=mode,
        values={n: values.get(n, stated_values[n]) if n not in undetermined else stated_values[n]
                for n in stated_values},
        sigma=sigma, sigma_parts=parts, stated_values=stated_values, undetermined=undetermined,
        tied=tied,
        chi2_before=before, chi2_after=after,
        used=[c.seq for c, wi in zip(used, prob.weights, strict=True) if wi > 0],
        rejected=rejected, positions=positions, warnings=warnings,
        elapsed_s=time.perf_counter() - t_start, evaluations=count[0], profiles=profiles,
        valley_profiles=valley_profiles, moves=moves)


def capture_speed(scene: Scene, cap: CalCapture) -> float:
    from .objective import speed

    return speed(capture_scene(scene, cap).air.temperature_c)


def _locators(scene: Scene, options: LocateOptions | None) -> Callable[[CalCapture], Locator]:
    # Without the search off the LoS sphere (stage 9) unless the caller's options ask for
    # it: a capture whose LoS is blocked is an outlier for the fit either way (the screen
    # and the robust weights take it out), stage 9 costs about 5 times a whole locate, and
    # the calibration benchmark (benchmarks/results/calibrate.txt) was measured without it.
    if options is None:
        options = dataclasses.replace(LocateOptions(), off_sphere=False)
    cache: dict[tuple[float, float], Locator] = {}

    def get(cap: CalCapture) -> Locator:
        s = capture_scene(scene, cap)
        key = (round(s.air.temperature_c, 1), round(s.air.humidity_pct, 0))
        if key not in cache:
            cache[key] = Locator(s.with_air(temperature_c=key[0], humidity_pct=key[1])
                                 if s is not scene else scene, options)
        return cache[key]

    return get


#: What self mode keeps of one locate: the status, the position (m) and the sound speed.
_Located = tuple[str, "np.ndarray | None", "float | None"]


def _locate_piece(scene: Scene, options: LocateOptions | None, caps: list[CalCapture],
                  tick: Callable[[], None] | None = None) -> list[_Located]:
    """Each of ``caps`` located with ``scene`` (in this process or a worker's)."""
    get = _locators(scene, options)
    out: list[_Located] = []
    for cap in caps:
        r = get(cap).locate(cap.samples, t0_s=cap.t0_s)
        if tick:
            tick()
        out.append((r.status, None if r.position_m is None else np.asarray(r.position_m, dtype=float),
                    None if r.speed_m_s is None else float(r.speed_m_s)))
    return out


def _locate_many(scene: Scene, options: LocateOptions | None, caps: list[CalCapture],
                 tick: Callable[[], None], pool: CorePool | None) -> list[_Located]:
    """:func:`_locate_piece` over ``caps``, shared among ``pool``'s workers (each capture is
    located on its own; a worker builds its locators once per piece)."""
    if pool is None or pool.workers == 1 or len(caps) < 2:
        return _locate_piece(scene, options, caps, tick)
    size = -(-len(caps) // (2 * pool.workers))
    out: list[_Located] = []
    for part in pool.imap(_locate_piece, [(scene, options, [caps[i] for i in idx])
                                          for idx in chunks(len(caps), size)]):
        out += part
        for _ in part:
            tick()
    return out


def _locate_all(scene: Scene, caps: list[CalCapture], rejected: dict[int, str],
                options: LocateOptions | None, tick: Callable[[], None],
                pool: CorePool | None = None) -> tuple[list[CalCapture], np.ndarray, np.ndarray]:
    used, pos, speeds = [], [], []
    for cap, (status, position, speed_) in zip(caps, _locate_many(scene, options, caps, tick, pool),
                                               strict=True):
        if status == "ok" and position is not None:
            used.append(cap)
            pos.append(position)
            if speed_ and cap.temperature_c is None:
                speeds.append(speed_)
            rejected.pop(cap.seq, None)
        else:
            rejected[cap.seq] = f"not located ({status})"
    return used, np.array(pos).reshape(-1, 3), np.array(speeds)


def _temperature_of(speed_m_s: float) -> float:
    """The inverse of c = 343.2 sqrt(T / 293.15) (``physics.air.speed_of_sound``)."""
    return float(293.15 * (speed_m_s / 343.2) ** 2 - 273.15)


def _relocate(prob: _Problem, x: np.ndarray, stated: Scene, rejected: dict[int, str],
              options: LocateOptions | None, tick: Callable[[], None],
              pool: CorePool | None = None) -> np.ndarray:
    """Locate the used captures again with the fitted scene; a capture whose new estimate is
    a different mode (> 0.3 m from its fitted position) is rejected."""
    fitted = prob.scene(x[:prob.n_global])
    # the sound speed as fitted: a position then belongs to it (poses scales about it)
    opts = dataclasses.replace(options or LocateOptions(), estimate_speed=False)
    pos, _ = prob.poses(x)
    x = x.copy()
    live = [i for i in range(len(prob.caps)) if prob.weights[i] != 0]
    found = _locate_many(fitted, opts, [prob.caps[i] for i in live], tick, pool)
    for i, (status, position, _) in zip(live, found, strict=True):
        cap = prob.caps[i]
        if status != "ok" or position is None:
            prob.weights[i] = 0.0
            rejected[cap.seq] = f"not located with the fitted scene ({status})"
        elif np.linalg.norm(position - pos[i]) > 0.3:
            prob.weights[i] = 0.0
            rejected[cap.seq] = "located with the fitted scene away from its fitted position"
        else:  # alternate: the locator's position with the fitted scene is the new start
            prob.p0[i] = position
            c0 = prob.n_global + i * prob.per
            x[c0:c0 + 3] = 0.0
    prob.located_at = fitted
    return x
