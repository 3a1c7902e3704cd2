"""From the settings a user gives to a checked TrainConfig: the one resolve step.

    config = resolve(dict(env="hopper", method="agpo", num_envs=1024))

Settings layer as TrainConfig's defaults, then the task's preset (agpo_jax/presets.py),
then the method's (config.METHOD_DEFAULTS), then the given ones. The CLI, `agpo_jax.train`
and the experiment scripts all resolve through here. TrainConfig checks each field as it
is built; this step adds the checks that need a registry (the env's name, a demo mix),
so that a bad one is named before anything is built or compiled.
"""

from __future__ import annotations

from typing import Any, Dict

from agpo_jax.config import METHOD_DEFAULTS, TrainConfig


def resolve(given: Dict[str, Any]) -> TrainConfig:
    """The config of `given` (flat setting names) over the preset and method defaults.
    Raises ValueError naming the first bad setting."""
    from agpo_jax.presets import preset

    env = given.get("env", TrainConfig.env)
    check_env(env)
    method = given.get("method", TrainConfig.method)
    config = TrainConfig(**{**preset(env), **METHOD_DEFAULTS.get(method, {}), **given, "env": env})
    check_demo_mix(config)
    return config


def check_env(env: str) -> None:
    from agpo_jax import envs  # the registry only; builds nothing

    try:
        envs.check_name(env)
    except envs.EnvError as error:
        raise ValueError(f"config field 'env': {error}. Choose a registered env, or "
                         "brax:NAME / playground:NAME.") from None


def check_names(config: TrainConfig) -> None:
    """The settings that name something in a registry: the env, and the demo mix."""
    check_env(config.env)
    check_demo_mix(config)


def check_demo_mix(config: TrainConfig) -> None:
    if config.demo.demo_mix:
        from agpo_jax.demos import DemoError, parse_mix

        try:
            parse_mix(config.demo.demo_mix)
        except DemoError as error:
            raise ValueError(f"config field 'demo_mix': {error}. Write it as counts per "
                             "source, e.g. 5,5,5,5, or name a Table 3 set, demo1 .. demo5.") from None
