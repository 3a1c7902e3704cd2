"""Isolation forest (Liu, Ting & Zhou 2008) in pure JAX.

Each tree is a complete binary tree of fixed depth `d = ceil(log2 psi)` stored as
arrays, so fitting and scoring have static shapes and run under `jit`, `vmap`
and `lax.scan`. Node `i` has children `2i+1` (x[f] <= threshold) and `2i+2`.
A node that stops splitting (one point, all points equal on every feature, or
depth `d`) is a leaf; its stored path length is `depth + c(size)`, exactly as
scikit-learn's `IsolationForest` counts it.

    params = iforest.fit(key, x)          # x: [N, F]
    scores = iforest.score(params, x_new) # [M] in (0, 1], higher = more anomalous

The score is s(x) = 2^(-E[h(x)] / c(psi)) (Liu et al. 2008, Eq. 2).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

from agpo_jax.detectors._checks import prepare
from agpo_jax.detectors._sampling import draw_subsample

EULER_GAMMA = 0.5772156649015329


class IForestParams(NamedTuple):
    """A fitted forest. T trees, 2^(d+1)-1 nodes each.

    feature:     [T, nodes] int32, feature tested at each node.
    threshold:   [T, nodes] float32, go left when x[feature] <= threshold.
    is_leaf:     [T, nodes] bool, traversal stops here.
    path_length: [T, nodes] float32, depth + c(size) for leaves.
    c_psi:       [] float32, c(psi) with psi the effective subsample size.
    """

    feature: jax.Array
    threshold: jax.Array
    is_leaf: jax.Array
    path_length: jax.Array
    c_psi: jax.Array


def average_path_length(n):
    """c(n) = 2 H(n-1) - 2 (n-1) / n, with c(0) = c(1) = 0 and c(2) = 1.

    The mean path length of an unsuccessful search in a binary search tree of n
    points (Liu et al. 2008, Eq. 1). H is the exact harmonic number, computed as
    digamma(n) + Euler's gamma.
    """
    n = jnp.asarray(n, jnp.float32)
    safe = jnp.maximum(n, 2.0)
    harmonic = jax.scipy.special.digamma(safe) + EULER_GAMMA  # H(n-1)
    c = 2.0 * harmonic - 2.0 * (safe - 1.0) / safe
    return jnp.where(n <= 1.0, 0.0, jnp.where(n <= 2.0, 1.0, c))


def tree_depth(sample_size: int) -> int:
    """Static depth limit ceil(log2 psi), as scikit-learn uses."""
    return max(1, math.ceil(math.log2(max(sample_size, 2))))


def _fit_tree(key, x, valid, depth: int, depth_limit):
    """Grows one tree on subsample rows `x` [psi, F] (rows with valid=False ignored).

    One `fori_loop` step per level. Every step computes the statistics of all
    nodes at once (only nodes of the current level hold active points), which
    keeps the body uniform and the compile small.
    """
    psi, n_features = x.shape
    n_nodes = 2 ** (depth + 1) - 1
    node_level = jnp.floor(jnp.log2(jnp.arange(n_nodes) + 1.0) + 1e-6).astype(jnp.int32)
    rows = jnp.arange(psi)

    def grow_level(level, carry):
        tree, node, active, key = carry
        feature, threshold, is_leaf, path_length = tree
        key, key_feature, key_threshold = jax.random.split(key, 3)
        segment = jnp.where(active, node, n_nodes)  # inactive points -> dropped segment
        counts = jax.ops.segment_sum(active.astype(jnp.float32), segment, n_nodes + 1)[:n_nodes]
        lo = jax.ops.segment_min(jnp.where(active[:, None], x, jnp.inf), segment, n_nodes + 1)[:n_nodes]
        hi = jax.ops.segment_max(jnp.where(active[:, None], x, -jnp.inf), segment, n_nodes + 1)[:n_nodes]
        splittable = hi > lo  # [nodes, F]; constant features are never drawn
        leaf_here = ((counts <= 1) | ~splittable.any(-1) | (level >= depth_limit)
                     | (level == depth))
        logits = jnp.where(splittable | ~splittable.any(-1, keepdims=True), 0.0, -jnp.inf)
        chosen = jax.random.categorical(key_feature, logits, axis=-1).astype(jnp.int32)
        lo_f = jnp.take_along_axis(lo, chosen[:, None], 1)[:, 0]
        hi_f = jnp.take_along_axis(hi, chosen[:, None], 1)[:, 0]
        lo_f = jnp.where(jnp.isfinite(lo_f), lo_f, 0.0)
        hi_f = jnp.where(jnp.isfinite(hi_f), hi_f, 0.0)
        thr = jax.random.uniform(key_threshold, (n_nodes,), minval=lo_f, maxval=hi_f)
        thr = jnp.where(thr >= hi_f, lo_f, thr)  # keep both children non-empty
        here = node_level == level
        # A node that no point reaches has count 0; as a leaf it is inert.
        tree = (jnp.where(here, chosen, feature),
                jnp.where(here, thr, threshold),
                jnp.where(here, leaf_here | (counts == 0), is_leaf),
                jnp.where(here, level + average_path_length(counts), path_length))
        go_right = x[rows, chosen[node]] > thr[node]
        active = active & ~leaf_here[node]
        node = jnp.where(active, 2 * node + 1 + go_right.astype(jnp.int32), node)
        return tree, node, active, key

    tree = (jnp.zeros(n_nodes, jnp.int32), jnp.zeros(n_nodes, jnp.float32),
            jnp.zeros(n_nodes, bool), jnp.zeros(n_nodes, jnp.float32))
    init = (tree, jnp.zeros(psi, jnp.int32), valid, key)
    tree, _, _, _ = jax.lax.fori_loop(0, depth + 1, grow_level, init)
    return tree


def fit(key: jax.Array, x: jax.Array, *, n_trees: int = 100, sample_size: int = 256,
        mask: Optional[jax.Array] = None) -> IForestParams:
    """Fits an isolation forest on the rows of `x`.

    Args:
        key: PRNG key.
        x: [N, F] data.
        n_trees: number of trees (static).
        sample_size: psi, rows drawn without replacement for each tree (static).
            With fewer than psi (valid) rows, psi becomes their count.
        mask: optional [N] bool; only rows marked True are sampled. Lets a
            partly filled ring buffer be fitted without recompiling.

    Returns:
        IForestParams, a pytree of arrays.
    """
    if isinstance(sample_size, bool) or not isinstance(sample_size, int) or sample_size < 2:
        raise ValueError(f"sample_size must be an int >= 2; got {sample_size!r}.")
    if not isinstance(n_trees, int) or n_trees < 1:
        raise ValueError(f"n_trees must be a positive int; got {n_trees!r}.")
    x, valid = prepare(x, mask)
    return _fit(key, x, valid, n_trees=n_trees, sample_size=sample_size)


@functools.partial(jax.jit, static_argnames=("n_trees", "sample_size"))
def _fit(key, x, valid, *, n_trees: int, sample_size: int) -> IForestParams:
    psi = min(sample_size, x.shape[0])
    depth = tree_depth(psi)
    psi_eff = jnp.minimum(valid.sum(), psi).astype(jnp.float32)
    # The depth limit follows the effective psi, as a fit on the valid rows alone would.
    depth_limit = jnp.ceil(jnp.log2(jnp.maximum(psi_eff, 2.0)))

    def one_tree(tree_key):
        key_sample, key_grow = jax.random.split(tree_key)
        idx, drawn_valid = draw_subsample(key_sample, valid, psi)
        return _fit_tree(key_grow, x[idx], drawn_valid, depth, depth_limit)

    feature, threshold, is_leaf, path_length = jax.vmap(one_tree)(jax.random.split(key, n_trees))
    return IForestParams(feature, threshold, is_leaf, path_length, average_path_length(psi_eff))


def _tree_path_length(tree, x):
    """Path length h(x) [N] for one tree (arrays [nodes])."""
    feature, threshold, is_leaf, path_length = tree
    depth = int(math.log2(feature.shape[0] + 1)) - 1
    rows = jnp.arange(x.shape[0])

    def descend(_, node):
        go_right = x[rows, feature[node]] > threshold[node]
        return jnp.where(is_leaf[node], node, 2 * node + 1 + go_right.astype(jnp.int32))

    node = jax.lax.fori_loop(0, depth, descend, jnp.zeros(x.shape[0], jnp.int32))
    return path_length[node]


@functools.partial(jax.jit, static_argnames=("tree_batch",))
def mean_path_length(params: IForestParams, x: jax.Array, *, tree_batch: int = 25) -> jax.Array:
    """E[h(x)] over the trees, [N]; `tree_batch` trees are traversed at once, in a loop
    over the forest."""
    x = jnp.asarray(x, jnp.float32)
    trees = (params.feature, params.threshold, params.is_leaf, params.path_length)
    n_trees = params.feature.shape[0]
    per_tree = jax.lax.map(lambda t: _tree_path_length(t, x), trees,
                           batch_size=min(tree_batch, n_trees))
    return per_tree.mean(0)


def score(params: IForestParams, x: jax.Array) -> jax.Array:
    """Anomaly score s(x) = 2^(-E[h(x)] / c(psi)) in (0, 1], [N]; higher is more anomalous.

    Any leading batch shape is allowed: x [..., F] -> [...].
    """
    x = jnp.asarray(x, jnp.float32)
    flat = x.reshape(-1, x.shape[-1])
    c_psi = jnp.maximum(params.c_psi, 1.0)  # psi = 1: every point scores 1
    s = jnp.exp2(-mean_path_length(params, flat) / c_psi)
    return s.reshape(x.shape[:-1])
