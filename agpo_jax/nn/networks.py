"""Policy and value networks as (init, apply) pairs, and the tanh-squashed Gaussian.

The policy outputs the mean and a softplus scale of a Gaussian over raw
actions u; the env receives tanh(u). Transitions store u, so log-probabilities
are exact: log pi(a|s) = log N(u; mu, sigma) - sum log(1 - tanh(u)^2).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

MIN_SCALE = 1e-3


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    final_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.swish(nn.Dense(width, kernel_init=nn.initializers.lecun_uniform())(x))
        init = nn.initializers.variance_scaling(self.final_scale, "fan_in", "uniform")
        return nn.Dense(self.out, kernel_init=init)(x)


class Network(NamedTuple):
    init: Callable[[jax.Array], Any]
    apply: Callable[[Any, jax.Array], jax.Array]


def make_mlp(obs_size: int, hidden: Sequence[int], out: int, final_scale: float = 1.0) -> Network:
    module = MLP(tuple(hidden), out, final_scale)
    return Network(lambda key: module.init(key, jnp.zeros((1, obs_size))), module.apply)


def make_policy_network(obs_size: int, action_size: int, hidden: Sequence[int],
                        final_scale: float = 0.01) -> Network:
    """Outputs [..., 2 * action_size]: the mean and the pre-softplus scale.

    The last layer's init is variance_scaling(final_scale, fan_in, uniform): 0.01 (our
    default) gives weights a tenth of lecun-uniform's, so every state starts near mean 0
    and scale softplus(0); 1.0 is lecun-uniform, Brax's init."""
    return make_mlp(obs_size, hidden, 2 * action_size, final_scale=final_scale)


def make_value_network(obs_size: int, hidden: Sequence[int], heads: int = 1) -> Network:
    """V(s) [...], or with heads > 1 one value per head [..., heads] (RND's two returns)."""
    net = make_mlp(obs_size, hidden, heads)
    if heads > 1:
        return Network(net.init, net.apply)
    return Network(net.init, lambda params, obs: net.apply(params, obs)[..., 0])


# The tanh-squashed Gaussian over raw actions u.
def split_logits(logits):
    mean, raw_scale = jnp.split(logits, 2, axis=-1)
    return mean, jax.nn.softplus(raw_scale) + MIN_SCALE


def sample_raw(key, logits):
    mean, scale = split_logits(logits)
    return mean + scale * jax.random.normal(key, mean.shape)


def log_tanh_jacobian(raw):
    """log(1 - tanh(u)^2), computed stably."""
    return 2.0 * (jnp.log(2.0) - raw - jax.nn.softplus(-2.0 * raw))


def log_prob(logits, raw):
    """log pi(tanh(u) | s), [...]."""
    mean, scale = split_logits(logits)
    gaussian = -0.5 * ((raw - mean) / scale) ** 2 - jnp.log(scale) - 0.5 * jnp.log(2.0 * jnp.pi)
    return jnp.sum(gaussian - log_tanh_jacobian(raw), axis=-1)


def entropy(logits, raw):
    """Entropy of the squashed policy, estimated at the sampled raw action (as Brax does)."""
    _, scale = split_logits(logits)
    gaussian = jnp.sum(0.5 + 0.5 * jnp.log(2.0 * jnp.pi) + jnp.log(scale), axis=-1)
    return gaussian + jnp.sum(log_tanh_jacobian(raw), axis=-1)


def mode(logits):
    """The deterministic action tanh(mu) used for evaluation."""
    mean, _ = split_logits(logits)
    return jnp.tanh(mean)
