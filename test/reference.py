# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Independent references of the streaming core: plain numpy convolution.

Superposed at retunes as doc/design.md states it ("Streaming and bumpless
retuning"; never by calling stream.py).
"""
import numpy as np


def fir(h, u, u0):
    """
    Return y[n] = sum_k h[k] u[n-k], with u[n] = u0 for n < 0.

    The history initialized to the first input; u: (N, C).
    """
    h = np.asarray(h, float)
    u = np.atleast_2d(np.asarray(u, float).T).T
    pad = np.repeat(np.atleast_2d(u0), len(h), axis=0)
    x = np.vstack([pad, u])
    return np.stack([np.convolve(x[:, c], h)[len(h):len(h) + len(u)]
                     for c in range(u.shape[1])], axis=1)


def frozen(u, n):
    """u_a: u up to tick n-1, held at u[n-1] from tick n on."""
    ua = np.array(u, float)
    ua[n:] = ua[n - 1]
    return ua


def superposed(u, u0, taps0, changes):
    """
    Return the output with retunes ``changes`` = [(tick, taps), ...].

    Ticks ascending: y = H_0 * u_a1 + H_1 * (u_a2 - u_a1) + ... + H_J * (u - u_aJ).
    """
    u = np.atleast_2d(np.asarray(u, float).T).T
    u0 = np.atleast_1d(np.asarray(u0, float))
    hs = [taps0] + [h for _, h in changes]
    parts = [frozen(u, n) for n, _ in changes] + [u]
    y = fir(hs[0], parts[0], u0)
    for h, lo, hi in zip(hs[1:], parts[:-1], parts[1:]):
        y += fir(h, hi - lo, np.zeros_like(u0))
    return y
