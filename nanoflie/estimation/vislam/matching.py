"""Descriptor matching: Hamming distance, Lowe ratio, mutual check, IMU-predictive gating.

Gating (thesis sec. 6.6, docs/facts.md "VI-SLAM": it cuts matching by over 90 %): a query has a
predicted bearing (from the rotation prior and, for landmarks, the predicted position); only
candidates within ``window_deg`` of it are ever compared. The pairs inside the windows are
found with a k-d tree on the unit bearings, and Hamming distances are computed for those pairs
only. Everything is vectorised; no Python loop runs per feature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from nanoflie.estimation.vislam.options import MatchOptions

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)




@dataclass(frozen=True)
class Matches:
    """Index pairs (query i, train j) with their Hamming distances, and the work done."""

    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray
    compared: int  # descriptor pairs compared
    possible: int  # pairs an ungated brute force would compare

    def __len__(self) -> int:
        return len(self.i)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distances of (P, 32) uint8 descriptor pairs."""
    return _POPCOUNT[np.bitwise_xor(a, b)].sum(axis=1, dtype=np.int32)


def hamming_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) Hamming distances of every query against every train descriptor."""
    ab = np.unpackbits(a, axis=1).astype(np.float32)
    bb = np.unpackbits(b, axis=1).astype(np.float32)
    d = ab.sum(1)[:, None] + bb.sum(1)[None, :] - 2.0 * ab @ bb.T
    return np.rint(d).astype(np.int32)


def _best_two(key: np.ndarray, other: np.ndarray, dist: np.ndarray, n: int):
    """Per key value: (best other, best distance, second distance); -1 / large where none."""
    best_o = np.full(n, -1, np.int64)
    best_d = np.full(n, 1 << 20, np.int64)
    second = np.full(n, 1 << 20, np.int64)
    if len(key) == 0:
        return best_o, best_d, second
    order = np.lexsort((dist, key))
    k, o, d = key[order], other[order], dist[order]
    first = np.ones(len(k), bool)
    first[1:] = k[1:] != k[:-1]
    best_o[k[first]] = o[first]
    best_d[k[first]] = d[first]
    firsts = np.flatnonzero(first)
    nxt = np.minimum(firsts + 1, len(k) - 1)
    has2 = (firsts + 1 < len(k)) & (k[nxt] == k[firsts])
    second[k[firsts[has2]]] = d[nxt[has2]]
    return best_o, best_d, second


def _select(qi: np.ndarray, tj: np.ndarray, dist: np.ndarray, nq: int, nt: int,
            opts: MatchOptions, possible: int) -> Matches:
    bo, bd, sd = _best_two(qi, tj, dist, nq)
    ok = (bo >= 0) & (bd <= opts.max_distance)
    if opts.ratio < 1.0:
        ok &= bd < opts.ratio * sd
    if opts.mutual:
        bq, _, _ = _best_two(tj, qi, dist, nt)
        idx = np.flatnonzero(ok)
        ok[idx] = bq[bo[idx]] == idx
    i = np.flatnonzero(ok)
    return Matches(i, bo[i], bd[i].astype(np.int32), int(len(dist)), possible)


def match_brute(desc_q: np.ndarray, desc_t: np.ndarray, opts: MatchOptions) -> Matches:
    """Ungated brute force over all pairs."""
    nq, nt = len(desc_q), len(desc_t)
    if nq == 0 or nt == 0:
        return _select(np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), nq, nt, opts, 0)
    d = hamming_matrix(desc_q, desc_t)
    qi, tj = np.divmod(np.arange(nq * nt), nt)
    return _select(qi, tj, d.ravel(), nq, nt, opts, nq * nt)


def gated_pairs(f_pred: np.ndarray, f_t: np.ndarray, window_rad: np.ndarray | float):
    """Pairs (i, j) with angle(f_pred[i], f_t[j]) < window (per query or scalar).

    A k-d tree over the unit vectors finds the pairs within the chord of the largest window;
    per-query windows are then applied exactly.
    """
    if len(f_pred) == 0 or len(f_t) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    windows = np.broadcast_to(np.asarray(window_rad, float), (len(f_pred),))
    w_max = float(np.max(windows))
    chord = 2.0 * math.sin(min(w_max, math.pi) / 2.0)
    pairs = cKDTree(f_pred).sparse_distance_matrix(cKDTree(f_t), chord, output_type="ndarray")
    qi, tj = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    if np.any(windows < w_max):
        keep = np.sum(f_pred[qi] * f_t[tj], axis=1) > np.cos(windows[qi])
        qi, tj = qi[keep], tj[keep]
    return qi, tj


def match_gated(desc_q: np.ndarray, f_pred: np.ndarray, desc_t: np.ndarray, f_t: np.ndarray,
                window_rad: np.ndarray | float, opts: MatchOptions,
                pair_mask=None) -> Matches:
    """Match queries to train features only within the angular window of each prediction.

    ``pair_mask(qi, tj) -> bool array`` may veto pairs before any descriptor is compared
    (an epipolar band, for example).
    """
    nq, nt = len(desc_q), len(desc_t)
    qi, tj = gated_pairs(f_pred, f_t, window_rad)
    if pair_mask is not None and len(qi):
        keep = pair_mask(qi, tj)
        qi, tj = qi[keep], tj[keep]
    dist = hamming(desc_q[qi], desc_t[tj]) if len(qi) else np.zeros(0, np.int32)
    return _select(qi, tj, dist, nq, nt, opts, nq * nt)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise angles (rad) between unit vectors."""
    return np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0))
