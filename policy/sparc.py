"""Spectral arc length (SPARC), the M2 smoothness metric (Balasubramanian et al., JNER 2015).

Algorithm (as in the authors' reference code, siva82kb/SPARC), for a speed profile v sampled
at fs:

1. n_fft = 2^(ceil(log2 len(v)) + padlevel) (zero padding);
2. V(f_k) = |FFT(v, n_fft)|_k, normalised by its maximum;
3. keep f_k <= fc;
4. within that band keep the bins from the first to the last with V >= amp_th (adaptive cut-off);
5. SPARC = -sum_k sqrt((df_k / (f_last - f_first))^2 + dV_k^2).

Published defaults: padlevel 4, fc 10 Hz, amp_th 0.05 (a minimum-jerk profile scores -1.40 with
them; the often-quoted -1.6 needs amp_th ~ 0.01).
"""

from __future__ import annotations

import numpy as np

from policy._arrays import FloatArray
from policy.errors import PolicyError


def sparc(
    speed: FloatArray, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05
) -> float:
    """Spectral arc length of a speed profile.

    Parameters
    ----------
    speed : ndarray, shape (T,)
        Speed samples [m/s] (any unit; SPARC is scale-free).
    fs : float
        Sampling rate [Hz].
    padlevel : int
        Zero-padding level (FFT length 2^(ceil(log2 T) + padlevel)).
    fc : float
        Maximum cut-off frequency [Hz].
    amp_th : float
        Normalised amplitude threshold for the adaptive cut-off [-].

    Returns
    -------
    float
        SPARC (<= 0; closer to 0 is smoother).  NaN for an all-zero profile.
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.size < 2:
        raise PolicyError(f"speed must have shape (T,) with T >= 2, got {v.shape}")
    if not fs > 0 or not fc > 0:
        raise PolicyError(f"fs and fc must be > 0 Hz, got fs={fs}, fc={fc}")
    n_fft = int(2 ** (np.ceil(np.log2(v.size)) + padlevel))
    magnitude = np.abs(np.fft.rfft(v, n_fft))
    peak = magnitude.max()
    if peak == 0.0:
        return float("nan")
    freqs = np.arange(magnitude.size) * fs / n_fft
    band = freqs <= fc
    f_sel, m_sel = freqs[band], magnitude[band] / peak
    above = np.flatnonzero(m_sel >= amp_th)
    f_sel, m_sel = f_sel[above[0] : above[-1] + 1], m_sel[above[0] : above[-1] + 1]
    if f_sel.size < 2:
        return 0.0
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    return float(-np.sum(np.sqrt(df * df + np.diff(m_sel) ** 2)))


def planar_speed(velocity: FloatArray, axes: tuple[int, ...] = (0, 1)) -> FloatArray:
    """Norm of the velocity (T, d) [m/s] over the planar task ``axes``; returns (T,)."""
    v = np.asarray(velocity, dtype=float)
    use = [a for a in axes if a < v.shape[1]]
    return np.asarray(np.linalg.norm(v[:, use], axis=1))


def speed_from_positions(
    t: FloatArray, x: FloatArray, axes: tuple[int, ...] = (0, 1)
) -> FloatArray:
    """Planar speed (T,) [m/s] from positions x (T, d) [m] at times t (T,) [s] (central diff.)."""
    return planar_speed(np.gradient(np.asarray(x, float), np.asarray(t, float), axis=0), axes)
