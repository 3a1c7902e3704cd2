import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax import envs
from agpo_jax.envs.maze import Maze


def test_registry_names_the_paper_tasks_and_rejects_unknown():
    for name in ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "halfcheetah_sparse",
                 "walker2d_sparse", "cartpole_swingup_sparse", "finger_spin", "cartpole_swingup",
                 "maze"):
        assert name in envs.names()
    with pytest.raises(ValueError, match="unknown env 'nope'"):
        envs.make("nope")


def test_maze_walls_block_and_goal_ends_episode():
    maze = Maze()
    state = maze.reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (2,)
    # Walking straight up from the entrance stops under the bar (y < 42).
    for _ in range(40):
        state = maze.step(state, jnp.array([0.0, 1.0]))
    assert 35.0 < float(state.physics[1]) < 42.0
    # Sliding: pushing up-left against the bar still moves left.
    x_before = float(state.physics[0])
    state = maze.step(state, jnp.array([-1.0, 1.0]))
    assert float(state.physics[0]) < x_before
    # At the goal: reward and done.
    goal_state = state.replace(physics=maze.goal - jnp.array([0.0, 3.0]))
    goal_state = maze.step(goal_state, jnp.array([0.0, 1.0]))
    assert float(goal_state.done) == 1.0
    assert float(goal_state.reward) == pytest.approx(maze.goal_reward - maze.step_cost)


def test_autoreset_keeps_true_final_obs_and_marks_truncation():
    env = envs.wrap(Maze(layout="open"), episode_length=3)
    state = env.reset(jax.random.split(jax.random.PRNGKey(0), 2))
    start_obs = state.obs
    action = jnp.ones((2, 2))
    for t in range(3):
        state = env.step(state, action)
    # Step 3 timed out: done, truncated, and reset to the first obs...
    np.testing.assert_array_equal(np.asarray(state.done), [1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(state.info["truncation"]), [1.0, 1.0])
    np.testing.assert_allclose(np.asarray(state.obs), np.asarray(start_obs))
    # ... while final_obs is where the agent really got to (3 moves of +3 along x and y).
    np.testing.assert_allclose(np.asarray(state.info["final_obs"]),
                               np.asarray(start_obs) + 9.0 / 100.0, rtol=1e-5)
    assert np.all(np.asarray(state.info["steps"]) == 0)
    state = env.step(state, action)
    assert np.all(np.asarray(state.info["truncation"]) == 0.0)


def test_autoreset_on_termination_is_not_truncation():
    maze = Maze(layout="open")
    env = envs.wrap(maze, episode_length=100)
    state = env.reset(jax.random.split(jax.random.PRNGKey(0), 1))
    near_goal = state.replace(physics=(maze.goal - jnp.array([0.0, 3.0]))[None])
    state = env.step(near_goal, jnp.array([[0.0, 1.0]]))
    assert float(state.done[0]) == 1.0 and float(state.info["truncation"][0]) == 0.0


# MJX tasks compile slowly on CPU: CI steps two of them (one Brax, one Playground);
# every task builds and reports its sizes here, and all of them step on the GPU.
EXPECTED_SIZES = {"halfcheetah": (17, 6), "hopper": (11, 3), "reacher": (11, 2), "swimmer": (8, 2),
                  "walker2d": (17, 6), "halfcheetah_sparse": (17, 6), "walker2d_sparse": (17, 6),
                  "cartpole_swingup": (5, 1), "cartpole_swingup_sparse": (5, 1),
                  "finger_spin": (9, 2)}


@pytest.mark.parametrize("name", sorted(EXPECTED_SIZES))
def test_mjx_task_builds_with_expected_sizes(name):
    env = envs.make(name)
    assert (env.observation_size, env.action_size) == EXPECTED_SIZES[name]


def _step_smoke(name, steps=3):
    env = envs.make(name)
    wrapped = envs.wrap(env, episode_length=2)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(wrapped.step)
    for _ in range(steps):
        state = step(state, jnp.full((2, env.action_size), 0.3))
    chex.assert_shape([state.obs, state.info["final_obs"]], (2, env.observation_size))
    chex.assert_shape([state.reward, state.done, state.metrics["task_reward"]], (2,))
    assert np.all(np.isfinite(np.asarray(state.obs)))
    return state


@pytest.mark.slow
def test_sparse_halfcheetah_steps_and_keeps_dense_reward():
    state = _step_smoke("halfcheetah_sparse")
    # The sparse reward is a count of milestones (0 this early); the dense one is not 0.
    assert np.all(np.asarray(state.reward) >= 0)
    assert np.any(np.asarray(state.metrics["task_reward"]) != 0)


@pytest.mark.slow
def test_playground_cartpole_sparse_steps():
    _step_smoke("cartpole_swingup_sparse")


@pytest.mark.gpu
@pytest.mark.parametrize("name", sorted(EXPECTED_SIZES))
def test_every_mjx_task_steps_on_gpu(name):
    _step_smoke(name)
