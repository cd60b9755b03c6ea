# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The identification's evidence figure and its fits on the decimated record, from first principles.

The records are simulated with scipy's ``lsim`` (linear interpolation of the
input between samples: the first-order hold), one transfer function per
mode, plus seeded white noise of a known standard deviation, so the energy a
mode explains and the noise's variance are known without the identification.
"""
import math

import numpy as np
import pytest
from scipy import signal

from zshaper_ros.core import identify as ident


def mode_response(u, t, f_hz, zeta, gain=1.0, kind='w2'):
    """Return the response of ``gain w^2/den`` (or ``gain w s/den``) to ``u`` (lsim, FOH)."""
    w = 2 * math.pi * f_hz
    num = [gain * w * w] if kind == 'w2' else [gain * w, 0.0]
    _, y, _ = signal.lsim((num, [1.0, 2 * zeta * w, w * w]), u, t)
    return y


def chirp_record(rate, duration, f_min, f_max, amplitude=0.01):
    u = np.concatenate((np.zeros(int(0.5 * rate)),
                        ident.chirp(duration, rate, f_min, f_max, amplitude),
                        np.zeros(int(1.0 * rate))))
    return np.arange(len(u)) / rate, u


def explained(m, others):
    """Return the energy of ``m`` off the span of ``others`` (what it alone explains)."""
    A = np.column_stack(others)
    c, *_ = np.linalg.lstsq(A, m, rcond=None)
    r = m - A @ c
    return float(r @ r)


# the evidence a mode alone gets: its explained energy over 4 noise variances
TARGET = 300.0


@pytest.mark.parametrize('rate,f_max,strong,weak', [
    (500.0, 30.0, (8.0, 0.04), (20.0, 0.05)),          # decimated by 4
    pytest.param(2000.0, 150.0, (37.0, 0.03), (112.0, 0.05),      # decimated by 3
                 marks=pytest.mark.slow),
])
def test_evidence_is_the_energy_a_mode_explains_over_the_noise(rate, f_max, strong, weak):
    """
    Check the evidence figure against its definition.

    A weak mode whose gain is set so that, alone, it explains TARGET times
    four noise variances (off the span of the other columns: offset,
    excitation, the strong mode's two): its evidence must come out TARGET,
    both on the full-rate fit reported and on the decimated candidates the
    count is chosen on.  A wrong noise level (a factor of 2, the variance
    of a band that is not the mode's) moves it by that factor.
    """
    sigma = 1e-4
    f_min = 1.0 if rate < 1000 else 10.0
    t, u = chirp_record(rate, 10.0, f_min, f_max)
    base = [np.ones_like(u), u, mode_response(u, t, *strong),
            mode_response(u, t, *strong, kind='ws')]
    unit = mode_response(u, t, *weak, gain=1.0)
    gain = math.sqrt(TARGET * 4 * sigma ** 2 / explained(unit, base))
    y = base[2] + gain * unit + sigma * np.random.default_rng(3).standard_normal(len(u))
    found = ident.identify(t, u, t, y, rate_hz=rate, f_min=f_min, f_max=f_max)
    assert len(found.modes) == 2, found.modes
    got = found.modes[1]
    assert abs(got.frequency_hz / weak[0] - 1) < 0.005
    assert got.evidence == pytest.approx(TARGET, rel=0.3)
    assert not got.weak and found.modes[0].evidence > 100 * TARGET
    # the count was chosen on the decimated record: the same evidence there
    chosen = [c for c in found.candidates if c['modes'] == 2 and c['accepted']]
    assert chosen
    for c in chosen:
        i = int(np.argmin(np.abs(np.array(c['frequency_hz']) - weak[0])))
        assert c['evidence'][i] == pytest.approx(TARGET, rel=0.3)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_white_noise_adds_no_mode(seed):
    """
    Check that noise alone buys no mode, not even a weak one.

    One mode and white noise ten times the usual: a free mode fitted to the
    noise explains about its own parameters' worth of it (evidence of order
    1), far below the threshold.
    """
    rate, sigma = 500.0, 1e-3
    t, u = chirp_record(rate, 20.0, 1.0, 30.0)
    y = mode_response(u, t, 6.0, 0.05) + sigma * np.random.default_rng(seed).standard_normal(
        len(u))
    found = ident.identify(t, u, t, y, rate_hz=rate, f_min=1.0, f_max=30.0)
    assert len(found.modes) == 1, found.modes
    assert abs(found.modes[0].frequency_hz / 6.0 - 1) < 0.005
    # the count looked further, and turned the noise's modes down
    assert any(c['modes'] > 1 and c['rejected'] for c in found.candidates)


@pytest.mark.slow
@pytest.mark.parametrize('cut', [False, True])
def test_decimated_candidates_are_the_full_rate_fit(cut):
    """
    Check that the candidates fitted on the decimated record are where the full-rate fit is.

    Two modes up to 112 Hz at 2 kHz (decimated by 3): the decimated fit of
    the chosen count already has the modes within 0.05 % and leaves only
    the noise (its residual's variance is the in-band noise's), and the
    full-rate refinement agrees; also with the record cut in mid-motion
    (where the low-pass filter reaches past the record's end).
    """
    rate, sigma, f_max = 2000.0, 1e-4, 150.0
    modes = [(37.3, 0.03), (112.4, 0.05)]
    t, u = chirp_record(rate, 10.0, 10.0, f_max)
    y = (mode_response(u, t, *modes[0]) + 0.5 * mode_response(u, t, *modes[1])
         + sigma * np.random.default_rng(5).standard_normal(len(u)))
    if cut:     # while the chirp sweeps 112 Hz
        end = int(np.searchsorted(t, 0.5 + 10.0 * math.log(112.0 / 10.0) / math.log(15.0)))
        t, u, y = t[:end], u[:end], y[:end]
    found = ident.identify(t, u, t + 0.004, y, rate_hz=rate, f_min=10.0, f_max=f_max)
    assert len(found.modes) == 2
    assert found.delay_s == pytest.approx(0.004, abs=2e-4)
    for m, (f, z) in zip(found.modes, modes):
        assert abs(m.frequency_hz / f - 1) < 2e-4 and abs(m.zeta - z) < 0.05 * z
    chosen = [c for c in found.candidates if c['modes'] == 2 and c['accepted']]
    assert chosen
    q = rate / (4.0 * f_max) // 1
    n = len(y) / q
    for c in chosen:
        for f, (f0, _) in zip(sorted(c['frequency_hz']), modes):
            assert abs(f / f0 - 1) < 5e-4
        # white noise low-passed to 0.8 of the decimated band keeps 0.8 / q of its variance
        assert c['rss'] / n == pytest.approx(sigma ** 2 * 0.8 / q, rel=0.25)


def test_the_fits_jacobians_are_the_residuals_derivatives():
    """
    Check the variable-projection Jacobians against finite differences of the residuals.

    At the true parameters of a record with little noise, the Jacobian the
    fits use (Kaufman's, which drops a term proportional to the residual)
    is the residual's derivative, in both domains and on the decimated
    record.
    """
    rate, f_max = 2000.0, 150.0
    modes = [(37.3, 0.03), (112.4, 0.05)]
    t, u = chirp_record(rate, 4.0, 10.0, f_max)
    tau = 0.0032      # (between samples: the linear shift has kinks at whole ones)
    y = mode_response(u, t, *modes[0]) + 0.5 * mode_response(u, t, *modes[1])
    y = np.interp(t - tau, t, y, left=0.0) + 1e-6 * np.random.default_rng(2).standard_normal(
        len(u))
    frf = ident.frf_estimate(u, y, rate)
    prob = ident._Problem(u, y, rate, 10.0, f_max, frf, 0)
    omegas = [2 * math.pi * f for f, _ in modes]
    zetas = [z for _, z in modes]
    # (the FRF estimate's own bias leaves a residual there: the dropped term is larger)
    for p, res, jac, tol in ((prob, 'frf_residual', 'frf_jacobian', 0.25),
                             (prob, 'time_residual', 'time_jacobian', 0.05),
                             (ident._Decimated(prob, 3), 'time_residual', 'time_jacobian', 0.1)):
        x = ident._pack(omegas, zetas, tau)
        J = getattr(p, jac)(omegas, zetas, tau)
        for j in range(len(x)):
            h = 1e-6 * max(abs(x[j]), 1e-2)
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            fd = (getattr(p, res)(*ident._unpack(xp, 2))[1]
                  - getattr(p, res)(*ident._unpack(xm, 2))[1]) / (2 * h)
            err = np.linalg.norm(J[:, j] - fd) / np.linalg.norm(fd)
            assert err <= tol, (res, j)
