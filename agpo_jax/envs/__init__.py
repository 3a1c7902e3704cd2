"""Task registry, in MuJoCo Playground's shape: `make(name, **overrides)`.

    env = envs.make("maze")                 # pure JAX, the embedded default
    env = envs.make("halfcheetah")          # Brax, backend="mjx"
    env = envs.make("cartpole_swingup_sparse")  # Playground, impl="jax"
    env = envs.make("brax:ant")             # any Brax env, backend="mjx"
    env = envs.make("playground:AcrobotSwingup")  # any Playground env, impl="jax"

`make` returns the single, unbatched env; `envs.wrap(env)` gives the training
stack (episode limit, vmap, auto-reset that keeps the true next observation).
"""

from __future__ import annotations

from typing import Callable, Dict

from agpo_jax.envs.base import Env, State
from agpo_jax.envs.wrappers import (AutoResetWrapper, EpisodeWrapper, FiniteGuard, VmapWrapper,
                                    wrap, wrap_eval)

_REGISTRY: Dict[str, Callable[..., Env]] = {}


def register(name: str, factory: Callable[..., Env]) -> None:
    """Adds a task; `factory(**overrides)` must return an Env."""
    _REGISTRY[name] = factory


class EnvError(ValueError):
    """A task that can't be built (an unknown name, a backend the trainer lacks)."""


PREFIXES = ("brax:", "playground:")


def names() -> list[str]:
    """The registered tasks (any Brax or Playground env also runs as brax:NAME, playground:NAME)."""
    return sorted(_REGISTRY)


def _backend_names(prefix: str) -> list[str]:
    if prefix == "brax:":
        from brax import envs as brax_envs
        return sorted(brax_envs._envs)
    from mujoco_playground import registry
    return list(registry.ALL_ENVS)


def check_name(name: str) -> None:
    """Raises EnvError for a name that is neither registered nor a Brax or Playground env."""
    prefix = next((p for p in PREFIXES if name.startswith(p)), None)
    if prefix is None:
        if name not in _REGISTRY:
            raise EnvError(f"unknown env {name!r}; registered envs are: {', '.join(names())}; "
                           f"or brax:NAME, playground:NAME")
        return
    known = _backend_names(prefix)
    if name[len(prefix):] not in known:
        raise EnvError(f"{prefix[:-1]} has no env {name[len(prefix):]!r}; it has: {', '.join(known)}")


def make(name: str, **overrides) -> Env:
    check_name(name)
    if name.startswith("brax:"):
        return _external(name, lambda: _brax(name[5:])(**overrides))
    if name.startswith("playground:"):
        return _external(name, lambda: _playground(name[11:])(**overrides))
    return _REGISTRY[name](**overrides)


def _external(name: str, build: Callable[[], Env]) -> Env:
    """Builds a Brax or Playground env, turning what it can't run into one EnvError line."""
    try:
        env = build()
    except EnvError:
        raise
    except Exception as error:  # each backend raises its own kinds
        text = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise EnvError(f"{name} does not build on the pure-JAX MJX pipeline "
                       f"(backend='mjx', impl='jax'): {text}") from None
    return env


def _maze(**kw):
    from agpo_jax.envs.maze import Maze
    return Maze(**kw)


def _brax(name):
    def factory(**kw):
        from agpo_jax.envs.mujoco import BraxTask
        return BraxTask(name, **kw)
    return factory


def _sparse(name, unit):
    def factory(**kw):
        from agpo_jax.envs.mujoco import BraxTask, SparseForward
        return SparseForward(BraxTask(name, **kw), unit=unit)
    return factory


def _playground(name):
    def factory(**kw):
        from agpo_jax.envs.dm_control import PlaygroundTask
        return PlaygroundTask(name, **kw)
    return factory


def _probe(cls_name):
    def factory(**kw):
        from agpo_jax.envs import probes
        return getattr(probes, cls_name)(**kw)
    return factory


register("maze", _maze)
register("maze_open", lambda **kw: _maze(layout="open", **kw))
for _name in ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d"):
    register(_name, _brax(_name))
register("halfcheetah_sparse", _sparse("halfcheetah", 15.0))
register("walker2d_sparse", _sparse("walker2d", 1.0))
for _name in ("cartpole_swingup", "cartpole_swingup_sparse", "finger_spin"):
    register(_name, _playground(_name))
register("probe_constant", _probe("ConstantReward"))
register("probe_target", _probe("TargetAction"))

# Brax tasks on the MJX pipeline.
BRAX_TASKS = ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "halfcheetah_sparse",
              "walker2d_sparse")
# Tasks that need MJX (slow to compile on CPU); the rest are pure JAX.
MJX_TASKS = BRAX_TASKS + ("cartpole_swingup", "cartpole_swingup_sparse", "finger_spin")

__all__ = ["BRAX_TASKS", "AutoResetWrapper", "Env", "EnvError", "EpisodeWrapper", "FiniteGuard", "MJX_TASKS", "State", "VmapWrapper",
           "check_name", "make", "names", "register", "wrap", "wrap_eval"]
