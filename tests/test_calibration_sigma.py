"""Uncertainties that cover (eighth session, docs/calibration.md): the captures-clustered
jackknife on a linear model with clustered noise, the carrier's ripple term, a tied pair's
split and the residuals' correlation time."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.study.uncertainty import correlation_time, jackknife_cov, ripple_sd


def test_clustered_jackknife_covers_clustered_noise_where_the_naive_one_does_not():
    # y = a + b t + e, e = one offset and one slope per cluster (a capture's model error)
    # plus white noise: the naive Gauss-Newton sigma counts every sample as independent and
    # undercovers badly; the jackknife over clusters (the cluster-robust covariance)
    # covers at about 68 % (Monte Carlo, 300 repetitions, 24 clusters of 40 samples)
    rng = np.random.default_rng(11)
    n_c, k, reps = 24, 40, 300
    truth = np.array([1.0, -0.5])
    hit_naive, hit_jack = [], []
    for _ in range(reps):
        a_s, y_s = [], []
        for _c in range(n_c):
            t = rng.uniform(-1, 1, k)
            a = np.column_stack([np.ones(k), t])
            e = rng.normal(0, 0.5) + rng.normal(0, 0.5) * t + rng.normal(0, 0.1, k)
            a_s.append(a)
            y_s.append(a @ truth + e)
        a_all, y_all = np.vstack(a_s), np.concatenate(y_s)
        est = np.linalg.lstsq(a_all, y_all, rcond=None)[0]
        r = y_all - a_all @ est
        s2 = float(r @ r) / (r.size - 2)
        naive = np.sqrt(np.diag(np.linalg.inv(a_all.T @ a_all)) * s2)
        cov, _ = jackknife_cov(a_s, [ai @ est - yi for ai, yi in zip(a_s, y_s, strict=True)])
        jack = np.sqrt(np.diag(cov))
        hit_naive.append(np.abs(est - truth) <= naive)
        hit_jack.append(np.abs(est - truth) <= jack)
    cover_naive, cover_jack = np.mean(hit_naive), np.mean(hit_jack)
    assert cover_naive < 0.35, cover_naive  # what the noise model alone states
    assert 0.6 <= cover_jack <= 0.78, cover_jack


def test_ripple_sd_closed_forms():
    p = 4.3
    # a neighbour far higher: no weight; one far lower: the error is its distance
    assert ripple_sd(np.array([-p, p]), np.array([400.0, 400.0])) == pytest.approx(0.0, abs=1e-30)
    assert ripple_sd(np.array([-p, p]), np.array([-70.0, 900.0])) == pytest.approx(p, rel=1e-9)
    # two neighbours as likely as the fit: a three-point mixture, sqrt(2/3) p about 0
    assert ripple_sd(np.array([-p, p]), np.zeros(2)) == pytest.approx(np.sqrt(2 / 3) * p)
    # one neighbour 2 in chi^2 above: weight e^-1 against 1
    w = np.exp(-1.0)
    assert ripple_sd(np.array([p]), np.array([2.0])) == pytest.approx(p * np.sqrt(w / (1 + w)))
    assert ripple_sd(np.array([]), np.array([])) == 0.0
    with pytest.raises(ParameterError):
        ripple_sd(np.array([1.0, 2.0]), np.array([1.0]))


def test_correlation_time_of_white_noise_and_of_a_moving_average():
    rng = np.random.default_rng(3)
    white = [rng.normal(size=3000) for _ in range(8)]
    assert correlation_time(white) == pytest.approx(1.0, abs=0.2)
    box = [np.convolve(rng.normal(size=3000), np.ones(9) / 3, "same") for _ in range(8)]
    assert correlation_time(box) == pytest.approx(9.0, rel=0.1)
    with pytest.raises(ParameterError):
        correlation_time([np.zeros(2)])


def _survey_problem(office, variables, seed=5):
    from test_calibrate import _captures

    from workbench.scene import Room
    from workbench.study.calibrate import _measured, _Problem, _pulse_width
    from workbench.study.objective import stated_chain

    world = office.replace(room=Room(size_m=(3.73, 7.69, 2.97), reflection=office.room.reflection))
    pts = [(0.8, 6.9, 1.2), (2.9, 6.6, 1.4), (1.9, 7.2, 1.1), (1.2, 5.8, 1.5), (2.5, 7.3, 1.3),
           (3.2, 6.2, 1.2)]
    caps = _captures(world, seed, positions=pts)
    meas, pred = _measured(office, caps, np.array(pts, dtype=float))
    width = _pulse_width(stated_chain(office))
    prob = _Problem(office, caps, meas, np.array(pts, dtype=float), variables, False, pred, None)
    prob.prior_weight = float(np.sqrt(width))
    return prob, width


def test_survey_sigma_covers_a_fit_one_carrier_cycle_off(office):
    # Regression (held-out survey 3711, benchmarks/results/calibrate.txt): room y came out
    # 4.8 mm off, one carrier cycle (half a wavelength of path per unit of wall, 4.3 mm),
    # with +- 0.2 mm (z +24): the cost over a wall ripples, the fit had settled in a
    # neighbouring ripple, and every local term (noise, jackknife, fixed parameters) was
    # blind to it. Here a fit started one cycle off settles in that ripple; its stated
    # +- must cover the error (the ripple term), and a warning says so; started at the
    # truth the term stays far below a cycle. A tied pair's +- includes its split.
    from workbench.study.calibrate import _fit, _uncertainty
    from workbench.study.fitparams import FIT_PARAMETERS

    pair = ["transducers.transmitter.center_hz", "transducers.receiver.center_hz"]
    variables = [["temperature_c"], ["room.size_m.y"], pair]
    prob, width = _survey_problem(office, variables)
    sc = FIT_PARAMETERS["room.size_m.y"].scale
    period = prob.predictor.chain.speed_m_s / (2 * prob.predictor.chain.carrier_hz)
    n_x = prob.n_global + len(prob.caps) * prob.per
    start_true = np.zeros(n_x)
    start_true[1] = -0.01 / sc  # the world's 7.69 m against the stated 7.70
    results = {}
    for label, start in (("true", start_true), ("cycle off", start_true.copy())):
        if label == "cycle off":
            start[1] += period / sc
        x = _fit(prob, start, max_nfev=10)
        err = float(prob.values(x[:prob.n_global])["room.size_m.y"] - 7.69)
        results[label] = (err, _uncertainty(prob, x, width))
    err, unc = results["cycle off"]
    assert abs(err) > 0.5 * period, err  # the fit stayed in the neighbouring ripple
    assert abs(err) > 5 * unc.previous[1] * sc, (err, unc.previous[1] * sc)  # what broke
    assert abs(err) <= 2 * unc.total[1] * sc, (err, unc.total[1] * sc)
    assert any(n.startswith("room.size_m.y: the cost is lower one carrier cycle away")
               for n in unc.notes), unc.notes
    err_t, unc_t = results["true"]
    assert abs(err_t) < 0.3 * period
    assert unc_t.extra["ripple"][1] * sc < 0.25 * period
    assert not unc_t.notes
    # the tied pair: each transducer's own value is off the pair's by sigma_prior / sqrt 2
    split = unc_t.extra["split"][2] * FIT_PARAMETERS[pair[0]].scale
    assert split == pytest.approx(FIT_PARAMETERS[pair[0]].prior_sigma / np.sqrt(2))
    assert unc_t.total[2] >= unc_t.extra["split"][2]
    assert unc_t.extra["split"][0] == unc_t.extra["split"][1] == 0.0


def test_the_header_names_the_new_parts():
    from types import SimpleNamespace

    from workbench.study.calibrate import header_lines

    fit = SimpleNamespace(
        stated_values={"room.size_m.y": 7.7, "transducers.transmitter.q": 12.0},
        values={"room.size_m.y": 7.6948, "transducers.transmitter.q": 10.6},
        sigma={"room.size_m.y": 0.0046, "transducers.transmitter.q": 2.2}, undetermined={},
        tied=[], used=[0, 1], rejected={}, warnings=[],
        sigma_parts={"room.size_m.y": {"noise": 5.6e-5, "spread": 2e-4, "ripple": 0.0046,
                                       "correlated noise": 6.5e-5},
                     "transducers.transmitter.q": {"noise": 0.12, "spread": 0.14, "split": 2.1}})
    lines = header_lines(fit)
    assert "the carrier's ripple 0.0046" in lines[0] and "the correlated noise 6.5e-05" in lines[0]
    assert "the tie's split 2.1" in lines[1] and "ripple" not in lines[1]


def test_no_ripple_check_with_free_positions(office, monkeypatch):
    # self mode and online: a scan with the poses held cannot see a neighbouring cycle
    # (each pose fits the carrier's phases of its room), so no size is checked there;
    # with the positions known every room size is
    from workbench.study import calibrate as cal

    asked: list[tuple[str, ...]] = []
    real = cal._ripple

    def spy(*args, **kw):
        asked.append(tuple(kw["names"]))
        return real(*args, **kw)

    monkeypatch.setattr(cal, "_ripple", spy)
    prob, width = _survey_problem(office, [["temperature_c"], ["room.size_m.z"]])
    prob.free_positions, prob.per = True, 5
    x = np.zeros(prob.n_global + len(prob.caps) * prob.per)
    unc = cal._uncertainty(prob, x, width)
    assert asked == [()]
    assert np.all(unc.extra["ripple"] == 0.0) and not unc.notes
    assert np.all(np.isfinite(unc.total[np.isfinite(unc.noise)]))
    prob, width = _survey_problem(office, [["temperature_c"], ["room.size_m.z"]])
    cal._uncertainty(prob, np.zeros(prob.n_global + len(prob.caps) * prob.per), width)
    assert asked[-1] == ("room.size_m.x", "room.size_m.y", "room.size_m.z")


@pytest.mark.parametrize("cycles", [1, 2])
def test_survey_fit_moves_back_from_one_and_two_carrier_cycles_off(office, cycles):
    # Regression (surveys 3711, 3751: room y one carrier cycle off, +4.8 / +4.9 mm; 3741:
    # two cycles off, -9.7 mm): the check found the neighbouring cycle cheaper and only
    # widened the +-. Now the survey fit restarts there and keeps the refit when it costs
    # less, again from there (two cycles off takes two moves), and ends at the truth.
    from workbench.study.calibrate import _MOVES_MAX, _fit, _ripple_moves, _uncertainty
    from workbench.study.fitparams import FIT_PARAMETERS

    prob, width = _survey_problem(office, [["temperature_c"], ["room.size_m.y"]])
    sc = FIT_PARAMETERS["room.size_m.y"].scale
    period = prob.predictor.chain.speed_m_s / (2 * prob.predictor.chain.carrier_hz)
    start = np.zeros(prob.n_global + len(prob.caps) * prob.per)
    start[1] = (-0.01 + cycles * period) / sc  # the world's 7.69 m, `cycles` ripples up
    x = _fit(prob, start, max_nfev=10)
    err0 = float(prob.values(x[:prob.n_global])["room.size_m.y"] - 7.69)
    assert abs(err0) > (cycles - 0.5) * period, err0  # it settled that many cycles off
    unc = _uncertainty(prob, x, width)
    x2, unc2, moves = _ripple_moves(prob, x, width, unc, max_nfev=10)
    err = float(prob.values(x2[:prob.n_global])["room.size_m.y"] - 7.69)
    assert abs(err) < 0.3 * period, (err0, err, moves)
    kept = [m for m in moves if m["kept"]]
    assert cycles <= len(kept) <= _MOVES_MAX, moves
    assert kept[0]["from"] == pytest.approx(7.69 + err0)
    assert kept[-1]["to"] == pytest.approx(7.69 + err)
    assert all(m["cost_after"] < m["cost_before"] and m["check_chi2"] < -4 for m in kept)
    # after the moves no neighbour is cheaper, and the +- is back to a fraction of a cycle
    assert not unc2.notes and unc2.total[1] * sc < 0.25 * period


def test_survey_fit_does_not_move_when_no_neighbour_is_cheaper(office):
    from workbench.study.calibrate import _fit, _ripple_moves, _uncertainty
    from workbench.study.fitparams import FIT_PARAMETERS

    prob, width = _survey_problem(office, [["temperature_c"], ["room.size_m.y"]])
    start = np.zeros(prob.n_global + len(prob.caps) * prob.per)
    start[1] = -0.01 / FIT_PARAMETERS["room.size_m.y"].scale  # at the truth
    x = _fit(prob, start, max_nfev=10)
    unc = _uncertainty(prob, x, width)
    assert not unc.lower
    x2, unc2, moves = _ripple_moves(prob, x, width, unc, max_nfev=10)
    assert moves == [] and unc2 is unc and np.array_equal(x2, x)


def test_the_header_and_report_say_the_fit_moved():
    from types import SimpleNamespace

    from workbench.study.calibrate import header_lines

    move = {"parameter": "room.size_m.y", "from": 7.6948, "to": 7.6899, "check_chi2": -70.0,
            "cost_before": 1234.5, "cost_after": 1200.1, "kept": True, "seconds": 3.0}
    fit = SimpleNamespace(stated_values={"room.size_m.y": 7.7}, values={"room.size_m.y": 7.6899},
                          sigma={"room.size_m.y": 1e-4}, undetermined={}, tied=[], used=[0, 1],
                          rejected={}, warnings=[], moves=[move])
    lines = header_lines(fit)
    assert any(ln.startswith("Moved room.size_m.y a carrier cycle, from 7.6948 to 7.6899 m")
               for ln in lines), lines
    fit.moves = [dict(move, kept=False, cost_after=1300.0)]
    assert any(ln.startswith("Not moved: room.size_m.y") for ln in header_lines(fit))


def test_the_survey_fit_moves_cycles_only_when_asked():
    """The moves are opt-in (``calibrate(move_cycles=True)``, ``--move-cycles``): on the dev
    surveys they moved, the sizes came right and the located median got worse."""
    import inspect

    from workbench.cli import build_parser
    from workbench.study.calibrate import calibrate

    assert inspect.signature(calibrate).parameters["move_cycles"].default is False
    p = build_parser()
    base = ["calibrate", "dijk2003-office", "x.usig", "-o", "y.toml"]
    assert p.parse_args(base).move_cycles is False
    assert p.parse_args([*base, "--move-cycles"]).move_cycles is True
