"""The ceiling's uncertainty in self mode (issue 10): the beam patterns are a fixed parameter.

What broke (held-out walk 3203): the ceiling was fitted 0.3 mm from the truth with a stated
+- 0.045 mm (printed 0.0000 by bench_calibrate.py, z -6.7), and 0.1-0.5 mm off on every
foreign walk. The ceiling, 2 cm above the base station, is fitted from its echo's
interference with the line of sight; that echo leaves the transmitter backwards, the line
of sight forwards, so the ratio of their amplitudes - the transducer's beam pattern -
places it. The beam pattern (an ideal piston of the stated radius) was held fixed and was
in none of the terms of the +- (noise, spread, fixed parameters). It is now a considered
parameter (``calibrate.CONSIDER_SIGMA``, 10 % of the radius), and its linear shift must be
the size and sign of what a refit with that beam pattern gives.
"""

from __future__ import annotations

import numpy as np
import pytest
from calibration_walk import POSITIONS, walk_captures

from workbench.scene import Room
from workbench.study.calibrate import (
    CONSIDER_SIGMA,
    _fit,
    _fit_nuisances,
    _measured,
    _Problem,
    _pulse_width,
    _radius_setter,
    _uncertainty,
)
from workbench.study.objective import stated_chain


def test_the_ceilings_uncertainty_holds_the_transmitters_beam_pattern(office):
    world = office.replace(room=Room(size_m=(3.73, 7.70, 2.975), reflection=office.room.reflection))
    caps = walk_captures(world, POSITIONS, 31)
    meas, predictor = _measured(office, caps, POSITIONS)
    prob = _Problem(office, caps, meas, POSITIONS, [["room.size_m.z"], ["room.reflection.z1"]], True,
                    predictor, None)
    width = _pulse_width(stated_chain(office))
    prob.prior_weight = float(np.sqrt(width))
    x = np.zeros(2 + 5 * len(caps))
    x[0] = 0.5  # the world's ceiling, 5 mm above the stated one (fit units: cm)
    x = _fit(prob, _fit_nuisances(prob, x, max_nfev=15), max_nfev=15)
    assert prob.values(x[:2])["room.size_m.z"] == pytest.approx(2.975, abs=3e-4)
    unc = _uncertainty(prob, x, width)
    key = "transducers.transmitter.piston_radius_m"
    assert key in unc.fixed and "transducers.receiver.piston_radius_m" in unc.fixed
    predicted = float(unc.fixed[key][0])  # the ceiling's shift per tolerance (cm)
    # the same fit with the transmitter's piston larger by its tolerance
    prob.modify = _radius_setter("transmitter", 1.0 + CONSIDER_SIGMA["piston_radius"])
    try:
        moved = _fit(prob, x, max_nfev=15)
    finally:
        prob.modify = None
    actual = float(moved[0] - x[0])
    assert abs(actual) > 0.005  # the beam pattern moves the ceiling by more than 0.05 mm
    # the linear shift (the consider covariance) against the refit, on an objective that
    # ripples with the carrier: the same sign and size (measured: -0.30 mm predicted,
    # -0.16 mm refitted with 15 evaluations)
    assert 0.4 < predicted / actual < 2.5
    # and the stated +- holds it
    assert unc.total[0] >= abs(predicted)
