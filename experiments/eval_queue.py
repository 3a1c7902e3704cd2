"""Evaluations in batches: the chunks' policies wait, then run `group` at a time.

An evaluation is `episode_length` sequential steps of `num_eval_envs` envs. On a GPU a
step of a small batch costs nearly as much as a step of a large one, so evaluating after
every chunk is slow: halfcheetah's 20 evals took about 13 s each on an H100
(results/bench_train.md, run 1), half the time of a 5-seed Fig. 5 cell. `trainer.advance`
returns what an evaluation needs (`EvalSnapshot`: policy, normaliser, key), so the
harness keeps the snapshots and evaluates `group` of them in one program of the same
length, with the numbers `trainer.chunk` would have given. `trainer.train` does the same
inside its program; its batch, `config.eval_batch`, is the harness's default too.

    queue = EvalQueue(trainer, advance_fn, state, hparams, group)
    state, metrics, snapshot = advance(state, hparams)
    queue.add(step, snapshot)
    if queue.full():
        for step, evals in queue.flush(): ...
"""

from __future__ import annotations

import time
from typing import Any, Dict, List, Tuple

import numpy as np


def check_group(group: int, num_evals: int) -> None:
    if not 1 <= group <= num_evals:
        raise ValueError(f"eval group {group}: give 1 to num_evals ({num_evals})")


def snapshot_template(advance_fn, state, hparams, group: int):
    """Zeros shaped as `group` stacked EvalSnapshots of `advance_fn` (leading [programs]),
    found by `jax.eval_shape`, so nothing compiles; `state` may itself be shapes only."""
    import jax
    import jax.numpy as jnp

    shape = jax.eval_shape(advance_fn, state, hparams)[2]
    return jax.tree.map(lambda s: jnp.zeros((group,) + s.shape, s.dtype), shape)


class EvalQueue:
    """Snapshots waiting for evaluation, and the compiled program that evaluates `group`."""

    def __init__(self, trainer, advance_fn, state, hparams, group: int):
        import jax

        config = trainer.config
        check_group(group, config.num_evals)
        self.group = group
        self.template = snapshot_template(advance_fn, state, hparams, group)
        self._evaluate = jax.jit(jax.vmap(jax.vmap(trainer.evaluate))).lower(self.template).compile()
        self.pending: List[Tuple[int, Any]] = []  # (env step, snapshot)
        self.flush_s = 0.0  # the slowest flush so far
        self._chunk_steps = config.steps_per_eval // config.num_envs  # sequential env steps
        self._episode_length = trainer.episode_length
        self._num_evals = config.num_evals

    def add(self, step: int, snapshot) -> None:
        self.pending.append((int(step), snapshot))

    def full(self) -> bool:
        return len(self.pending) == self.group

    def flushes_after_next(self, done: int) -> bool:
        """Whether the next chunk, after `done` of the run's, completes a batch: `group`
        pending, or the run's last chunk."""
        return len(self.pending) + 1 == self.group or done + 1 == self._num_evals

    def next_chunk_s(self, chunk_s: float, done: int) -> float:
        """Seconds the next chunk will take, like the last one (`chunk_s`), with the flush
        it completes."""
        return chunk_s + (self.estimate(chunk_s) if self.flushes_after_next(done) else 0.0)

    def estimate(self, chunk_s: float) -> float:
        """Seconds a flush will take: the slowest one timed, or until then a bound from a
        chunk's time (episode_length steps against the chunk's sequential steps; it holds
        while the batch's envs are no more than a rollout's, as with config.eval_batch)."""
        return self.flush_s or chunk_s * self._episode_length / self._chunk_steps

    def _stack(self):
        import jax
        import jax.numpy as jnp

        snaps = [snap for _, snap in self.pending] or [jax.tree.map(lambda x: x[0], self.template)]
        snaps += [snaps[-1]] * (self.group - len(snaps))  # pad to the compiled size
        return jax.tree.map(lambda *xs: jnp.stack(xs), *snaps)

    def flush(self) -> List[Tuple[int, Dict[str, np.ndarray]]]:
        """Evaluates the pending snapshots: [(step, {metric: [programs]})], oldest first."""
        import jax

        if not self.pending:
            return []
        t = time.time()
        metrics = jax.device_get(self._evaluate(self._stack()))
        self.flush_s = max(self.flush_s, time.time() - t)
        out = [(step, {k: np.asarray(v[i]) for k, v in metrics.items()})
               for i, (step, _) in enumerate(self.pending)]
        self.pending.clear()
        return out

    # Saving with experiments/progress.py: the stack as an extra, the steps in the metadata.
    def saved(self) -> Tuple[Dict[str, Any], dict]:
        return {"eval_queue": self._stack()}, {"pending_steps": [s for s, _ in self.pending],
                                               "flush_s": self.flush_s}

    def templates(self) -> Dict[str, Any]:
        return {"eval_queue": self.template}

    def restore(self, extras: Dict[str, Any], meta: dict) -> None:
        import jax

        stack = extras["eval_queue"]
        self.pending = [(step, jax.tree.map(lambda x, i=i: x[i], stack))
                        for i, step in enumerate(meta["pending_steps"])]
        self.flush_s = meta["flush_s"]
