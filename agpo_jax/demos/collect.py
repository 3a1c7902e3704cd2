"""Rolling out a policy into trajectories: demo pools, reload checks, Fig. 3/4 data.

    run = make_collector(env, act, num_episodes=10, episode_length=1000)  # act(params, obs)
    trajectories = split_episodes(*run(params, key))
    trajectories.returns           # [n] the task's return of each episode

One compiled program runs all episodes side by side (a vmapped env, a scan
over time); an episode ends at its first `done` and keeps that step. The
policy's params are an argument, so the same program rolls out many policies.
"""

from __future__ import annotations

from typing import Callable, List, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax.envs import Env, EpisodeWrapper, VmapWrapper


class Trajectories(NamedTuple):
    obs: List[np.ndarray]      # per episode [T_i, obs]
    actions: List[np.ndarray]  # per episode [T_i, act]
    next_obs: List[np.ndarray]  # per episode [T_i, obs]
    returns: np.ndarray        # [n] task return


def make_collector(env: Env, act: Callable, num_episodes: int, episode_length: int):
    """A jitted (params, key) -> (obs, action, next_obs, task_reward, alive), each [T, n, ...].

    `act(params, obs)` is the policy; passing params in lets one compiled program roll
    out many policies of the same shape. Its matmuls run in full float32 even on a GPU
    (where jax's default is TF32), so that a pool recorded there replays the same
    actions on any device."""
    batched = VmapWrapper(EpisodeWrapper(env, episode_length))

    @jax.default_matmul_precision("float32")
    def run(params, key):
        state = batched.reset(jax.random.split(key, num_episodes))

        def step(carry, _):
            state, alive = carry
            action = act(params, state.obs)
            next_state = batched.step(state, action)
            out = (state.obs, action, next_state.obs, next_state.metrics["task_reward"], alive)
            return (next_state, alive * (1.0 - next_state.done)), out

        _, out = jax.lax.scan(step, (state, jnp.ones(num_episodes)), None, length=episode_length)
        return out

    return jax.jit(run)


def split_episodes(obs, action, next_obs, reward, alive) -> Trajectories:
    """[T, n, ...] arrays and the alive mask -> per-episode arrays (the alive steps)."""
    obs, action, next_obs, reward, alive = (np.asarray(x) for x in (obs, action, next_obs,
                                                                      reward, alive))
    lengths = (alive > 0).sum(0)
    out_obs, out_act, out_next = [], [], []
    for i, length in enumerate(lengths):
        out_obs.append(obs[:length, i])
        out_act.append(action[:length, i])
        out_next.append(next_obs[:length, i])
    returns = (reward * alive).sum(0)
    return Trajectories(out_obs, out_act, out_next, returns.astype(np.float64))
