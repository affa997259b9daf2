"""The metrics of docs/model.md section 4, over the samples t_k in a window (default [5, 15] s)."""
from __future__ import annotations

import numpy as np

WINDOW = (5.0, 15.0)
#: metric keys, in the order tables print them
KEYS = ("mean_abs_e", "min_e", "max_e", "std_e", "max_abs_u", "du_rms", "p_min", "p_max")


def window_mask(t, window=WINDOW) -> np.ndarray:
    """Samples with lo <= t <= hi, both ends inclusive (to a 1e-9 relative tolerance, so that
    the sample 5000*1e-3 counts as t = 5)."""
    t = np.asarray(t, dtype=float)
    lo, hi = window
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    return (t >= lo - tol) & (t <= hi + tol)


def compute_metrics(t, e, u, p_P, p_N, window=WINDOW) -> dict[str, float]:
    """mean |e|, min e, max e, std e (population, ddof = 0), max |u|, du_rms (root mean square
    of u_{k+1} - u_k over consecutive samples of the window), p_min and p_max (both chambers)."""
    m = window_mask(t, window)
    if not m.any():
        raise ValueError(f"no samples in the window [{window[0]}, {window[1]}] s")
    e, u = np.asarray(e, dtype=float)[m], np.asarray(u, dtype=float)[m]
    p = np.concatenate([np.asarray(p_P, dtype=float)[m], np.asarray(p_N, dtype=float)[m]])
    du = np.diff(u)
    return {
        "mean_abs_e": float(np.mean(np.abs(e))),
        "min_e": float(np.min(e)),
        "max_e": float(np.max(e)),
        "std_e": float(np.std(e, ddof=0)),
        "max_abs_u": float(np.max(np.abs(u))),
        "du_rms": float(np.sqrt(np.mean(du * du))) if du.size else 0.0,
        "p_min": float(np.min(p)),
        "p_max": float(np.max(p)),
    }


def loop_metrics(signals, window=WINDOW) -> dict:
    """compute_metrics of a run's signals (t, y_ref, y, u, p_P, p_N; e = y_ref - y, y the true
    position) over `window`, plus finite: every e in the window is finite."""
    e = np.asarray(signals["y_ref"], dtype=float) - np.asarray(signals["y"], dtype=float)
    out = compute_metrics(signals["t"], e, signals["u"], signals["p_P"], signals["p_N"], window)
    out["finite"] = bool(np.all(np.isfinite(e[window_mask(signals["t"], window)])))
    return out


#: a run is unhealthy when u sits at its limit on more than this share of the samples ...
SATURATION_LIMIT = 0.01
#: ... or chatters: du_rms above this (V), 10-100 times a smooth u's at 1 ms (the presets that
#: track: 0.002-0.03 V; the paper-literal law: 1.2-1.6 V). The share of steps that reverse u's
#: direction is measured beside it but decides nothing: variant 5's probe alone reverses a
#: quarter of them, at du_rms 0.008 V.
CHATTER_DU_RMS = 0.1
#: health(): keys, in the order tables print them
HEALTH_KEYS = ("saturation_fraction", "du_rms", "du_alternation", "diverged", "healthy")


def health(t, e, u, u_max: float, window=WINDOW, e_limit: float | None = None) -> dict:
    """Whether a run went well, over the samples of `window`:
    saturation_fraction: the share of samples with |u| >= u_max (to 1e-9 relative);
    du_rms (V): root mean square of u_{k+1} - u_k; du_alternation: the share of consecutive
    pairs of nonzero du of opposite signs (chattering reverses u at every step);
    diverged: a non-finite e or u anywhere, or max |e| >= e_limit (m; the reference's
    amplitude: an error as large as the motion);
    healthy: not diverged, saturation_fraction <= SATURATION_LIMIT and not chattering
    (du_rms > CHATTER_DU_RMS).
    health_note() says in one line what is wrong."""
    e_all, u_all = np.asarray(e, dtype=float), np.asarray(u, dtype=float)
    m = window_mask(t, window)
    if not m.any():
        raise ValueError(f"no samples in the window [{window[0]}, {window[1]}] s")
    finite = bool(np.all(np.isfinite(e_all)) and np.all(np.isfinite(u_all)))
    e, u = e_all[m], u_all[m]
    with np.errstate(invalid="ignore"):
        saturated = float(np.mean(np.abs(u) >= u_max * (1 - 1e-9)))
        du = np.diff(u)
        du_rms = float(np.sqrt(np.mean(du * du))) if du.size else 0.0
        steps = du[du != 0]
        alternation = float(np.mean(steps[1:] * steps[:-1] < 0)) if steps.size > 1 else 0.0
        diverged = not finite or (e_limit is not None and float(np.max(np.abs(e))) >= e_limit)
    chattering = du_rms > CHATTER_DU_RMS
    return {"saturation_fraction": saturated, "du_rms": du_rms, "du_alternation": alternation,
            "diverged": bool(diverged),
            "healthy": bool(not diverged and saturated <= SATURATION_LIMIT and not chattering)}


def health_issue(h: dict) -> str | None:
    """What is wrong with a run in words of one column: "diverged", "saturated", "chattering",
    joined by "; ", or None when healthy."""
    issues = [name for name, bad in (("diverged", h["diverged"]),
                                     ("saturated", h["saturation_fraction"] > SATURATION_LIMIT),
                                     ("chattering", h["du_rms"] > CHATTER_DU_RMS)) if bad]
    return "; ".join(issues) or None


#: a result table's health columns (sweep.csv): health()'s keys but du_rms (a metric column
#: already), and health_issue()
HEALTH_COLUMNS = ("healthy", "health_issue", "saturation_fraction", "du_alternation", "diverged")


def health_columns(h: dict) -> dict:
    """health() as the row of a result table (HEALTH_COLUMNS)."""
    return {**{k: h[k] for k in HEALTH_COLUMNS if k in h}, "health_issue": health_issue(h)}


def health_note(h: dict) -> str:
    """What is wrong with a run, in one line ("" when healthy)."""
    if h["healthy"]:
        return ""
    parts = []
    if h["diverged"]:
        parts.append("diverged (non-finite values, or |e| as large as the reference's amplitude)")
    if h["saturation_fraction"] > SATURATION_LIMIT:
        parts.append(f"u at its limit {100 * h['saturation_fraction']:.0f}% of the time")
    if h["du_rms"] > CHATTER_DU_RMS:
        parts.append(f"chattering (du_rms {h['du_rms']:.3g} V, {100 * h['du_alternation']:.0f}% of the steps of u "
                     f"reverse the previous one)")
    return "; ".join(parts)
