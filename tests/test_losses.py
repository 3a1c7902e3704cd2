"""PPO's loss, term by term, called directly (agpo_jax.trainer.losses)."""

import jax
import jax.numpy as jnp
import pytest

from agpo_jax.config import TrainConfig
from agpo_jax.nn import networks
from agpo_jax.trainer.losses import LossNetworks, ppo_loss

OBS, ACT, N = 3, 2, 256


@pytest.fixture(scope="module")
def setup():
    policy = networks.make_policy_network(OBS, ACT, (16,), final_scale=1.0)
    value = networks.make_value_network(OBS, (16,))
    k = jax.random.split(jax.random.PRNGKey(0), 6)
    params = {"policy": policy.init(k[0]), "value": value.init(k[1])}
    obs = jax.random.normal(k[2], (N, OBS))
    raw = networks.sample_raw(k[3], policy.apply(params["policy"], obs))
    old_log_prob = networks.log_prob(policy.apply(params["policy"], obs), raw) - 0.05
    advantages = jax.random.normal(k[4], (N,))
    targets = jax.random.normal(k[5], (N,))
    return LossNetworks(policy.apply, value.apply), params, (obs, raw, old_log_prob, advantages,
                                                            targets)


def loss_and_grad(setup, estimator=None, **coefficients):
    nets, params, batch = setup
    nets = nets._replace(entropy_estimator=estimator) if estimator else nets
    hparams = TrainConfig(**coefficients).hparams()
    fn = lambda p: ppo_loss(p, nets, *batch, hparams, jax.random.PRNGKey(1))
    (loss, metrics), grads = jax.value_and_grad(fn, has_aux=True)(params)
    return float(loss), metrics, grads


def test_entropy_term_enters_the_loss_and_its_gradient(setup):
    base, metrics, base_grads = loss_and_grad(setup, entropy_cost=0.0)
    with_entropy, _, grads = loss_and_grad(setup, entropy_cost=0.5)
    entropy = float(metrics["train/entropy"])
    assert abs(entropy) > 0.5
    # L = L_clip + c_v L_V - c_e H: the difference is exactly -c_e H.
    assert with_entropy - base == pytest.approx(-0.5 * entropy, rel=1e-4)
    difference = jax.tree.map(lambda a, b: a - b, grads["policy"], base_grads["policy"])
    size = lambda tree: float(jnp.sqrt(sum(jnp.sum(x ** 2) for x in jax.tree.leaves(tree))))
    assert size(difference) > 0.05 * size(base_grads["policy"])
    # At the stored action, descending the entropy term (-c_e H) widens the policy's
    # Gaussian (the default estimate's pull on the scale is the test below).
    _, _, base_grads = loss_and_grad(setup, "rollout", entropy_cost=0.0)
    _, _, grads = loss_and_grad(setup, "rollout", entropy_cost=0.5)
    difference = jax.tree.map(lambda a, b: a - b, grads["policy"], base_grads["policy"])
    nets, params, batch = setup
    descended = jax.tree.map(lambda p, d: p - 0.1 * d, params["policy"], difference)
    scale = lambda p: float(jnp.mean(jax.nn.softplus(
        jnp.split(nets.policy_apply(p, batch[0]), 2, -1)[1])))
    assert scale(descended) > scale(params["policy"]) * 1.01


def test_value_and_clip_terms(setup):
    no_value, metrics, _ = loss_and_grad(setup, entropy_cost=0.0, value_cost=0.0)
    with_value, _, _ = loss_and_grad(setup, entropy_cost=0.0, value_cost=2.0)
    assert with_value - no_value == pytest.approx(2.0 * float(metrics["train/value_loss"]), rel=1e-4)
    # old log-probs 0.05 below the new ones: the ratio is e^0.05, outside a clip of 0.01.
    tight, _, _ = loss_and_grad(setup, entropy_cost=0.0, value_cost=0.0, clip_epsilon=0.01)
    assert abs(tight - no_value) > 1e-3


def test_raw_advantages_scale_the_policy_gradient(setup):
    """Without per-minibatch normalisation, doubling the advantages doubles the surrogate's
    gradient; with it, the gradient does not change."""
    nets, params, (obs, raw, old, adv, targets) = setup
    hparams = TrainConfig(entropy_cost=0.0, value_cost=0.0).hparams()

    def policy_grad(normalize, scale):
        fn = lambda p: ppo_loss(p, nets._replace(normalize_advantages=normalize), obs, raw, old,
                                scale * adv, targets, hparams, jax.random.PRNGKey(1))[0]
        return jax.grad(fn)(params)["policy"]

    ratio = lambda a, b: jax.tree.map(lambda x, y: float(jnp.linalg.norm(x) / jnp.linalg.norm(y)), a, b)
    for r in jax.tree.leaves(ratio(policy_grad(False, 2.0), policy_grad(False, 1.0))):
        assert r == pytest.approx(2.0, rel=1e-3)
    for r in jax.tree.leaves(ratio(policy_grad(True, 2.0), policy_grad(True, 1.0))):
        assert r == pytest.approx(1.0, rel=1e-3)


def _entropy_gradient_on_scale(scale: float, estimator: str) -> float:
    """d(entropy bonus)/d(pre-softplus scale), averaged over 4,096 draws, mean 0, one dim."""
    raw_scale = jnp.log(jnp.expm1(scale - networks.MIN_SCALE))  # softplus^-1
    logits = jnp.stack([0.0, raw_scale])[None]
    keys = jax.random.split(jax.random.PRNGKey(0), 4096)
    stored = jax.vmap(lambda k: networks.sample_raw(k, logits))(keys)  # the rollout's actions

    def estimate(l, key, raw):
        at = networks.sample_raw(key, l) if estimator == "resample" else raw
        return networks.entropy(l, at).sum()

    grads = jax.vmap(jax.grad(estimate), in_axes=(None, 0, 0))(logits, keys, stored)
    return float(grads[:, 0, 1].mean())


def test_the_default_entropy_bonus_leaves_the_scale_bounded():
    """tanh(N(0, s)) has at most log 2 of entropy, reached at a finite s: the default
    estimate's gradient lowers a large scale and raises a small one. At the stored action
    the tanh term gets no gradient, so the bonus raises every scale, without bound."""
    default = TrainConfig(env="maze").ppo.entropy_estimator
    assert default == "resample"
    assert _entropy_gradient_on_scale(20.0, default) < -0.05
    assert _entropy_gradient_on_scale(0.1, default) > 0.05
    assert _entropy_gradient_on_scale(20.0, "rollout") > 0.04  # d log(s) / d x = 1 / s
