"""The host loop of every run: build the state, restore it, compile, run, evaluate, save.

    saver = loop.Checkpointer("runs/x/checkpoints")
    program = loop.start(trainer, keys, hparams, num_evals=config.num_evals, eval_batch=5,
                         checkpointer=saver)
    ran = loop.run(program, on_eval=print, checkpointer=saver, time_budget=540)

The compiled unit is `trainer.step(state, hparams, eval_batch)`: `eval_batch` chunks of
`config.updates_per_eval` updates, then their evals in one batched program, with the
numbers an eval after each chunk gives (an eval is `episode_length` sequential steps of
a small batch, so batching them saves wall time on a GPU). `start` restores before it
compiles, so a resumed run compiles once (and not at all when it was saved at its end,
which is how a killed job resumes into its write-up). `run` calls the program until the run's
`num_evals` are done, `stop_after` evals have run, or the next call would pass
`time_budget`; it hands each eval to `on_eval` and saves a checkpoint after each call.
The CLI, `agpo_jax.train`, `experiments/fig5.py` and `experiments/make_demos.py` drive it.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Callable, Dict, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax import checkpoint
from agpo_jax.trainer import guard

ENV_FIELDS = ("env_state", "episode_return", "episode_rewarded")  # reset when left out
COMPACT_OVER = 2**20  # elements: bonus arrays above this are saved as float16 with `compact`


class Diverged(RuntimeError):
    """The run went non-finite; nothing of the failing call was kept."""

    def __init__(self, message: str, kept: Optional[int]):
        super().__init__(message)
        self.kept = kept  # the last checkpoint's eval count, or None


@dataclasses.dataclass
class Checkpointer:
    """Orbax checkpoints of the train state (agpo_jax.checkpoint), one per saved eval.

    `env_states=False` leaves the env states out: MJX keeps hundreds of megabytes of
    physics for thousands of envs, and a resumed run then starts fresh episodes (a valid
    run, not a bit-equal one). `compact` stores the bonus's large float32 arrays (AGPO's
    replay of next-states) as float16; they only feed the next refit. `save_fn` wraps
    each save, e.g. to hold off Ctrl-C while it writes."""

    directory: str
    every: int = 1  # evals between saves; the call that stops a run always saves
    env_states: bool = True
    compact: bool = False
    save_fn: Optional[Callable] = None  # save_fn(fn, *args) calls fn(*args)

    def latest(self) -> Optional[int]:
        return checkpoint.latest_step(self.directory)

    def _kept(self, state):
        if self.env_states:
            return state
        drop = lambda tree: jax.tree.map(lambda x: jnp.zeros((0,), x.dtype), tree)
        return state.replace(**{f: drop(getattr(state, f)) for f in ENV_FIELDS})

    def _stored(self, state):
        def compact(x):
            x = np.asarray(x)
            return x.astype(np.float16) if x.dtype == np.float32 and x.size > COMPACT_OVER else x

        state = self._kept(state)
        return state.replace(bonus_state=jax.tree.map(compact, state.bonus_state)) if self.compact else state

    def save(self, evals: int, state, meta: dict, extras: Any = None) -> None:
        tree = self._stored(state) if extras is None else (self._stored(state), extras)
        (self.save_fn or (lambda fn, *args: fn(*args)))(checkpoint.save, self.directory, evals,
                                                       tree, meta)

    def restore(self, fresh, extras: Any = None, report=None, fresh_episodes: bool = True):
        """(state, extras, meta) into the shapes of `fresh` (a state, or its shapes where
        the env states are kept or no fresh episodes are wanted) and of `extras`. Without
        the env states, the state takes `fresh`'s episodes, or with `fresh_episodes=False`
        keeps empty env fields. Raises checkpoint.CheckpointError."""
        template = self._kept(fresh) if extras is None else (self._kept(fresh), extras)
        tree, meta = checkpoint.restore(self.directory, template, report=report)
        state, extras = (tree, None) if extras is None else tree
        if not self.env_states and fresh_episodes:
            state = state.replace(**{f: getattr(fresh, f) for f in ENV_FIELDS})
        return state, extras, meta


class Program(NamedTuple):
    """A compiled run, ready to go on from `done` evals."""

    call: Optional[Callable]  # (state, hparams) -> (state, metrics, snapshots), leaves
                              # [programs, batch, ...]; None when restored at the end
    state: Any
    hparams: Any
    eval_batch: int
    num_evals: int
    done: int           # evals done before (restored)
    meta: dict          # what the restored checkpoint's caller saved ({} for a new run)
    extras: Any         # the caller's arrays from the checkpoint (or the template given)
    compile_s: float


class Eval(NamedTuple):
    """One eval as `on_eval` gets it: leaves [programs]."""

    number: int         # 1-based
    metrics: Dict[str, np.ndarray]
    snapshot: Any       # the EvalSnapshot (policy, normaliser, key) it scored
    train_s: float      # train seconds of the run up to the call that made it


def default_batch(config, time_budget: Optional[float] = None) -> int:
    """The eval batch where none is given: config.eval_batch, but under a time budget at
    most a fifth of the evals a call, so that the budget can stop the run between calls (on
    the DM Control presets config.eval_batch is all 10 evals: one call, nothing saved before
    the end). The numbers are the same at any batch."""
    if time_budget is None:
        return config.eval_batch
    cap = min(config.eval_batch, max(1, config.num_evals // 5))
    return max(d for d in range(1, cap + 1) if config.num_evals % d == 0)


def check_batch(eval_batch: int, num_evals: int) -> None:
    if eval_batch < 1 or num_evals % eval_batch:
        raise ValueError(f"eval batch {eval_batch}: give a divisor of num_evals ({num_evals})")


def _strongly_typed(init: Callable) -> Callable:
    """`init` with every leaf's weak type dropped (env resets leave a few). A restored
    state's arrays carry none, so without this a resumed run would lower another program
    than the run it continues, and JAX's persistent compilation cache could not serve it."""
    return lambda *args: jax.tree.map(lambda x: x.astype(x.dtype), init(*args))


def start(trainer, keys, hparams, *, num_evals: int, eval_batch: int = 1, in_axes=(0, None),
          checkpointer: Optional[Checkpointer] = None, resume: bool = True, extras: Any = None,
          place: Callable = lambda state: state, report=None) -> Program:
    """Initialises (or restores, with `resume` and a checkpoint there) the vmapped state
    over `keys`, and compiles the call of `eval_batch` chunks."""
    check_batch(eval_batch, num_evals)
    init = _strongly_typed(jax.vmap(trainer.init, in_axes=in_axes))
    chunks = jax.vmap(functools.partial(trainer.step, batch=eval_batch), in_axes=in_axes)
    t0 = time.time()
    restoring = resume and checkpointer is not None and checkpointer.latest() is not None
    # A run saved at its end steps no env and calls nothing again: it restores without fresh
    # episodes (the env fields stay empty) and compiles no step, since on an MJX task an env
    # reset of thousands of envs and the compile each cost minutes and buy nothing.
    ended = restoring and checkpointer.latest() >= num_evals
    done, meta = 0, {}
    if restoring:
        fresh = (jax.eval_shape(init, keys, hparams) if checkpointer.env_states or ended
                 else jax.jit(init)(keys, hparams))
        state, extras, meta = checkpointer.restore(fresh, extras, report,
                                                   fresh_episodes=not ended)
        done = int(meta["chunks"])
    else:
        state = jax.jit(init)(keys, hparams)
    state = place(state)
    call = None if ended else jax.jit(chunks, donate_argnums=0).lower(state, hparams).compile()
    jax.block_until_ready(state)
    return Program(call, state, hparams, eval_batch, num_evals, done, meta,
                   extras, time.time() - t0)


class Ran(NamedTuple):
    state: Any
    done: int           # evals done
    complete: bool      # all num_evals
    train_s: float      # the run's, over every call that resumed it
    out_of_time: bool   # stopped before a call that would pass the time budget


def run(program: Program, *, on_eval: Optional[Callable[[Eval], None]] = None,
        on_call: Optional[Callable[[Any, int], None]] = None,
        checkpointer: Optional[Checkpointer] = None,
        to_save: Callable[[], tuple] = lambda: ({}, None), stop_after: Optional[int] = None,
        time_budget: Optional[float] = None, t_start: Optional[float] = None) -> Ran:
    """Runs the program's calls from `program.done`.

    After each call every eval goes to `on_eval`, the state and the evals done so far to
    `on_call` (what only the state holds, e.g. AGPO's refitted A_q), then, every
    `checkpointer.every` evals
    and at the stop, `to_save()` gives the caller's (JSON-able meta, arrays or None) to
    save beside the state. `time_budget` is seconds since `t_start` (default: now); the
    run stops before a call that, timed like the last one, would pass it (never before
    the first). Raises Diverged if a call went non-finite."""
    t_start = time.time() if t_start is None else t_start
    state, batch, done = program.state, program.eval_batch, program.done
    train_s = float(program.meta.get("train_time", 0.0))
    last = program.num_evals if stop_after is None else min(program.num_evals, done + stop_after)
    every = max(checkpointer.every, 1) if checkpointer else 1
    call_s, out_of_time, saved = 0.0, False, done

    def save():
        meta, extras = to_save()
        checkpointer.save(done, state, dict(meta, chunks=done, train_time=train_s), extras)
        return done

    while done < last:
        if time_budget and call_s and time.time() - t_start + 1.1 * call_s > time_budget:
            out_of_time = True
            if checkpointer and saved < done:
                saved = save()
            break
        t = time.time()
        state, metrics, snapshots = program.call(state, program.hparams)
        metrics = jax.device_get(metrics)
        call_s = time.time() - t
        problem = guard.host_message(metrics)
        if problem:
            evals = f"eval {done + 1}" + (f"-{done + batch}" if batch > 1 else "")
            raise Diverged(f"{problem} (during {evals})",
                           checkpointer.latest() if checkpointer else None)
        train_s += call_s
        for i in range(batch):  # leaves [programs, batch, ...]
            pick = lambda tree: jax.tree.map(lambda x: x[:, i], tree)
            if on_eval is not None:
                on_eval(Eval(done + i + 1, pick(metrics), pick(snapshots), train_s))
        done += batch
        if on_call is not None:
            on_call(state, done)
        if checkpointer and (done // every != (done - batch) // every or done >= last):
            saved = save()
    return Ran(state, done, done == program.num_evals, train_s, out_of_time)


def run_or_exit(program: Program, **options) -> Ran:
    """`run` for a script: a run that went non-finite exits with its one-line error."""
    try:
        return run(program, **options)
    except Diverged as error:
        raise SystemExit(f"error: {error}") from None
