"""The match map and signature figures, and the labels of the viewer's text (issue 14 items 9, 10).

The match map was a 282 x 1116 px image without axes; it is now a figure like the
paper's Fig. 7 (theta, phi in degrees), cropped to the candidates, fitting the panel,
with the modes marked.
"""

from __future__ import annotations

import numpy as np

from workbench.app import figures
from workbench.app.panels import match_map_image
from workbench.app.session import MATCH_VALUE_HELP, CaptureView
from workbench.match import LocateResult


def _result() -> LocateResult:
    step = 0.02
    th, ph = np.meshgrid(np.arange(0.2, 1.2, step), np.arange(-0.9, -0.1, step), indexing="ij")
    th, ph = th.ravel(), ph.ravel()
    # two modes: the best at (0.85, -0.6), a weaker one at (0.4, -0.3)
    match = (-50.0 * ((th - 0.85) ** 2 + (ph + 0.6) ** 2)
             + 3.0 * np.exp(-400.0 * ((th - 0.4) ** 2 + (ph + 0.3) ** 2)))
    base = np.array([0.95, 0.04, 2.95])
    r = 2.89

    def pos(t: float, p: float) -> np.ndarray:
        return base + r * np.array([np.cos(p) * np.cos(t), np.cos(p) * np.sin(t), np.sin(p)])

    cand = np.stack([pos(t, p) for t, p in zip(th, ph, strict=True)])
    return LocateResult(status="ambiguous", position_m=pos(0.85, -0.6),
                        alternatives_m=[pos(0.4, -0.3)], d_los_m=r, candidates_m=cand,
                        theta=th, phi=ph, match=match)


def test_match_map_has_degree_axes_cropped_to_the_candidates_and_fits_the_panel() -> None:
    res = _result()
    cv = CaptureView(seq=7, result=res, truth_m=res.position_m + [0.01, 0, 0], error_m=0.01,
                     n_samples=100, t0_s=0.0, seconds=0.1, scores=(-1.0, -1.5))
    img, values, vmin, vmax, legend, marks = match_map_image(
        cv, scale="rank", step_rad=0.02, center=np.array([0.95, 0.04, 2.95]))
    assert img is not None and img.shape == (330, 400, 3)  # not 1116 px tall
    assert [m.kind for m in marks] == ["estimate", "alternative", "truth"]
    assert marks[1].label == "1 (-0.50)"  # numbered, with its match value below the best
    np.testing.assert_allclose([marks[0].theta, marks[0].phi], [0.85, -0.6], atol=1e-9)
    fig = figures.match_map_figure(res.theta, res.phi, values, step_rad=0.02, vmin=vmin,
                                   vmax=vmax, scale_label=legend, marks=marks)
    ax = fig.axes[0]
    assert "θ" in ax.get_xlabel() and "deg" in ax.get_xlabel()
    assert "φ" in ax.get_ylabel() and "deg" in ax.get_ylabel()
    lo, hi = ax.get_xlim()  # cropped to the candidates (+ half a cell)
    assert abs(lo - np.degrees(0.2 - 0.01)) < 1e-6 and abs(hi - np.degrees(1.18 + 0.01)) < 1e-6
    texts = [t.get_text() for t in ax.texts] + [t.get_text() for t in fig.texts]
    assert "estimate" in texts and "truth" in texts and "1 (-0.50)" in texts
    assert any("outside the room" in t for t in texts)


def test_signature_figure_and_match_value_help() -> None:
    fig = figures.signature_figure(np.linspace(0, 10, 50), np.ones(50), np.zeros(50))
    png = figures.to_png(fig)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.axes[0].get_xlabel() == "path length d (m)"
    assert "-chi^2/K" in MATCH_VALUE_HELP["wls"] and "higher is better" in MATCH_VALUE_HELP["wls"]
