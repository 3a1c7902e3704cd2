"""Demonstrator policies: the trained sources behind a pool, saved with it and reloadable.

File format (`<task>_sources.npz`):
    header             JSON: {"env", "obs_size", "action_size", "policy_hidden",
                       "normalize_observations", "sources": [{"name", "mean_return", ...}]}
    s{k}_leaf{i}       the policy parameters of source k (0 is Source 1), flattened in
                       the order of `jax.tree.leaves` of a freshly initialised network
    s{k}_obs_mean / s{k}_obs_var   the observation normaliser of source k

    policy = load_policy(path, source=0)       # -> SourcePolicy
    act = policy.act                           # obs [..., obs_size] -> action in [-1, 1]
    act_any = policy_act(header)               # ((params, obs_stats), obs) -> action, for
                                               # one compiled rollout of many sources
"""

from __future__ import annotations

import functools
import json
import os
from typing import Any, Dict, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax.demos.dataset import DemoError
from agpo_jax.nn import networks, normalizer
from agpo_jax.nn import make_policy_fn


class SourcePolicy(NamedTuple):
    params: Any                     # the policy network's parameters
    obs_stats: normalizer.RunningStats
    act: Any                        # deterministic obs -> action
    info: Dict[str, Any]            # this source's header entry


def _network(header):
    return networks.make_policy_network(header["obs_size"], header["action_size"],
                                        tuple(header["policy_hidden"]))


def policy_header(env_name: str, env, config, **more) -> Dict[str, Any]:
    """The header fields that rebuild the policies of a run of `config` on `env` (an
    agpo_jax Env; `env_name` is what the policies are scored on), with `more` added."""
    return dict(env=env_name, obs_size=env.observation_size, action_size=env.action_size,
                policy_hidden=list(config.ppo.policy_hidden),
                normalize_observations=config.ppo.normalize_observations, **more)


def policy_act(header: Dict[str, Any]):
    """((params, obs_stats), obs[, key]) -> the mean action, or with a key a sampled one, for
    the policies a header describes (its obs_size, action_size, policy_hidden and
    normalize_observations)."""
    make = make_policy_fn(_network(header).apply, header["normalize_observations"])
    return lambda policy, obs, key=None: make(*policy)(obs, key)


def save_policies(path: str, header: Dict[str, Any], params: Sequence[Any],
                  obs_stats: Sequence[normalizer.RunningStats]) -> None:
    """Writes the sources' policies atomically. header["sources"] describes each, in order."""
    if not len(params) == len(obs_stats) == len(header["sources"]):
        raise ValueError("one params tree, one normaliser and one header entry per source")
    arrays = {"header": np.array(json.dumps(header))}
    for k, (p, stats) in enumerate(zip(params, obs_stats)):
        for i, leaf in enumerate(jax.tree.leaves(p)):
            arrays[f"s{k}_leaf{i}"] = np.asarray(leaf, np.float32)
        arrays[f"s{k}_obs_mean"] = np.asarray(stats.mean, np.float32)
        arrays[f"s{k}_obs_var"] = np.asarray(stats.var, np.float32)
    tmp = f"{path}.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def read_header(path: str) -> Dict[str, Any]:
    if not os.path.exists(path):
        raise DemoError(f"{path}: no such source-policy file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["header"]))
    except (OSError, ValueError, KeyError) as error:  # not an npz, or an npz of other arrays
        raise DemoError(f"{path}: not a source-policy file (an .npz with a header)") from error


def load_policy(path: str, source: int = 0) -> SourcePolicy:
    """Source `source` (0 is Source 1) of a policy file, with its deterministic act function."""
    header = read_header(path)
    if not 0 <= source < len(header["sources"]):
        raise DemoError(f"{path}: has sources 0..{len(header['sources']) - 1}, not {source}")
    network = _network(header)
    template = network.init(jax.random.PRNGKey(0))
    leaves, treedef = jax.tree.flatten(template)
    with np.load(path, allow_pickle=False) as data:
        loaded = []
        for i, leaf in enumerate(leaves):
            name = f"s{source}_leaf{i}"
            if name not in data.files or data[name].shape != leaf.shape:
                raise DemoError(f"{path}: {name} is missing or not of shape {leaf.shape}; the file "
                                f"does not match a policy of hidden sizes {header['policy_hidden']}")
            loaded.append(jnp.asarray(data[name]))
        stats = normalizer.RunningStats(jnp.asarray(data[f"s{source}_obs_mean"]),
                                        jnp.asarray(data[f"s{source}_obs_var"]), jnp.ones(()))
    params = jax.tree.unflatten(treedef, loaded)
    act = functools.partial(policy_act(header), (params, stats))
    return SourcePolicy(params, stats, act, dict(header["sources"][source]))


def reload_check(path: str, collector, key: jax.Array, episodes: int) -> list:
    """Reloads every source of a policy file and compares fresh returns with the recorded ones.

    `collector` is `collect.make_collector(env, policy_act(header), n, episode_length)` with
    n >= episodes. A source passes when its fresh mean lies within 3 standard errors of the
    recorded mean (the two samples' errors combined). Returns one dict per source."""
    from agpo_jax.demos import collect

    checks = []
    for k, recorded in enumerate(read_header(path)["sources"]):
        loaded = load_policy(path, k)
        key, sub = jax.random.split(key)
        r = collect.split_episodes(*collector((loaded.params, loaded.obs_stats), sub)).returns[:episodes]
        noise = np.hypot(recorded["std_return"] / np.sqrt(recorded["episodes"]),
                         r.std() / np.sqrt(len(r)))
        checks.append(dict(source=k + 1, recorded=recorded["mean_return"],
                           reloaded=float(r.mean()), reloaded_std=float(r.std()), episodes=len(r),
                           within_3se=bool(abs(r.mean() - recorded["mean_return"]) <= 3 * noise + 1e-6)))
    return checks


def describe_check(check: dict) -> str:
    return (f"reload Source {check['source']}: {check['reloaded']:9.2f} +- {check['reloaded_std']:7.2f} "
            f"over {check['episodes']} fresh episodes vs recorded {check['recorded']:9.2f} "
            f"({'within' if check['within_3se'] else 'OUTSIDE'} 3 standard errors)")
