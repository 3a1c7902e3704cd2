import jax.numpy as jnp
import numpy as np

from agpo_jax.trainer.gae import compute_brax_advantages, compute_gae


def reference_gae(rewards, values, next_values, terminated, done, gamma, lam):
    """A plain Python loop, step by step."""
    T, B = rewards.shape
    adv = np.zeros((T, B))
    for b in range(B):
        running = 0.0
        for t in reversed(range(T)):
            delta = rewards[t, b] + gamma * (1 - terminated[t, b]) * next_values[t, b] - values[t, b]
            running = delta + gamma * lam * (1 - done[t, b]) * running
            adv[t, b] = running
    return adv, adv + values


def random_unroll(seed, T, B):
    """Random rewards and values, with terminations (10%) and time-outs (15%) mixed in."""
    rng = np.random.default_rng(seed)
    rewards, values, next_values = (rng.normal(size=(T, B)) for _ in range(3))
    terminated = (rng.uniform(size=(T, B)) < 0.1).astype(np.float32)
    truncated = ((rng.uniform(size=(T, B)) < 0.15) & (terminated == 0)).astype(np.float32)
    assert truncated.sum() > 0 and terminated.sum() > 0
    return rewards, values, next_values, terminated, np.maximum(terminated, truncated)


def test_gae_matches_python_loop_with_timeouts_and_terminations():
    rewards, values, next_values, terminated, done = random_unroll(0, 13, 5)
    adv, targets = compute_gae(rewards, values, next_values, terminated, done, 0.97, 0.9)
    ref_adv, ref_targets = reference_gae(rewards, values, next_values, terminated, done, 0.97, 0.9)
    np.testing.assert_allclose(np.asarray(adv), ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(targets), ref_targets, rtol=1e-5, atol=1e-5)


def test_timeout_bootstraps_on_true_next_value():
    # One step that times out: A = r + gamma V(s') - V(s), not r - V(s).
    adv, _ = compute_gae(np.array([[1.0]]), np.array([[0.5]]), np.array([[2.0]]),
                         np.array([[0.0]]), np.array([[1.0]]), 0.9, 0.95)
    assert float(adv[0, 0]) == np.float32(1.0 + 0.9 * 2.0 - 0.5)
    # The same step terminating: no bootstrap.
    adv, _ = compute_gae(np.array([[1.0]]), np.array([[0.5]]), np.array([[2.0]]),
                         np.array([[1.0]]), np.array([[1.0]]), 0.9, 0.95)
    assert float(adv[0, 0]) == np.float32(0.5)


def reference_brax_advantages(rewards, values, next_values, terminated, done, gamma, lam):
    """Brax 0.14's estimator as its losses.compute_gae writes it, step by step: the
    lambda-return v_t, then A_t = r_t + gamma (1 - term_t) v_{t+1} - V_t, with v_{t+1}
    = V(s'_t) where the episode or the unroll ends (we bootstrap a time-out, as GAE does)."""
    T, B = rewards.shape
    _, returns = reference_gae(rewards, values, next_values, terminated, done, gamma, lam)
    adv = np.zeros((T, B))
    for b in range(B):
        for t in range(T):
            following = next_values[t, b] if (t == T - 1 or done[t, b]) else returns[t + 1, b]
            adv[t, b] = rewards[t, b] + gamma * (1 - terminated[t, b]) * following - values[t, b]
    return adv, returns


def test_brax_estimator_matches_python_loop_and_weights_its_tail_by_gamma():
    rewards, values, next_values, terminated, done = random_unroll(1, 11, 6)
    # Within an episode, s'_t is s_{t+1}: V(s'_t) = V(s_{t+1}), as in a real unroll.
    next_values[:-1] = np.where(done[:-1] > 0, next_values[:-1], values[1:])
    args = (rewards, values, next_values, terminated, done, 0.95, 0.9)
    adv, targets = compute_brax_advantages(*args)
    ref_adv, ref_targets = reference_brax_advantages(*args)
    np.testing.assert_allclose(np.asarray(adv), ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(targets), ref_targets, rtol=1e-5, atol=1e-5)
    # Away from episode ends, A_t = delta_t + gamma A^GAE_{t+1}; GAE's is delta_t + gamma lam ...
    gae, _ = reference_gae(*args)
    delta = rewards + 0.95 * (1 - terminated) * next_values - values
    inside = done[:-1] == 0
    np.testing.assert_allclose(np.asarray(adv)[:-1][inside], (delta[:-1] + 0.95 * gae[1:])[inside],
                               rtol=1e-5, atol=1e-5)
    assert not np.allclose(np.asarray(adv), gae)


def test_two_heads_run_the_intrinsic_return_across_episode_ends():
    from agpo_jax.trainer.gae import two_head_advantages
    rng = np.random.default_rng(0)
    T, B = 6, 3
    rewards, values, next_values = (jnp.asarray(rng.normal(size=(T, B, 2)), jnp.float32)
                                    for _ in range(3))
    done = jnp.zeros((T, B)).at[2, 1].set(1.0)
    terminated = done
    adv, targets = two_head_advantages(compute_gae, rewards, values, next_values, terminated,
                                       done, (0.9, 0.99), 0.95, (2.0, 0.5))
    ext = compute_gae(rewards[..., 0], values[..., 0], next_values[..., 0], terminated, done,
                      0.9, 0.95)
    zeros = jnp.zeros((T, B))
    int_ = compute_gae(rewards[..., 1], values[..., 1], next_values[..., 1], zeros, zeros,
                       0.99, 0.95)
    np.testing.assert_allclose(adv, 2.0 * ext[0] + 0.5 * int_[0], rtol=1e-6)
    np.testing.assert_allclose(targets, jnp.stack([ext[1], int_[1]], -1), rtol=1e-6)
    # The episode end at t=2 cuts the extrinsic recursion, not the intrinsic one.
    episodic = compute_gae(rewards[..., 1], values[..., 1], next_values[..., 1], terminated, done,
                           0.99, 0.95)
    assert abs(float(int_[0][2, 1] - episodic[0][2, 1])) > 1e-3
