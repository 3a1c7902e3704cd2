"""DM Control tasks from MuJoCo Playground, on pure MJX (`impl="jax"`).

Playground's default is `impl="warp"`, which is slow on CPU and absent on the
GPU machine, so every task here is loaded with `config_overrides={"impl": "jax"}`.
"""

from __future__ import annotations

from agpo_jax.envs.base import Env, from_backend

PLAYGROUND_NAMES = {
    "cartpole_swingup": "CartpoleSwingup",
    "cartpole_swingup_sparse": "CartpoleSwingupSparse",
    "finger_spin": "FingerSpin",
}


class PlaygroundTask(Env):
    """A MuJoCo Playground env as an agpo_jax Env; its state rides along as `physics`."""

    def __init__(self, name: str, episode_length: int | None = None, **config_overrides):
        from mujoco_playground import registry

        self.name = name
        overrides = {"impl": "jax", **config_overrides}
        playground_name = PLAYGROUND_NAMES.get(name, name)
        self.config = registry.get_default_config(playground_name)
        self.playground_env = registry.load(playground_name, config_overrides=overrides)
        if not isinstance(self.playground_env.observation_size, int):
            from agpo_jax.envs import EnvError
            raise EnvError(f"playground:{playground_name} has dict observations "
                           f"({', '.join(self.playground_env.observation_size)}); the trainer "
                           f"takes one observation vector")
        self.observation_size = int(self.playground_env.observation_size)
        self.action_size = int(self.playground_env.action_size)
        self.episode_length = int(episode_length or self.config.episode_length)

    def reset(self, key):
        return from_backend(self.playground_env.reset(key))

    def step(self, state, action):
        return from_backend(self.playground_env.step(state.physics, action), state)
