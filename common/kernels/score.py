"""The target's scores: the KL sums of ``lem_KL`` (:func:`kl_sum_kernel`) and ``TargetValue.scores`` in one
call (:func:`score_kernel`: the immediate utility plus the discounted interpolated value of
``eq_target_bellman``), with the same bits as their numpy form."""

from __future__ import annotations

import numpy as np
from numba import njit

from common.kernels.logarithm import log2
from common.kernels.numpy_exact import mean_kernel, np_interp
from common.kernels.prediction import transition_one, transition_scratch


@njit(cache=True, error_model="numpy")
def _kl_terms(pred, q, terms, k):
    """``terms[k, i]`` = the KL term of cell ``i``: ``p log2(p / q) + (1 - p) log2((1 - p) / (1 - q))``
    with ``0 log 0 = 0`` (:func:`kl_sum_kernel`, :func:`score_kernel`). (An exported kernel that inlines
    :func:`log2` itself, compiled ahead of time before ``second_kernel``, makes numba 0.68's ``pycc``
    fail to type ``second_kernel``: hence this helper.)"""
    for i in range(pred.shape[0]):
        p = pred[i]
        l1 = log2(p / q)
        l0 = log2((1.0 - p) / (1.0 - q))
        a = p * l1 if p > 0.0 else 0.0
        b = (1.0 - p) * l0 if p < 1.0 else 0.0
        terms[k, i] = a + b


@njit(cache=True, error_model="numpy")
def kl_sum_kernel(predicted, q):
    """``sum_a D_KL(Bern(p_a) || Bern(q))`` in bits for every grid of the stack ``predicted``
    (``(K, n)``, C-contiguous), ``0 < q < 1``, with ``0 log 0 = 0``: the terms of :func:`_kl_terms`,
    summed in cell order."""
    n_k, n = predicted.shape
    terms = np.empty((n_k, n))
    out = np.empty(n_k)
    for k in range(n_k):
        _kl_terms(predicted[k], q, terms, k)
        total = 0.0
        for i in range(n):
            total += terms[k, i]
        out[k] = total
    return out


@njit(cache=True, error_model="numpy")
def score_kernel(post, pis, zs, positive, all_positive, cap, grid, next_mean, value, xi):
    """``TargetValue.scores`` in one call, bit for bit: per strategy ``k``,
    ``-kl_sum(T(post, pis[k]), mean) + xi * interp(interp_rows(mean, grid, next_mean)[k], grid, value)``
    with ``mean = numpy.mean(post)`` (:func:`mean_kernel`), the prediction of :func:`transition_kernel`,
    the KL sum of :func:`kl_sum_kernel` (0 unless ``0 < mean < 1``) and the interpolations of
    ``target_learning._interp_rows`` and ``numpy.interp`` (:func:`np_interp`; ``grid`` strictly
    increasing, finite, at least 2 points). The strategies' KL sums, each in cell order, are added in
    one pass over the cells (independent chains of additions side by side)."""
    rows, cols = post.shape
    n = rows * cols
    n_k = pis.shape[0]
    mean = mean_kernel(post)
    kl = np.zeros(n_k)
    if not (mean <= 0.0 or mean >= 1.0):
        post_f, zs_f, pos_f = post.reshape(n), zs.reshape((n_k, n)), positive.reshape((n_k, n))
        qpad, acc, offs, ws = transition_scratch(rows, cols, pis.shape[1])
        pred = np.empty(n)
        terms = np.empty((n_k, n))
        for k in range(n_k):
            transition_one(post_f, rows, cols, pis, zs_f, pos_f, all_positive, cap, k, pred, qpad, acc, offs, ws)
            _kl_terms(pred, mean, terms, k)
        for i in range(n):
            for k in range(n_k):
                kl[k] += terms[k, i]
    n_pts = grid.shape[0]
    out = np.empty(n_k)
    inside = mean > grid[0] and mean < grid[n_pts - 1]  # False for nan
    j = 0
    if inside:
        lo, hi = 0, n_pts  # the last knot at or below the mean (numpy.searchsorted(..., "right") - 1)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if grid[mid] <= mean:
                lo = mid
            else:
                hi = mid
        j = lo
    for k in range(n_k):
        if inside:
            slope = (next_mean[j + 1, k] - next_mean[j, k]) / (grid[j + 1] - grid[j])
            hat = slope * (mean - grid[j]) + next_mean[j, k]
            if np.isnan(hat):
                hat = slope * (mean - grid[j + 1]) + next_mean[j + 1, k]
        else:
            hat = np_interp(mean, grid, next_mean[:, k])
        out[k] = -kl[k] + xi * np_interp(hat, grid, value)
    return out
