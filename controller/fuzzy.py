"""Fuzzy basis of the L1 fuzzy adaptive controller (docs/model.md section 2).

27 zero-order Takagi-Sugeno rules on p = [u, mean chamber pressure (bar), d], three
Gaussian memberships per input, product inference, normalised basis functions phi_j.

This is the test oracle for the C FMU, so the floating-point operations are done in a
fixed order that C reproduces with plain loops:
    z        = (x - c) / w
    e_i      = -0.5 * (z * z)                 per input and membership
    exponent = (e_u[i_u] + e_p[i_p]) + e_d[i_d]   for rule j = 9*i_u + 3*i_p + i_d
    m        = max over j of exponent
    w_j      = exp(exponent_j - m)            (C library exp)
    total    = ((w_0 + w_1) + w_2) + ... + w_26  (sequential, rule order)
    phi_j    = w_j / total
Normalising with the largest exponent (log space) keeps total >= 1, so inputs far from
every centre never give 0/0. Only |x - c|/w above ~1e154 (z*z overflows to inf for all
three memberships of an input) still gives NaN.
"""

from __future__ import annotations

import math

import numpy as np

N_RULES = 27

# libm's exp (what the C FMU calls), not np.exp: numpy's SIMD exp differs by up to 1 ulp.
_libm_exp = np.frompyfunc(math.exp, 1, 1)


def _log_memberships(x: np.ndarray, centres, width: float) -> list[np.ndarray]:
    """log mu for each of the three memberships of one input, in centre order."""
    out = []
    for c in centres:
        z = (x - c) / width
        out.append(-0.5 * (z * z))
    return out


def fuzzy_basis(p_u, p_bar, d,
                centres_u=(-2.0, 0.0, 2.0), w_u=0.5,
                centres_p=(2.0, 4.0, 6.0), w_p=0.5,
                centres_d=(-0.04, 0.0, 0.04), w_d=0.01) -> np.ndarray:
    """Normalised fuzzy basis phi(p), shape broadcast(p_u, p_bar, d).shape + (27,).

    p_u: control input u_k (V); p_bar: (pP + pN)/2 in bar; d: the signal d (m/s^3).
    Rule index j = 9*i_u + 3*i_p + i_d, i_* = index of the centre in the given order.
    """
    if np.ndim(p_u) == np.ndim(p_bar) == np.ndim(d) == 0:     # one sample: the closed loop's case
        return _one_sample_basis(float(p_u), float(p_bar), float(d), (centres_u, w_u), (centres_p, w_p),
                                 (centres_d, w_d))
    p_u, p_bar, d = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p_u, p_bar, d)))
    lu = _log_memberships(p_u, centres_u, w_u)
    lp = _log_memberships(p_bar, centres_p, w_p)
    ld = _log_memberships(d, centres_d, w_d)
    if not (len(lu) == len(lp) == len(ld) == 3):
        raise ValueError("exactly three centres per input are required (27 rules)")

    # Summed in the order u, p, d, rules in index order j = 9*i_u + 3*i_p + i_d.
    expo = np.stack([(lu[iu] + lp[ip]) + ld[idd]
                     for iu in range(3) for ip in range(3) for idd in range(3)], axis=-1)
    w = _libm_exp(expo - expo.max(axis=-1, keepdims=True)).astype(float)

    # Sequential sum in rule order (np.sum would use pairwise/unrolled summation,
    # which the C loop does not reproduce bit for bit).
    total = w[..., 0].copy()
    for j in range(1, N_RULES):
        total = total + w[..., j]
    return w / total[..., np.newaxis]


def _one_sample_basis(x_u: float, x_p: float, x_d: float, *inputs) -> np.ndarray:
    """fuzzy_basis of one sample in Python floats: the same operations in the same order (so the
    same bits) without numpy's per-call cost, which a closed loop pays at every sample."""
    logs = []
    for x, (centres, width) in zip((x_u, x_p, x_d), inputs):
        if len(centres) != 3:
            raise ValueError("exactly three centres per input are required (27 rules)")
        logs.append([-0.5 * (z * z) for z in ((x - c) / width for c in centres)])
    lu, lp, ld = logs
    expo = [(lu[iu] + lp[ip]) + ld[idd] for iu in range(3) for ip in range(3) for idd in range(3)]
    top = math.nan if any(math.isnan(e) for e in expo) else max(expo)   # numpy's max propagates NaN
    w = [math.exp(e - top) for e in expo]
    total = w[0]
    for wj in w[1:]:
        total = total + wj
    return np.array([wj / total for wj in w])
