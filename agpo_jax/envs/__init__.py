"""Task registry, in MuJoCo Playground's shape: `make(name, **overrides)`.

    env = envs.make("maze")                 # pure JAX, the embedded default
    env = envs.make("halfcheetah")          # Brax, backend="mjx"
    env = envs.make("cartpole_swingup_sparse")  # Playground, impl="jax"

`make` returns the single, unbatched env; `envs.wrap(env)` gives the training
stack (episode limit, vmap, auto-reset that keeps the true next observation).
"""

from __future__ import annotations

from typing import Callable, Dict

from agpo_jax.envs.base import Env, State
from agpo_jax.envs.wrappers import AutoResetWrapper, EpisodeWrapper, FiniteGuard, VmapWrapper, wrap

_REGISTRY: Dict[str, Callable[..., Env]] = {}


def register(name: str, factory: Callable[..., Env]) -> None:
    """Adds a task; `factory(**overrides)` must return an Env."""
    _REGISTRY[name] = factory


def names() -> list[str]:
    return sorted(_REGISTRY)


def make(name: str, **overrides) -> Env:
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; registered envs are: {', '.join(names())}.")
    return _REGISTRY[name](**overrides)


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

# Brax tasks on the MJX pipeline (they take solver_iterations= and ls_iterations=).
BRAX_TASKS = ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "halfcheetah_sparse",
              "walker2d_sparse")
# Tasks that need MJX (slow to compile on CPU); the rest are pure JAX.
MJX_TASKS = BRAX_TASKS + ("cartpole_swingup", "cartpole_swingup_sparse", "finger_spin")

__all__ = ["BRAX_TASKS", "AutoResetWrapper", "Env", "EpisodeWrapper", "FiniteGuard", "MJX_TASKS", "State", "VmapWrapper",
           "make", "names", "register", "wrap"]
