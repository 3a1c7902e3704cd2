"""AGPO's bonus (Section 4): B(s, a, s') = A_q(s') * (1 - A_d(s, a)), Eq. (11).

A_d, a state-action detector, is fitted once on the demonstrations' pairs:
b_d(s, a) = 1 - A_d(s, a) is high where the demos are dense (Eq. 8).
A_q, a state detector, is fitted on next-states the policy visited (a uniform
sample of them, a reservoir): the quality weight w_q = A_q(s') is high for novel
states (Eq. 9).
A_q is first fitted on the initial policy's next-states (Algorithm 1, lines 5-6)
and refitted every `refit_every` updates (lines 15-18). The trainer learns from
T = R + beta * B (Eq. 10).

Inputs are standardised with the statistics of the data each detector is fitted
on (stored beside its params): the isolation forest does not care, the
one-class SVM's RBF kernel does.

Calibration (`calibrate_scores`, ours, off by default). Raw isolation-forest scores
crowd into a narrow band (inliers near 0.45, far outliers near 0.75). With calibration
each detector's score is mapped through the empirical CDF of its scores on the data it was
fitted on (up to `CALIBRATION_ROWS` rows): A(x) = the fraction of fit rows scoring below x.
The map is monotone, so rankings and AUC are unchanged; only the spread within [0, 1] is.

Where this departs from the paper, each a config field (ablations and their numbers:
experiments/results/agpo_ablations.md; the README lists the same):
- The detectors' raw scores are the default; `calibrate_scores=true` is ours, and makes
  1 - A_d exactly 0 for most off-demo pairs and saturates A_q. 5 seeds each, both
  detectors: on the maze (2.5M steps) 0 of 10 seeds reach the goal with it, 5 of 10 without;
  on cartpole_swingup_sparse (20M steps) 0.0 +- 0.0 with it, 19.8 +- 25.8 (iforest) and
  13.2 +- 15.9 (ocsvm) without.
- Standardised inputs (ours): needed by the one-class SVM's kernel.
- D_q holds `buffer_size` next-states, a uniform sample (a reservoir) of every state
  visited, `buffer_insert` offered per update; the paper's D_q holds them all.
  `quality_buffer=ring` keeps the latest instead (ours): no difference beyond the seeds'
  spread at Playground's 20-update cartpole preset, and from the shipped defaults it loses
  on the maze (-3.73, s.e. 2.09).
- D_q is emptied after the warm-up fit, as Algorithm 1, line 7 does; `keep_warmup_rows=true`
  (ours) keeps those rows: no difference beyond the seeds' spread (from the shipped
  defaults at the shipped presets: maze -0.02, s.e. 2.49; sparse cartpole -55.8, s.e.
  111.9), and the rule gives the tie to the paper.
- A_q is refitted every `refit_every` updates (5; the paper names no cadence);
  `refit_every_steps` counts env steps instead. A refit after every update raised sparse
  cartpole at 20 updates a run (+38.3, s.e. 15.5) but lost on the maze (-5.0, s.e. 1.8;
  the same from the shipped defaults), so the rule kept 5.
- A_d reads the standardised (s, a), in which |a| dominates, as Eq. 8 has it. From the
  shipped defaults, A_d on s alone (`demo_inputs=state`) ties (maze -1.22, s.e. 2.50; sparse
  cartpole -41.5, s.e. 104.1) and a reduced action weight (`demo_action_weight=0.3`) loses
  on the maze (-2.47, s.e. 2.37), so (s, a) at full weight stays.
- PPO normalises advantages per minibatch, so with a zero reward the update barely depends
  on beta (`normalize_advantages=false` is the alternative). On sparse cartpole at its
  preset, raw advantages lost at every beta in 0.01-1 (for normalised, 25 runs each:
  +167.5, s.e. 42.6, iforest; +169.0, s.e. 50.9, ocsvm), with normalised ones beta ordered
  nothing below 1, and no (beta, normalisation) pair passed the ablation rule.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from agpo_jax import detectors
from agpo_jax.bonuses import replay
from agpo_jax.bonuses.base import Bonus, flatten, where_rewarded


CALIBRATION_ROWS = 1024
# Rows of each rollout on which the two factors of B are averaged for the metrics.
DIAGNOSTIC_ROWS = 1024


@struct.dataclass
class Standardized:
    params: Any
    mean: jax.Array
    std: jax.Array
    quantiles: jax.Array  # [CALIBRATION_ROWS] sorted scores of fit rows (+inf pads unused slots)


@struct.dataclass
class AGPOState:
    demo_detector: Standardized     # A_d, on (s, a)
    quality_detector: Standardized  # A_q, on s'
    buffer: replay.RingBuffer       # next-states the policy visited
    refits: jax.Array               # [] how many times A_q was fitted


def make_detector(config) -> detectors.Detector:
    if config.agpo.detector == "iforest":
        settings = dict(n_trees=config.agpo.n_trees, sample_size=config.agpo.sample_size)
    else:
        settings = dict(nu=config.agpo.ocsvm_nu, max_samples=config.agpo.ocsvm_samples)
    return detectors.make(config.agpo.detector, **settings)


def _masked_stats(x, mask):
    w = mask.astype(jnp.float32)[:, None]
    n = jnp.maximum(w.sum(), 1.0)
    mean = (x * w).sum(0) / n
    std = jnp.sqrt(((x - mean) ** 2 * w).sum(0) / n)
    return mean, jnp.where(std > 1e-6, std, 1.0)


def fit_standardized(detector, key, x, mask=None, calibrate: bool = True,
                     column_weight=None) -> Standardized:
    """Fits `detector` on standardised rows; with `calibrate`, also the CDF of fit-row scores.

    `column_weight` [dim] scales the standardised columns (kept in `std`, so scoring
    applies it too)."""
    mask = jnp.ones(x.shape[0], bool) if mask is None else mask
    mean, std = _masked_stats(x, mask)
    if column_weight is not None:
        std = std / column_weight
    key_fit, key_rows = jax.random.split(key)
    z = (x - mean) / std
    params = detector.fit(key_fit, z, mask=mask)
    if calibrate:
        rows, valid = detectors.draw_subsample(key_rows, mask, min(CALIBRATION_ROWS, x.shape[0]))
        quantiles = jnp.sort(jnp.where(valid, detector.score(params, z[rows]), jnp.inf))
    else:
        quantiles = jnp.zeros((0,))
    return Standardized(params, mean, std, quantiles)


def score_standardized(detector, fitted: Standardized, x) -> jax.Array:
    raw = detector.score(fitted.params, (x - fitted.mean) / fitted.std)
    if fitted.quantiles.shape[0] == 0:
        return raw
    n_valid = jnp.maximum(jnp.isfinite(fitted.quantiles).sum(), 1)
    below = jnp.searchsorted(fitted.quantiles, raw, side="right", method="scan")
    return below.astype(jnp.float32) / n_valid


def refit_due(config, update_index):
    """Whether A_q is refitted after update `update_index` (0-based; a Python or traced int):
    every refit_every updates, or with refit_every_steps, when the update crosses a multiple
    of that many env steps."""
    if not config.agpo.refit_every_steps:
        return (update_index + 1) % config.agpo.refit_every == 0
    steps, every = config.steps_per_update, config.agpo.refit_every_steps
    return (update_index + 1) * steps // every > update_index * steps // every


def demo_inputs(config, demo_pairs: np.ndarray, obs_size: int):
    """(A_d's fit rows, their column weights or None, (obs, action) -> A_d's input), as
    `demo_inputs` and `demo_action_weight` say: (s, a), or s alone."""
    demo_pairs = jnp.asarray(demo_pairs, jnp.float32)
    action_size = demo_pairs.shape[1] - obs_size
    if config.agpo.demo_inputs == "state":
        return demo_pairs[:, :obs_size], None, lambda obs, action: obs
    weight = (None if config.agpo.demo_action_weight == 1.0 else
              jnp.r_[jnp.ones(obs_size), jnp.full(action_size, config.agpo.demo_action_weight)])
    return demo_pairs, weight, lambda obs, action: jnp.concatenate([obs, action], axis=-1)


def insert_visited(config, key, buffer: replay.RingBuffer, next_obs: jax.Array) -> replay.RingBuffer:
    """D_q after an update's next-states [N, obs] are offered: `buffer_insert` of them
    replace the oldest rows (a ring), or each visited state is kept with equal chance (a
    reservoir, as D_q holds what the policy has visited)."""
    if config.agpo.quality_buffer == "ring":
        return replay.insert_sample(key, buffer, next_obs, config.agpo.buffer_insert)
    key_rows, key_slots = jax.random.split(key)
    empty = replay.init(config.agpo.buffer_insert, next_obs.shape[-1])
    offered = replay.insert_sample(key_rows, empty, next_obs, config.agpo.buffer_insert)
    rows = offered.data[:min(next_obs.shape[0], config.agpo.buffer_insert)]
    return replay.insert_reservoir(key_slots, buffer, rows)


def make_factor_scores(config, demo_pairs: np.ndarray, obs_size: int):
    """(state, obs, action, next_obs) -> (A_q(s'), 1 - A_d(s, a)), the two factors of B
    under an AGPOState's detectors (or any object with its two detector fields)."""
    detector = make_detector(config)
    _, _, demo_input = demo_inputs(config, demo_pairs, obs_size)

    def factor_scores(state, obs, action, next_obs):
        quality = score_standardized(detector, state.quality_detector, next_obs)  # A_q(s')
        anomaly = score_standardized(detector, state.demo_detector, demo_input(obs, action))  # A_d
        return quality, 1.0 - anomaly

    return factor_scores


def save_detectors(path: str, state: AGPOState) -> None:
    """A_d and A_q of `state` (with any leading program axes), without D_q, in an .npz: a
    run's fitted detectors, to score states after it ended (`load_detectors`)."""
    kept = {"demo_detector": state.demo_detector, "quality_detector": state.quality_detector}
    leaves = jax.tree_util.tree_flatten_with_path(kept)[0]
    np.savez_compressed(path, **{jax.tree_util.keystr(k): np.asarray(x) for k, x in leaves})


def load_detectors(path: str, config, demo_pairs: np.ndarray, obs_size: int) -> AGPOState:
    """What `save_detectors` wrote, as an AGPOState of the two detectors alone (buffer and
    refits None, so that a program is picked with `jax.tree.map(lambda x: x[k], state)`). The
    structure comes from `config`'s bonus; a file of another detector or size is refused."""
    bonus = make_agpo_bonus(config, demo_pairs, obs_size)
    shape = jax.eval_shape(bonus.init, jax.random.PRNGKey(0))
    leaves, treedef = jax.tree_util.tree_flatten_with_path(
        {"demo_detector": shape.demo_detector, "quality_detector": shape.quality_detector})
    with np.load(path) as saved:
        names = [jax.tree_util.keystr(k) for k, _ in leaves]
        if set(names) != set(saved.files):
            raise ValueError(f"{path} holds other detectors than a {config.agpo.detector} "
                             f"bonus has")
        arrays = [saved[name] for name in names]
    for name, (_, leaf), array in zip(names, leaves, arrays):
        if array.shape[array.ndim - leaf.ndim:] != leaf.shape:
            raise ValueError(f"{path}: {name} is {array.shape}, the config's is {leaf.shape}")
    kept = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(a) for a in arrays])
    return AGPOState(**kept, buffer=None, refits=None)


def make_agpo_bonus(config, demo_pairs: np.ndarray, obs_size: int) -> Bonus:
    """AGPO's bonus, with A_d and A_q from `config.agpo.detector`.

    Args:
        demo_pairs: [N, obs + act] the demonstrations' (s, a) pairs.
    """
    detector = make_detector(config)
    calibrate = config.agpo.calibrate_scores
    demo_rows, weight, _ = demo_inputs(config, demo_pairs, obs_size)

    def fit_quality(key, buffer):
        return fit_standardized(detector, key, buffer.data, buffer.mask, calibrate)

    def init(key):
        key_demo, key_quality = jax.random.split(key)
        buffer = replay.init(config.agpo.buffer_size, obs_size)
        return AGPOState(demo_detector=fit_standardized(detector, key_demo, demo_rows,
                                                        calibrate=calibrate, column_weight=weight),
                         quality_detector=fit_quality(key_quality, replay.insert(buffer, buffer.data[:1])),
                         buffer=buffer, refits=jnp.zeros((), jnp.int32))

    def _insert(key, state, batch):
        return insert_visited(config, key, state.buffer, flatten(batch).next_obs)

    def warmup(key, state, batch):
        key_insert, key_fit = jax.random.split(key)
        buffer = _insert(key_insert, state, batch)
        quality = fit_quality(key_fit, buffer)
        if not config.agpo.keep_warmup_rows:  # Algorithm 1, line 7: D_q starts empty after the fit
            buffer = replay.init(config.agpo.buffer_size, obs_size)
        return state.replace(buffer=buffer, quality_detector=quality, refits=state.refits + 1)

    factor_scores = make_factor_scores(config, demo_pairs, obs_size)

    def compute(state, obs, action, next_obs):
        quality, demo_like = factor_scores(state, obs, action, next_obs)
        return quality * demo_like  # Eq. (11)

    def factors(key, state, batch):
        """Mean A_q(s') and 1 - A_d(s, a) on a sample of the rollout, as it was scored, and,
        where the batch has the env reward, their sums on its rewarded rows and the others:
        which factor makes B pay less (or more) in a sparse task's reward region."""
        flat = flatten(batch)
        rows = jax.random.randint(key, (DIAGNOSTIC_ROWS,), 0, flat.obs.shape[0])
        quality, demo_like = factor_scores(state, flat.obs[rows], flat.action[rows],
                                           flat.next_obs[rows])
        metrics = {"agpo/quality_mean": quality.mean(), "agpo/demo_likeness_mean": demo_like.mean()}
        if flat.reward is not None:
            metrics.update(where_rewarded("agpo/quality", quality, flat.reward[rows]))
            metrics.update(where_rewarded("agpo/demo_likeness", demo_like, flat.reward[rows]))
        return metrics

    def update(key, state, batch, update_index, hparams):
        diagnostics = factors(jax.random.fold_in(key, 1), state, batch)  # before the refit
        key_insert, key_fit = jax.random.split(key)
        buffer = _insert(key_insert, state, batch)
        refit = refit_due(config, update_index)
        quality = jax.lax.cond(refit, lambda: fit_quality(key_fit, buffer),
                               lambda: state.quality_detector)
        state = state.replace(buffer=buffer, quality_detector=quality,
                              refits=state.refits + refit.astype(jnp.int32))
        metrics = {"detector/buffer_fill": buffer.count / config.agpo.buffer_size,
                   "detector/refits": state.refits.astype(jnp.float32), **diagnostics}
        return state, metrics

    return Bonus(init=init, warmup=warmup, compute=compute, update=update)
