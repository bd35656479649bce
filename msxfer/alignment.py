"""Dynamic time warping of two sequences of frames, and Gaussian moving statistics along time.

``dtw_match`` gives, for each frame of one sequence, the frame of the other that a monotone
alignment of least total Euclidean cost pairs it with (the mean, where it pairs several). The
recurrence is filled one anti-diagonal at a time, so each step is one vectorised numpy operation
over the whole diagonal rather than one Python step per cell: a 90 x 150 alignment takes about a
millisecond. With ``open_ends`` the second sequence may be entered and left anywhere (subsequence
alignment: a short stretch of content against a longer performance).
"""
from __future__ import annotations

import numpy as np


def dtw_match(a: np.ndarray, b: np.ndarray, open_ends: bool = False) -> tuple[np.ndarray, float]:
    """For each row of ``a (Ta, D)`` the (mean) row index of ``b (Tb, D)`` it is aligned with,
    ``(Ta,)`` float, and the alignment's mean cost per step. Without ``open_ends`` the alignment
    runs first to first and last to last; with it, ``a``'s first and last rows may meet any rows of
    ``b``."""
    return dtw_best(a, [b], open_ends, 1)[0][1:]


def dtw_best(a: np.ndarray, bs: list[np.ndarray], open_ends: bool = False, top: int = 1
             ) -> list[tuple[int, np.ndarray, float]]:
    """``dtw_match`` of ``a`` against each of ``bs`` at once, for the ``top`` of least cost per
    step: ``[(index in bs, match, cost)]``, best first. All alignments are filled together, one
    anti-diagonal at a time, so aligning many costs little more than aligning one; only the chosen
    are traced back."""
    a = np.asarray(a, dtype=np.float64)
    if len(a) == 0 or not bs or any(len(b) == 0 for b in bs):
        raise ValueError("dtw_match needs non-empty sequences")
    ta, lens = len(a), np.array([len(b) for b in bs])
    tb = int(lens.max())
    cost = np.full((len(bs), ta, tb), np.inf)
    for k, b in enumerate(bs):
        b = np.asarray(b, dtype=np.float64)
        sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2.0 * a @ b.T
        cost[k, :, :len(b)] = np.sqrt(np.maximum(sq, 0.0))
    acc = np.full((len(bs), ta + 1, tb + 1), np.inf)
    acc[:, 0, 0] = 0.0
    if open_ends:
        acc[:, 0, :] = 0.0
    flat, width = acc.reshape(len(bs), -1), tb + 1
    for d in range(2, ta + tb + 1):
        i = np.arange(max(1, d - tb), min(ta, d - 1) + 1)
        at = i * width + (d - i)  # flat index of cell (i, d - i)
        best = np.minimum(np.minimum(flat[:, at - width - 1], flat[:, at - width]), flat[:, at - 1])
        flat[:, at] = cost[:, i - 1, d - i - 1] + best
    ends = [int(np.argmin(acc[k, ta, 1:n + 1])) + 1 if open_ends else int(n) for k, n in enumerate(lens)]
    totals = np.array([acc[k, ta, j] for k, j in enumerate(ends)])
    # a path is between max(ta, tb) and ta + tb - 1 steps long: the few best by that guess are traced
    # and ranked by their own cost per step
    guess = totals / (ta + np.array(ends) - 1)
    out = []
    for k in np.argsort(guess, kind="stable")[:top + 3]:
        match, n = _trace(acc[k], ta, ends[k], open_ends)
        out.append((int(k), match, float(totals[k] / n)))
    return sorted(out, key=lambda r: r[2])[:top]


def _trace(acc: np.ndarray, ta: int, j: int, open_ends: bool) -> tuple[np.ndarray, int]:
    """Back from cell ``(ta, j)`` along the least-cost predecessors: the mean column matched to each
    row ``(ta,)``, and the path's length."""
    i = ta
    rows, cols = [], []
    while i > 0 and j > 0:
        rows.append(i - 1)
        cols.append(j - 1)
        if open_ends and i == 1:
            break
        k = int(np.argmin((acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])))
        i, j = (i - 1, j - 1) if k == 0 else (i - 1, j) if k == 1 else (i, j - 1)
    rows, cols = np.array(rows), np.array(cols, dtype=np.float64)
    match = np.bincount(rows, weights=cols, minlength=ta) / np.maximum(np.bincount(rows, minlength=ta), 1)
    return match, len(rows)


def gaussian_kernel(sigma: float) -> np.ndarray:
    """A normalised Gaussian of ``sigma`` frames, cut at three sigmas."""
    r = max(1, int(np.ceil(3.0 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / max(sigma, 1e-6)) ** 2)
    return k / k.sum()


def smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """``x (C, T)`` low-passed along time by a Gaussian of ``sigma`` frames, the edges reflected."""
    t = x.shape[-1]
    if sigma <= 0 or t < 2:
        return x.copy()
    k = gaussian_kernel(sigma)
    r = len(k) // 2
    idx = np.arange(-r, t + r)
    period = 2 * (t - 1)
    idx = np.abs(idx) % period
    idx = np.where(idx >= t, period - idx, idx)
    padded = x[..., idx]
    out = np.zeros_like(x, dtype=np.result_type(x.dtype, np.float32))  # float32 stays float32 (a long take's memory)
    for n, w in enumerate(k):
        out += w * padded[..., n:n + t]
    return out


def smooth_path(match: np.ndarray, sigma: float) -> np.ndarray:
    """An alignment ``match (T,)`` (time warping's staircase: a frame held, then a jump) low-passed
    by a Gaussian of ``sigma`` frames, its ends extended by point reflection so that a steady pace
    stays exactly as it is, and kept monotone."""
    t = len(match)
    if sigma <= 0 or t < 2:
        return np.asarray(match, dtype=np.float64).copy()
    k = gaussian_kernel(sigma)
    r = len(k) // 2
    m = np.asarray(match, dtype=np.float64)
    idx = np.arange(-r, t + r)
    inner = np.clip(np.where(idx < 0, -idx, np.where(idx >= t, 2 * (t - 1) - idx, idx)), 0, t - 1)
    padded = np.where(idx < 0, 2 * m[0] - m[inner], np.where(idx >= t, 2 * m[-1] - m[inner], m[inner]))
    out = np.convolve(padded, k[::-1], mode="valid")
    return np.maximum.accumulate(out)


def moving_stats(z: np.ndarray, sigma: float, eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-weighted moving mean and std ``(C, T)`` of ``z (C, T)`` over ``sigma`` frames, in its
    own float precision."""
    z = np.asarray(z)
    z = z if z.dtype in (np.float32, np.float64) else z.astype(np.float64)
    mean = smooth(z, sigma)
    var = np.maximum(smooth(z * z, sigma) - mean * mean, 0.0)
    return mean, np.sqrt(var + eps)


def sample_at(x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``x (C, T)`` linearly interpolated at fractional frame indices ``at (N,)`` -> ``(C, N)``."""
    at = np.clip(np.asarray(at, dtype=np.float64), 0.0, x.shape[-1] - 1)
    lo = np.floor(at).astype(np.int64)
    hi = np.minimum(lo + 1, x.shape[-1] - 1)
    w = at - lo
    return x[..., lo] * (1.0 - w) + x[..., hi] * w
