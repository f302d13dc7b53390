"""The signature chain and the expected signature (paper section 5.1)."""

import numpy as np
import pytest

from workbench.dsp.chain import build_chain, compensation, signature
from workbench.dsp.expected import expected_baseband, expected_signature
from workbench.errors import ParameterError
from workbench.physics.rays import arrivals
from workbench.physics.synth import add_noise_and_quantise, clean_capture, synthesise_capture


def random_positions(office, n, seed, *, lo=(0.05, 0.05, 0.05)):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, np.array(office.room.size_m) - 0.05, size=(n, 3))


@pytest.mark.parametrize("t0_s", [0.0, 0.0021])
def test_expected_equals_chain_on_noise_free_capture(office, office_model, office_chain, t0_s):
    """Consistency: exact (no quantisation) over many random positions of the shipped scene."""
    for x in random_positions(office, 25, seed=11):
        arr = arrivals(office, x, model=office_model)
        y = clean_capture(arr.delay_s, arr.amplitude, template=office_chain.template,
                          adc_rate_hz=office.signal.adc_rate_hz, n_samples=12500, t0_s=t0_s)
        meas = signature(y, t0_s=t0_s, chain=office_chain)
        exp = expected_signature(office, x, chain=office_chain, n_samples=12500, t0_s=t0_s,
                                 model=office_model)
        np.testing.assert_allclose(meas.time_s, exp.time_s)
        rms = np.sqrt(np.mean((meas.values - exp.values) ** 2))
        assert rms < 1e-6


def test_expected_equals_chain_on_12bit_capture(office, office_model, office_chain):
    """The 1 % RMS target with the 12-bit ADC's rounding, over the paper's 0-10 m window.

    Rounding to 12 bits is noise the model does not know; after attenuation
    compensation (x200 at 15 m) it reaches about 1.2 % RMS over the whole 17 m
    capture at the worst of these positions, and stays below 0.4 % over the
    window the paper matches on (Fig. 2). The exact test above has no rounding.
    """
    rng = np.random.default_rng(5)
    size = np.array(office.room.size_m)
    errs = []
    for _ in range(30):
        x = rng.uniform([0.1, 0.1, 0.8], [size[0] - 0.1, size[1] - 0.1, 1.8])
        y = synthesise_capture(office, x, snr_db=None, model=office_model, template=office_chain.template)
        assert y.dtype == np.int16
        meas = signature(y, t0_s=0.0, chain=office_chain)
        exp = expected_signature(office, x, chain=office_chain, n_samples=y.size, model=office_model)
        w = meas.distance_m <= 10.0
        a = meas.values[w] / np.sqrt(np.mean(meas.values[w] ** 2))
        b = exp.values[w] / np.sqrt(np.mean(exp.values[w] ** 2))
        errs.append(np.sqrt(np.mean((a - b) ** 2)))
    assert max(errs) < 0.01, max(errs)


def test_single_ray_peaks_at_its_arrival_time(office, office_chain):
    for d in (1.0, 2.8137, 6.5):
        tau = d / office_chain.speed_m_s
        y = clean_capture([tau], [1.0], template=office_chain.template,
                          adc_rate_hz=office.signal.adc_rate_hz, n_samples=12500)
        sig = signature(y, t0_s=0.0, chain=office_chain)
        k = int(np.argmax(sig.envelope))
        # parabolic interpolation of the envelope peak
        a, b, c = sig.envelope[k - 1: k + 2]
        frac = 0.5 * (a - c) / (a - 2 * b + c)
        t_peak = sig.time_s[k] + frac * (sig.time_s[1] - sig.time_s[0])
        assert t_peak * office_chain.speed_m_s == pytest.approx(d, abs=2e-3)


def test_overlapping_rays_add_coherently(office, office_chain):
    """Two rays half a carrier period apart cancel; in phase they double (not envelopes summed)."""
    tau = 0.01
    half = 0.5 / office.signal.carrier_hz
    kw = dict(chain=office_chain, n_samples=12500)
    anti = np.abs(expected_baseband([tau, tau + half], [1.0, 1.0], **kw))
    single = np.abs(expected_baseband([tau], [1.0], **kw))
    double = np.abs(expected_baseband([tau, tau + 2 * half], [1.0, 1.0], **kw))
    assert anti.max() < 0.25 * single.max()
    assert double.max() == pytest.approx(2 * single.max(), rel=0.02)


def test_signature_is_gain_invariant(office, office_model, office_chain):
    x = np.array([2.6, 1.7, 1.27])
    arr = arrivals(office, x, model=office_model)
    y = clean_capture(arr.delay_s, arr.amplitude, template=office_chain.template,
                      adc_rate_hz=250000, n_samples=12500)
    a = signature(y, t0_s=0.0, chain=office_chain)
    b = signature(37.5 * y, t0_s=0.0, chain=office_chain)
    np.testing.assert_allclose(a.values, b.values, rtol=1e-9, atol=1e-12)
    assert b.scale == pytest.approx(37.5 * a.scale)
    assert np.sqrt(np.mean(a.values**2)) == pytest.approx(1.0)


def test_signature_batches_over_leading_axes(office, office_chain):
    rng = np.random.default_rng(0)
    y = rng.normal(size=(3, 5000))
    batch = signature(y, t0_s=0.0, chain=office_chain)
    one = signature(y[1], t0_s=0.0, chain=office_chain)
    np.testing.assert_allclose(batch.values[1], one.values)


def test_signature_rate_and_length(office, office_chain):
    n = 12500
    assert office_chain.decimation == 5
    k = office_chain.n_signature(n)
    assert k == (n - office_chain.template.size) // 5 + 1
    sig = signature(np.zeros(n), t0_s=0.001, chain=office_chain)
    assert sig.values.shape == (k,)
    assert sig.time_s[0] == 0.001 and np.allclose(np.diff(sig.time_s), 1 / 50000)
    assert np.all(sig.values == 0)  # an all-zero capture has a zero signature, no NaN


def test_compensation_undoes_spreading_and_absorption(office_chain):
    d = np.array([1.0, 3.0, 9.0])
    alpha = office_chain.alpha_db_per_m
    loss = 10 ** (-alpha * d / 20) / d
    np.testing.assert_allclose(compensation(d / office_chain.speed_m_s, chain=office_chain) * loss, 1.0)


def test_too_short_capture_is_a_parameter_error(office_chain):
    with pytest.raises(ParameterError, match="shorter than the template"):
        signature(np.zeros(10), t0_s=0.0, chain=office_chain)


def test_chain_band_validation(office):
    with pytest.raises(ParameterError):
        build_chain(office, band_hz=30000.0)


def test_noise_level_follows_snr(office, office_model, office_chain):
    x = np.array([2.0, 3.0, 1.2])
    arr = arrivals(office, x, model=office_model)
    clean = clean_capture(arr.delay_s, arr.amplitude, template=office_chain.template,
                          adc_rate_hz=250000, n_samples=12500)
    rng = np.random.default_rng(3)
    y = add_noise_and_quantise(clean, snr_db=20.0, rng=rng).astype(float)
    ref = add_noise_and_quantise(clean, snr_db=None, rng=rng).astype(float)
    sigma = np.std(y - ref)
    assert 20 * np.log10(np.max(np.abs(ref)) / sigma) == pytest.approx(20.0, abs=0.3)


@pytest.mark.parametrize("t0_s", [0.0, 0.00731])
def test_fast_synthesiser_matches_exact(office, office_model, office_chain, t0_s):
    """The time-domain synthesiser against the exact frequency-domain one."""
    from workbench.physics.synth import OVERSAMPLE, fast_clean_capture, oversampled_template

    table = oversampled_template(office_chain.template)
    for x in random_positions(office, 8, seed=3):
        arr = arrivals(office, x, model=office_model)
        kw = dict(adc_rate_hz=250000, n_samples=12500, t0_s=t0_s)
        exact = clean_capture(arr.delay_s, arr.amplitude, template=office_chain.template, **kw)
        fast = fast_clean_capture(arr.delay_s, arr.amplitude, table=table, factor=OVERSAMPLE, **kw)
        assert np.max(np.abs(fast - exact)) < 1e-4 * np.max(np.abs(exact))
