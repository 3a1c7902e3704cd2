"""Training and trained policies from Python, as Brax's `ppo.train` and `make_inference_fn`.

    config = agpo_jax.TrainConfig(env="maze", method="agpo", total_steps=500_000)
    result = agpo_jax.train(config, progress_fn=lambda step, m: print(step, m["eval/task_return"]))
    act = result.policy                 # jittable: obs [..., obs_size] -> action [..., act_size]
    act = agpo_jax.load_policy(result.run_dir)   # the same policy, from the run's checkpoint

`train` runs as the CLI does (agpo_jax/runs.py): it writes the run folder (config.json,
metrics.csv, checkpoints), which `python -m agpo_jax.train --out RUN_DIR --resume`
continues. `agpo_jax.resolve(dict(env="hopper", ...))` gives a config with the task's
preset under the settings given, as the CLI builds it.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Callable, Dict, List, NamedTuple, Optional


class TrainResult(NamedTuple):
    metrics: List[Dict[str, Any]]  # one row per eval, as in metrics.csv
    policy: Callable               # seed 0's deterministic policy, jittable
    run_dir: str
    state: Any                     # the final TrainState, leaves [seeds, ...]


def _fail(message: str):
    """The run's checks report through a callback; from Python they raise."""
    raise ValueError(message)


def _policy_of(trainer, state, seed: int) -> Callable:
    import jax

    pick = lambda tree: jax.tree.map(lambda x: x[seed], tree)
    return trainer.policy(pick(state.params["policy"]), pick(state.obs_stats))


def train(config, progress_fn: Optional[Callable[[int, Dict[str, Any]], None]] = None, *,
          seeds: int = 1, out: Optional[str] = None,
          eval_batch: Optional[int] = None) -> TrainResult:
    """Trains `config` (a TrainConfig as given: see agpo_jax.resolve for the presets) with
    `seeds` vmapped seeds.

    progress_fn(env_steps, metrics) is called after every eval, with namespaced metrics
    ("eval/task_return", "train/entropy", ...) as arrays over seeds."""
    from agpo_jax import runs

    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    out = out or os.path.join("runs", f"{config.env}_{config.method}_{time.strftime('%Y%m%d-%H%M%S')}")
    options = runs.RunOptions(out=out, seeds=seeds, no_plot=True, quiet=True,
                              eval_batch=eval_batch)
    group = runs.prepare(options, config, _fail)
    with runs.Interrupts() as interrupts:
        result = runs.train(options, config, group, interrupts, on_eval=progress_fn)
    policy = _policy_of(result["trainer"], result["state"], 0)
    return TrainResult(result["rows"], policy, out, result["state"])


def load_policy(run_dir: str, seed: int = 0, step: Optional[int] = None) -> Callable:
    """The deterministic policy of seed `seed` in the run's latest checkpoint (or the one
    saved after eval `step`; a run keeps its last two), jittable."""
    import jax

    from agpo_jax import checkpoint
    from agpo_jax.config import TrainConfig
    from agpo_jax.methods import build

    with open(os.path.join(run_dir, "config.json")) as f:
        saved = json.load(f)
    seeds = saved.pop("_seeds", 1)
    if not 0 <= seed < seeds:
        raise ValueError(f"{run_dir} has seeds 0..{seeds - 1}, not {seed}")
    ckpt_dir = os.path.join(run_dir, "checkpoints")
    kept = checkpoint.all_steps(ckpt_dir)
    if step is not None and step not in kept:
        raise ValueError(f"{run_dir} keeps the checkpoints of evals {kept or 'none'}, not {step}")
    config = TrainConfig.from_dict(saved)
    trainer = build(config)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), seeds)
    template = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), keys, config.hparams())
    state, _ = checkpoint.restore(ckpt_dir, template, step=step)
    return _policy_of(trainer, state, seed)
