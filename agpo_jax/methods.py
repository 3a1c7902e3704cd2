"""From a config to a ready trainer: the method's bonus, its policy init, and the env.

    trainer = build(config)            # loads the env and the demos it needs
    state, metrics = jax.jit(trainer.train)(key, config.hparams())
"""

from __future__ import annotations

from typing import Callable, Dict, Optional

from agpo_jax import envs
from agpo_jax.bonuses import make_agpo_bonus, make_pofd_bonus, make_rnd_bonus, zero_bonus
from agpo_jax.config import TrainConfig
from agpo_jax.demos import Demos, resolve_demos
from agpo_jax.resolve import check_names
from agpo_jax.trainer import Trainer, make_train, pieces
from agpo_jax.trainer.bc import make_bc_init
from agpo_jax.nn.networks import make_policy_network


def method_fields(label: str) -> dict:
    """A method label of the experiment scripts as config fields: "agpo-iforest" ->
    {"method": "agpo", "detector": "iforest"}, "ppo" -> {"method": "ppo"}."""
    name, _, detector = label.partition("-")
    return dict(method=name, detector=detector) if detector else dict(method=name)


def _bonus_and_init(config: TrainConfig, env: envs.Env, demos: Optional[Demos]):
    """The method's Bonus, and its policy init (behaviour cloning for ppo_bc; else None)."""
    if config.uses_demos and demos is None:
        demos = resolve_demos(config, env.observation_size, env.action_size)
    if config.method in ("ppo", "ppo_bc"):
        if config.method == "ppo_bc" and config.bc.bc_epochs > 0:
            policy = make_policy_network(env.observation_size, env.action_size, config.ppo.policy_hidden)
            return zero_bonus(), make_bc_init(config, policy.apply, demos.obs, demos.action)
        return zero_bonus(), None
    if config.method == "pofd":
        return make_pofd_bonus(config, demos.pairs()), None
    if config.method == "rnd":
        return make_rnd_bonus(config, env.observation_size, config.ppo.num_envs), None
    return make_agpo_bonus(config, demos.pairs(), env.observation_size), None


def build(config: TrainConfig, env: Optional[envs.Env] = None,
          demos: Optional[Demos] = None) -> Trainer:
    """The trainer for `config.method`. Demos are loaded (and checked) only if the method uses them."""
    check_names(config)
    env = env or envs.make(config.env)
    bonus, policy_init = _bonus_and_init(config, env, demos)
    return make_train(config, env, bonus=bonus, policy_init=policy_init)


def build_pieces(config: TrainConfig, env: Optional[envs.Env] = None,
                 demos: Optional[Demos] = None) -> Dict[str, Callable]:
    """`trainer.pieces` of the method's trainer: one update's parts, to time them apart."""
    env = env or envs.make(config.env)
    return pieces(config, env, _bonus_and_init(config, env, demos)[0])
