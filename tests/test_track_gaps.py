"""Regression: with repeated sequence-number gaps the track coasted for ever.

Found by the viewer's soak (benchmarks/bench_track_viewer.py): on a loaded
machine the viewer's latest-wins runner tracks only every few captures, so
every capture follows a gap. After a gap the hypotheses are too uncertain for a
local search, the full search's fix updates one of them, and the others coasted
at no cost: the measured hypothesis paid the motion model's log probability of
its fix, the coasting ones paid nothing, so a coasting hypothesis became the
best and the status stayed "coasted" (17 of 29 captures of a foreign walk
tracked every 7th capture). Now a hypothesis the whole grid search found nothing
near pays a missed detection.
"""

from __future__ import annotations

import numpy as np
from test_track_filter import Scripted, run, walk

from workbench.track import Tracker


def test_repeated_gaps_after_an_ambiguous_start_track_the_truth():
    truth = walk(120, v=(0.0, 0.8, 0.0), start=(1.7, 1.7, 1.2))
    keep = list(range(0, 120, 7))  # every 7th capture: gaps of 6
    # the first capture is ambiguous: two decoys (above the truth) fit nearly as well
    caps = [{"truth": truth[k],
             "decoys": [(truth[k] + [0.0, 0.5, 0.8], 1.01), (truth[k] + [0.05, 0.7, 1.6], 1.08)]
             if k == 0 else []} for k in keep]
    ups = run(Tracker(Scripted()), caps, seqs=keep)
    later = ups[3:]
    assert all(u.status == "ok" for u in later), [u.status for u in later]
    err = [float(np.linalg.norm(u.position_m - truth[k])) for u, k in zip(later, keep[3:],
                                                                           strict=True)]
    assert max(err) < 0.05, err
