"""Wrappers: episode limits, auto-reset that keeps the true next observation, and vmap.

`wrap(env)` applies the usual stack, in Brax's order: episode counting, then
vmap, then auto-reset, with a guard against non-finite steps innermost. Unlike Brax's AutoResetWrapper, `info["final_obs"]`
holds the observation the step really reached before any reset: GAE bootstraps
on it at time-outs and AGPO scores A_q(s') on it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agpo_jax.envs.base import Env


class Wrapper(Env):
    def __init__(self, env: Env):
        self.env = env
        self.observation_size = env.observation_size
        self.action_size = env.action_size
        self.episode_length = env.episode_length

    def reset(self, key):
        return self.env.reset(key)

    def step(self, state, action):
        return self.env.step(state, action)

    @property
    def unwrapped(self):
        return self.env.unwrapped


class EpisodeWrapper(Wrapper):
    """Counts steps; ends an episode at `episode_length`, marking it as truncation."""

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = episode_length

    def reset(self, key):
        state = self.env.reset(key)
        info = dict(state.info, steps=jnp.zeros((), jnp.int32), truncation=jnp.zeros(()))
        return state.replace(info=info)

    def step(self, state, action):
        state = self.env.step(state, action)
        steps = state.info["steps"] + 1
        timed_out = steps >= self.episode_length
        truncation = jnp.where(timed_out & (state.done == 0), 1.0, 0.0)
        done = jnp.maximum(state.done, timed_out.astype(jnp.float32))
        return state.replace(done=done, info=dict(state.info, steps=steps, truncation=truncation))


class FiniteGuard(Wrapper):
    """Ends an episode whose step produced a non-finite observation or reward.

    Diverged physics (an MJX solver blowing up) would otherwise put NaN into the
    observation normaliser, the detectors' fits and the checkpoints. The step is
    kept finite instead: its observation is the previous one, its rewards are 0, it
    counts as a termination (no bootstrap from it), and `info["nonfinite"]` is 1, so
    the auto-reset restarts that env and the trainer counts it."""

    def reset(self, key):
        state = self.env.reset(key)
        return state.replace(info=dict(state.info, nonfinite=jnp.zeros(())))

    def step(self, state, action):
        next_state = self.env.step(state, action)
        finite = jnp.all(jnp.isfinite(next_state.obs)) & jnp.isfinite(next_state.reward)
        for value in next_state.metrics.values():
            finite = finite & jnp.all(jnp.isfinite(value))
        keep = lambda new, old: jnp.where(finite, new, old)
        return next_state.replace(
            obs=keep(next_state.obs, state.obs), reward=keep(next_state.reward, 0.0),
            done=keep(next_state.done, 1.0),
            metrics={k: keep(v, jnp.zeros_like(v)) for k, v in next_state.metrics.items()},
            info=dict(next_state.info, nonfinite=1.0 - finite.astype(jnp.float32)))


class VmapWrapper(Wrapper):
    """reset takes keys [B]; step takes states and actions with a leading [B]."""

    def reset(self, keys):
        return jax.vmap(self.env.reset)(keys)

    def step(self, state, action):
        return jax.vmap(self.env.step)(state, action)


_KEEP_ON_RESET = ("truncation", "final_obs", "first", "nonfinite")


class AutoResetWrapper(Wrapper):
    """Where a step ends an episode, swaps in that env's first state.

    As in Brax, each env restarts from the state its own `reset` produced, so
    resetting costs no physics. The step's true next observation is kept in
    `info["final_obs"]`.
    """

    def reset(self, keys):
        state = self.env.reset(keys)
        first = (state.physics, state.obs, {k: v for k, v in state.info.items()
                                            if k not in _KEEP_ON_RESET})
        return state.replace(info=dict(state.info, first=first, final_obs=state.obs))

    def step(self, state, action):
        first = state.info["first"]
        state = state.replace(info={k: v for k, v in state.info.items() if k != "first"})
        state = self.env.step(state, action)
        done = state.done.astype(bool)

        def pick(reset_value, value):
            mask = done.reshape(done.shape + (1,) * (value.ndim - done.ndim))
            return jnp.where(mask, reset_value, value)

        first_physics, first_obs, first_info = first
        info = dict(state.info)
        for k, v in first_info.items():
            info[k] = jax.tree.map(pick, v, info[k])
        info.update(first=first, final_obs=state.obs)
        return state.replace(physics=jax.tree.map(pick, first_physics, state.physics),
                             obs=pick(first_obs, state.obs), info=info)


def wrap_eval(env: Env, episode_length: int | None = None) -> Env:
    """The evaluation stack: FiniteGuard -> EpisodeWrapper -> VmapWrapper, no auto-reset
    (an eval runs each env's one episode and masks the steps after it ends)."""
    return VmapWrapper(EpisodeWrapper(FiniteGuard(env), episode_length or env.episode_length))


def wrap(env: Env, episode_length: int | None = None) -> Env:
    """The training stack: FiniteGuard -> EpisodeWrapper -> VmapWrapper -> AutoResetWrapper."""
    env = EpisodeWrapper(FiniteGuard(env), episode_length or env.episode_length)
    return AutoResetWrapper(VmapWrapper(env))
