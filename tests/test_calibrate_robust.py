"""The self-mode loop's robust weights (``workbench.study.calibrate._robust``).

What broke (round 2, eighth session, found by branch farwall on self-mode walk 3506): the
last round's robust weights re-admitted the captures the relocation before it had rejected,
so the uncertainty and the report's "captures used" counted 80 captures where the fit had
used 68."""

from types import SimpleNamespace

import numpy as np

from workbench.study.calibrate import _robust


def _prob(weights):
    return SimpleNamespace(caps=[SimpleNamespace(seq=100 + i) for i in range(len(weights))],
                           weights=np.array(weights, dtype=float))


def test_robust_weights_by_hand():
    prob = _prob([1.0] * 5)
    rejected: dict[int, str] = {}
    _robust(prob, np.array([1.0, 1.0, 1.0, 6.0, 30.0]), rejected)  # median 1
    np.testing.assert_allclose(prob.weights, [1.0, 1.0, 1.0, 0.5, 0.0])
    assert list(rejected) == [104] and rejected[104].startswith("chi2 30.0 x the median")


def test_the_last_round_keeps_out_the_captures_the_relocation_rejected():
    rejected = {101: "not located with the fitted scene (ambiguous)",
                102: "located with the fitted scene away from its fitted position",
                103: "chi2 12.0 x the median: does not fit"}
    chi2 = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    # an earlier round: every capture that fits is admitted again (the relocation after it
    # checks them again)
    prob = _prob([1.0, 0.0, 0.0, 0.0, 1.0])
    _robust(prob, chi2, dict(rejected))
    np.testing.assert_allclose(prob.weights, 1.0)
    # the last round: the relocation's rejections stand, a chi^2 rejection is re-judged
    prob = _prob([1.0, 0.0, 0.0, 0.0, 1.0])
    rej = dict(rejected)
    _robust(prob, chi2, rej, keep_relocated=True)
    np.testing.assert_allclose(prob.weights, [1.0, 0.0, 0.0, 1.0, 1.0])
    assert set(rej) == {101, 102}
