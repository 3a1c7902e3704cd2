"""MuJoCo locomotion tasks from Brax on the MJX pipeline, and their sparse variants.

`BraxTask` adapts a `brax.envs.Env` (backend="mjx") to agpo_jax's `Env`: the
Brax state rides along as `State.physics`.

The sparse tasks follow POfD (Kang et al. 2018): reward +1 each time the torso
first passes the next multiple of `unit` forward of its start (15 units for
HalfCheetah, 1 for Walker2d). `metrics["task_reward"]` keeps the dense reward,
which is what the paper scores them on.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agpo_jax.envs.base import Env, State, from_backend

# Brax names for our tasks; swimmer runs Brax's swimmer model on the MJX pipeline.
BRAX_NAMES = {"halfcheetah": "halfcheetah", "hopper": "hopper", "reacher": "reacher",
              "swimmer": "swimmer", "walker2d": "walker2d"}


def _make_brax_env(name: str, **kwargs):
    from brax import envs as brax_envs

    if name == "swimmer":
        # Brax's Swimmer only admits backend="generalized"; its model steps under MJX.
        from brax.envs import swimmer
        from brax.envs.base import PipelineEnv
        from brax.io import mjcf
        from etils import epath

        class MjxSwimmer(swimmer.Swimmer):
            def __init__(self, forward_reward_weight=1.0, ctrl_cost_weight=1e-4,
                         reset_noise_scale=0.1, n_frames=4, **extra):
                sys = mjcf.load(epath.resource_path("brax") / "envs/assets/swimmer.xml")
                PipelineEnv.__init__(self, sys=sys, backend="mjx", n_frames=n_frames, **extra)
                self._forward_reward_weight = forward_reward_weight
                self._ctrl_cost_weight = ctrl_cost_weight
                self._reset_noise_scale = reset_noise_scale
                self._exclude_current_positions_from_observation = True

        return MjxSwimmer(**kwargs)
    return brax_envs.get_environment(BRAX_NAMES.get(name, name), backend="mjx", **kwargs)


class BraxTask(Env):
    """A Brax env as an agpo_jax Env."""

    def __init__(self, name: str, episode_length: int = 1000, **brax_kwargs):
        self.name = name
        self.brax_env = _make_brax_env(name, **brax_kwargs)
        # Brax's observation_size runs an eager (slow) reset; the shape alone is enough.
        obs = jax.eval_shape(self.brax_env.reset, jax.random.PRNGKey(0)).obs
        self.observation_size = int(obs.shape[-1])
        self.action_size = self.brax_env.action_size
        self.episode_length = episode_length

    def reset(self, key):
        return from_backend(self.brax_env.reset(key))

    def step(self, state, action):
        return from_backend(self.brax_env.step(state.physics, action), state)


class SparseForward(Env):
    """+1 each time the torso first passes the next `unit` forward of its start."""

    def __init__(self, dense: BraxTask, unit: float):
        self.dense = dense
        self.unit = unit
        self.observation_size = dense.observation_size
        self.action_size = dense.action_size
        self.episode_length = dense.episode_length

    @staticmethod
    def _torso_x(state: State):
        return state.physics.pipeline_state.q[0]  # rootx slide joint

    def reset(self, key):
        state = self.dense.reset(key)
        info = dict(state.info, start_x=self._torso_x(state), milestones=jnp.zeros(()))
        return state.replace(reward=jnp.zeros(()), info=info)

    def step(self, state, action):
        state = self.dense.step(state, action)
        progress = jnp.floor((self._torso_x(state) - state.info["start_x"]) / self.unit)
        reward = jnp.maximum(progress - state.info["milestones"], 0.0)
        milestones = jnp.maximum(progress, state.info["milestones"])
        # metrics["task_reward"] stays the dense reward.
        return state.replace(reward=reward, info=dict(state.info, milestones=milestones))

    @property
    def unwrapped(self):
        return self.dense
