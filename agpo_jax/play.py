"""`python -m agpo_jax.play RUN_DIR`: a trained run's policy, evaluated and drawn.

    python -m agpo_jax.play runs/maze_agpo_X                       # return ± std, 10 episodes
    python -m agpo_jax.play runs/maze_agpo_X --episodes 50 --seed 1
    python -m agpo_jax.play runs/maze_agpo_X --picture maze.png     # the maze: paths drawn
    python -m agpo_jax.play runs/halfcheetah_agpo_X --video run.mp4  # MuJoCo tasks (.mp4 .gif .html)
    python -m agpo_jax.play --source halfcheetah:1 --video s1.gif   # a shipped demonstrator
    python -m agpo_jax.play --source CELL_policies.npz:3            # a file's 3rd policy

It loads the run's latest checkpoint (agpo_jax.load_policy), or with `--source TASK:N`
Source N of the task's shipped demonstrators (agpo_jax.demos.policies), or with `--source
FILE.npz:N` the N-th policy of any file of that format (make_demos' sources, the final
policies that experiments/fig5.py keeps beside each cell's record), runs `--episodes`
episodes of the policy's mean action (`--sample`: actions drawn from it, as in training)
on fresh envs in one jitted scan, and prints the task return's mean and std. On the maze
`--picture` draws each episode's path over the walls, the start and the goal. On the
MuJoCo tasks `--video` renders one episode of the same actions (agpo_jax.video: MuJoCo's
renderer, or Brax's HTML viewer for .html).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Optional

import numpy as np


def rollout(env_name: str, policy, episodes: int, key, episode_length: Optional[int] = None,
            sample: bool = False):
    """(task returns [episodes], observations [T + 1, episodes, obs], alive [T + 1, episodes]).
    With `sample` the policy's actions are drawn (policy(obs, key)), else its mean actions."""
    import jax
    import jax.numpy as jnp

    from agpo_jax import envs

    env = envs.make(env_name)
    length = episode_length or env.episode_length
    batched = envs.wrap_eval(env, length)

    @jax.jit
    def run(key):
        state = batched.reset(jax.random.split(key, episodes))

        def step(carry, key):
            state, total, alive = carry
            state = batched.step(state, policy(state.obs, key) if sample else policy(state.obs))
            total = total + alive * state.metrics["task_reward"]
            alive_next = alive * (1.0 - state.done)
            return (state, total, alive_next), (state.obs, alive)  # no auto-reset here

        init = (state, jnp.zeros(episodes), jnp.ones(episodes))
        steps = jax.random.split(jax.random.fold_in(key, 1), length)  # the samples' keys
        (_, total, _), (path, alive) = jax.lax.scan(step, init, steps)
        return total, jnp.concatenate([state.obs[None], path]), jnp.concatenate(
            [jnp.ones((1, episodes)), alive])

    return jax.device_get(run(key))


def draw_maze(path: str, env_name: str, observations, alive, returns) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    from agpo_jax import envs
    from agpo_jax.envs.maze import SIZE

    maze = envs.make(env_name)
    fig, ax = plt.subplots(figsize=(5, 5))
    for x0, y0, x1, y1 in np.asarray(maze.walls):
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.3"))
    ax.add_patch(Circle(np.asarray(maze.goal), maze.goal_radius, color="tab:green", alpha=0.4))
    for i in range(observations.shape[1]):
        steps = int(alive[:, i].sum())
        xy = observations[:steps, i] * SIZE
        ax.plot(xy[:, 0], xy[:, 1], lw=1, alpha=0.8)
    ax.plot(*np.asarray(maze.start), "k^", ms=8, label="start")
    ax.set_xlim(0, SIZE)
    ax.set_ylim(0, SIZE)
    ax.set_aspect("equal")
    ax.set_title(f"{len(returns)} episodes, return {returns.mean():.2f} ± {returns.std():.2f}")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agpo_jax.play",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", nargs="?")
    parser.add_argument("--source", default=None, metavar="TASK:N",
                        help="instead of a run: Source N (1-4) of a task's shipped "
                             "demonstrators, e.g. halfcheetah:1; or FILE.npz:N, the N-th "
                             "policy of a policy file")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="the eval episodes' key")
    parser.add_argument("--policy-seed", type=int, default=0, help="which of the run's seeds")
    parser.add_argument("--step", type=int, default=None, metavar="N",
                        help="the checkpoint saved after eval N (default: the latest; a run "
                             "keeps its last two)")
    parser.add_argument("--picture", default=None, metavar="FILE.png",
                        help="the maze only: draw the episodes' paths")
    parser.add_argument("--video", default=None, metavar="FILE",
                        help="MuJoCo tasks: one episode as .mp4, .gif or .html (Brax's viewer)")
    parser.add_argument("--sample", action="store_true",
                        help="draw the actions from the policy's distribution (the policy the "
                             "training rollouts ran) instead of taking its mean")
    parser.add_argument("--camera", default=None,
                        help="the model's camera for --video (default: 'track' where it has one)")
    args = parser.parse_args(argv)
    fail = lambda message: parser.exit(2, f"{parser.prog}: error: {message}\n")
    if (args.run_dir is None) == (args.source is None):
        fail("give a run folder or --source TASK:N (one of the two)")
    if args.episodes < 1:
        fail("--episodes must be at least 1")
    if args.source:
        (env_name, path, source), episode_length = _source_of(args.source, fail), None
    else:
        env_name, episode_length = _run_of(args.run_dir, fail)
    if args.picture and not env_name.startswith("maze"):
        fail(f"--picture draws maze runs; {env_name} is not one")
    if args.video:
        from agpo_jax import video
        try:
            video.check(args.video, env_name)
        except video.VideoError as error:
            fail(error)
    import jax

    if args.source:
        from agpo_jax.demos import policies
        chosen = policies.load_policy(path, source - 1)
        policy, whose = chosen.act, chosen.info.get("name", f"Source {source}").split(":")[0]
    else:
        from agpo_jax.api import load_policy
        from agpo_jax.checkpoint import CheckpointError
        try:
            policy = load_policy(args.run_dir, seed=args.policy_seed, step=args.step)
        except (CheckpointError, ValueError) as error:
            fail(error)
        whose = f"seed {args.policy_seed}"
    returns, observations, alive = rollout(env_name, policy, args.episodes,
                                           jax.random.PRNGKey(args.seed), episode_length,
                                           sample=args.sample)
    print(f"{env_name}: return {returns.mean():.2f} ± {returns.std():.2f} over {args.episodes} "
          f"episodes ({whose}'s policy, {'sampled' if args.sample else 'deterministic'})")
    if args.picture:
        print(f"paths: {draw_maze(args.picture, env_name, observations, alive, returns)}")
    if args.video:
        print(f"video: {_video(args, env_name, policy, episode_length)}")


def _run_of(run_dir: str, fail):
    """(env name, episode length or None) of a run folder's config.json."""
    config_path = os.path.join(run_dir, "config.json")
    if not os.path.exists(config_path):
        fail(f"{config_path} does not exist; give a run folder")
    with open(config_path) as f:
        saved = json.load(f)
    return saved["env"], saved.get("episode_length") or None


def _source_of(text: str, fail):
    """(env name, policy file, number) of --source TASK:N or FILE.npz:N, checked."""
    from agpo_jax import envs
    from agpo_jax.demos import policies, sources_path

    task, _, number = text.rpartition(":")
    if not task or not number.isdigit():
        fail(f"--source {text}: write it as TASK:N or FILE.npz:N, e.g. halfcheetah:1")
    if task.endswith(".npz"):
        path = task
        if not os.path.exists(path):
            fail(f"--source {text}: {path} does not exist")
        header = policies.read_header(path)
        task, what = header["env"], f"{path} holds policies"
    else:
        try:
            envs.check_name(task)
        except envs.EnvError as error:
            fail(f"--source {text}: {error}")
        path, what = sources_path(task), f"{task} ships Sources"
        if not os.path.exists(path):
            fail(f"--source {text}: no demonstrator policies ship for {task}")
        header = policies.read_header(path)
    count = len(header["sources"])
    if not 1 <= int(number) <= count:
        fail(f"--source {text}: {what} 1..{count}")
    return task, path, int(number)


def _video(args, env_name: str, policy, episode_length) -> str:
    import jax

    from agpo_jax import envs, video

    env = envs.make(env_name)
    try:
        episode = video.record(env, policy, jax.random.PRNGKey(args.seed), episode_length,
                               sample=args.sample)
        return video.write(args.video, env, episode, camera=args.camera)
    except video.VideoError as error:
        sys.exit(f"python -m agpo_jax.play: error: {error}")


if __name__ == "__main__":
    main(sys.argv[1:])
