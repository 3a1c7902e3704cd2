"""From a config to a ready trainer: the method's bonus, its policy init, and the env.

    trainer = build(config)            # loads the env and the demos it needs
    state, metrics = jax.jit(trainer.train)(key, config.hparams())
"""

from __future__ import annotations

from typing import Optional

from agpo_jax import envs
from agpo_jax.bonuses import make_agpo_bonus, make_pofd_bonus, make_rnd_bonus, zero_bonus
from agpo_jax.config import TrainConfig
from agpo_jax.demos import Demos, resolve_demos
from agpo_jax.trainer import Trainer, make_train
from agpo_jax.trainer.bc import make_bc_init
from agpo_jax.nn.networks import make_policy_network


def method_fields(label: str) -> dict:
    """A method label of the experiment scripts as config fields: "agpo-iforest" ->
    {"method": "agpo", "detector": "iforest"}, "ppo" -> {"method": "ppo"}."""
    name, _, detector = label.partition("-")
    return dict(method=name, detector=detector) if detector else dict(method=name)


def build(config: TrainConfig, env: Optional[envs.Env] = None,
          demos: Optional[Demos] = None) -> Trainer:
    """The trainer for `config.method`. Demos are loaded (and checked) only if the method uses them."""
    env = env or envs.make(config.env, **config.env_overrides())
    if config.uses_demos and demos is None:
        demos = resolve_demos(config, env.observation_size, env.action_size)
    policy_init = None
    if config.method in ("ppo", "ppo_bc"):
        bonus = zero_bonus()
        if config.method == "ppo_bc" and config.bc_epochs > 0:
            policy = make_policy_network(env.observation_size, env.action_size, config.policy_hidden)
            policy_init = make_bc_init(config, policy.apply, demos.obs, demos.action)
    elif config.method == "pofd":
        bonus = make_pofd_bonus(config, demos.pairs())
    elif config.method == "rnd":
        bonus = make_rnd_bonus(config, env.observation_size, config.num_envs)
    else:
        bonus = make_agpo_bonus(config, demos.pairs(), env.observation_size)
    return make_train(config, env, bonus=bonus, policy_init=policy_init)
