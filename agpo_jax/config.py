"""Run configuration: what to run, and one group of settings per component.

    config = TrainConfig(env="hopper", method="agpo", num_envs=2048, n_trees=100)
    config.ppo.num_envs, config.agpo.n_trees        # 2048, 100
    config.replace(learning_rate=1e-3)              # any setting, by its name
    state, metrics = train(key, config.hparams())   # the traced coefficients

A TrainConfig holds what to run (env, method, seed, budget, evaluation) and the groups
`ppo`, `agpo`, `pofd`, `rnd`, `bc` and `demo`. Every setting has one name, unique
across the groups: the constructor, `replace`, the CLI's flags and `--set FIELD=VALUE`
take it flat, and code reads it from its group.

Counts, shapes and choices are static: they fix the compiled program. The fields marked
`traced` (learning rate, discount, beta, ...) are collected by `hparams()` into
`HParams`, a pytree of scalars that `train(key, hparams)` takes as a traced argument,
so a sweep can `vmap` over beta or a learning rate in one program (the rejax split).

`validate` checks every field before anything compiles, with a message that names the
field and the fix; names that need a registry (the env, a demo mix) are checked by
`agpo_jax.resolve`, which also layers the task's preset under the user's settings.
`config.json` holds the groups; a flat one of an earlier version loads too.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, Tuple

import jax.numpy as jnp
from flax import struct

METHODS = ("ppo", "ppo_bc", "pofd", "rnd", "agpo")
# Settings a method brings, under the task's preset and the user's flags. RND's advantages
# mix as 2 * A_E + 0.1 * A_I: its paper's extrinsic 2, and the intrinsic coefficient that
# experiments/results/agpo_ablations.md's rule chose from {0.1, 0.3, 1, 3} on the maze and
# sparse cartpole (the paper's 1 was not better on either).
METHOD_DEFAULTS = {"rnd": dict(bonus_scale=0.1, extrinsic_scale=2.0)}
DETECTORS = ("iforest", "ocsvm")
ADVANTAGE_ESTIMATORS = ("gae", "brax")
ENTROPY_ESTIMATORS = ("rollout", "resample")
DEMO_INPUTS = ("state_action", "state")
QUALITY_BUFFERS = ("ring", "reservoir")
# Settings earlier versions had, at the value that meant "off": a config.json that has one
# at that value loads without it; any other value is refused by name.
REMOVED = {"bonus_in_rollout": False, "detector_unroll": False, "solver_iterations": 0,
           "ls_iterations": 0}
# Settings added since records were first written, at the value that is the behaviour
# before them: a record's config without one ran at that value (`with_added`).
ADDED = {"anneal_learning_rate": False}


def with_added(flat: Dict[str, Any]) -> Dict[str, Any]:
    """A record's flat config with every setting it predates at its earlier behaviour."""
    return {**ADDED, **flat}


def traced(default):
    """A coefficient: an HParams leaf, traced in the compiled program."""
    return dataclasses.field(default=default, metadata={"traced": True})


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    # The batch, in Brax's terms: each update collects batch_size * num_minibatches /
    # num_envs unrolls of unroll_length steps from num_envs envs.
    num_envs: int = 64
    unroll_length: int = 20
    batch_size: int = 64
    num_minibatches: int = 8
    update_epochs: int = 4
    policy_hidden: Tuple[int, ...] = (64, 64)
    policy_init_scale: float = 0.01  # variance factor of the policy's last-layer init; 1.0 = Brax's
    value_hidden: Tuple[int, ...] = (64, 64)
    normalize_observations: bool = True
    max_grad_norm: float = 1.0  # global-norm gradient clipping; 0 turns it off (Brax's default)
    adam_eps: float = 1e-5  # Adam's epsilon; optax.adam's default, 1e-8, is what Brax uses
    # Advantages: "gae" (Schulman et al.) or "brax" (Brax 0.14's r + gamma v_{t+1} - V, whose
    # tail is weighted by gamma; agpo_jax.trainer.gae). Brax also recomputes them in every
    # minibatch with the current value net: gae_per_minibatch=true does that.
    advantage_estimator: str = "gae"
    gae_per_minibatch: bool = False
    # The entropy bonus's one-sample estimate of the squashed policy's entropy, at "resample"
    # (a fresh reparameterised sample in every minibatch, as Brax's loss draws it) or
    # "rollout" (the stored raw action). The squashed entropy is bounded (d log 2), so its
    # gradient stops raising the scale at a finite value; at the stored action the tanh
    # term gets no gradient and the bonus raises the scale without bound wherever the
    # reward gives no counter-gradient (experiments/results/entropy.md).
    entropy_estimator: str = "resample"
    normalize_advantages: bool = True  # per minibatch (PPO's usual); false: raw advantages
    # PureJaxRL's anneal_lr: the step size falls linearly over the run, from learning_rate at
    # the first update to learning_rate / N at the last of its N (num_updates). Off: constant,
    # as in Brax's PPO.
    anneal_learning_rate: bool = False
    learning_rate: float = traced(3e-4)
    discounting: float = traced(0.99)
    gae_lambda: float = traced(0.95)
    clip_epsilon: float = traced(0.2)
    entropy_cost: float = traced(1e-3)
    value_cost: float = traced(0.5)
    reward_scaling: float = traced(1.0)


@dataclasses.dataclass(frozen=True)
class AGPOConfig:
    """AGPO's detectors (Section 4; Algorithm 1) and the ablations of its choices
    (agpo_jax/bonuses/agpo.py; experiments/results/agpo_ablations.md)."""

    detector: str = "iforest"
    refit_every: int = 5
    buffer_size: int = 16_384
    buffer_insert: int = 2_048  # next-states added to the replay per update
    n_trees: int = 100
    sample_size: int = 256
    ocsvm_nu: float = 0.5
    ocsvm_samples: int = 512
    # Map detector scores through their fit data's CDF (ours; off: experiments/results/
    # agpo_ablations.md measures it keeping AGPO from the sparse reward).
    calibrate_scores: bool = False
    demo_inputs: str = "state_action"  # what A_d reads: "state_action" (Eq. 8) or "state"
    demo_action_weight: float = 1.0  # scale of the standardised action in A_d's input
    refit_every_steps: int = 0  # refit A_q every this many env steps; 0: every refit_every updates
    # D_q: "reservoir" (a uniform sample of every next-state visited, as the paper's D_q holds
    # them all) or "ring" (the latest next-states; ours, and the default before the ablations).
    quality_buffer: str = "reservoir"
    # Algorithm 1, line 7 empties D_q after the warm-up fit; true keeps those rows (ours).
    keep_warmup_rows: bool = False


@dataclasses.dataclass(frozen=True)
class POfDConfig:
    """The discriminator, trained after each rollout for disc_steps Adam steps of
    disc_batch rows. 0 (the default) trains it as the paper does, alongside the policy:
    one step per PPO minibatch step, each on a quarter of a minibatch's transitions."""

    disc_hidden: Tuple[int, ...] = (64, 64)
    disc_steps: int = 0
    disc_learning_rate: float = 3e-4
    disc_batch: int = 0


@dataclasses.dataclass(frozen=True)
class RNDConfig:
    """The predictor, trained as POfD's discriminator is (rnd_steps, rnd_batch; 0s as
    CleanRL's update_proportion). RND's own value head learns the intrinsic return,
    non-episodic, with its own discount; the advantages mix as extrinsic_scale * A_E +
    bonus_scale * A_I (METHOD_DEFAULTS' rnd entry says which). With
    rnd_value_head=false one head learns from R + bonus_scale * B."""

    rnd_hidden: Tuple[int, ...] = (64, 64)
    rnd_embedding: int = 32
    rnd_steps: int = 0
    rnd_learning_rate: float = 1e-3
    rnd_batch: int = 0
    rnd_value_head: bool = True
    intrinsic_discounting: float = traced(0.99)
    extrinsic_scale: float = traced(1.0)


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """Behaviour cloning before PPO (ppo_bc, Section 5.1)."""

    bc_epochs: int = 40
    bc_learning_rate: float = 3e-4
    bc_batch: int = 256


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    demos: str = ""  # a path to an .npz, or "" for the task's shipped pool
    demo_mix: str = ""  # e.g. "5,5,5,5": trajectories per source, drawn from the pool


GROUPS = {"ppo": PPOConfig, "agpo": AGPOConfig, "pofd": POfDConfig, "rnd": RNDConfig,
          "bc": BCConfig, "demo": DemoConfig}


@dataclasses.dataclass(frozen=True, init=False)
class TrainConfig:
    env: str = "maze"
    method: str = "agpo"
    seed: int = 0
    total_steps: int = 2_000_000
    episode_length: int = 0  # 0: the task's own
    num_evals: int = 20
    num_eval_envs: int = 32
    # beta for AGPO, lambda for POfD, the intrinsic coefficient for RND: T = R + beta * B.
    bonus_scale: float = traced(0.1)
    ppo: PPOConfig = PPOConfig()
    agpo: AGPOConfig = AGPOConfig()
    pofd: POfDConfig = POfDConfig()
    rnd: RNDConfig = RNDConfig()
    bc: BCConfig = BCConfig()
    demo: DemoConfig = DemoConfig()

    def __init__(self, **settings):
        """Settings by their flat names (num_envs=..., n_trees=...), or whole groups
        (ppo=PPOConfig(...)); a flat name wins over its group's value."""
        unknown = sorted(set(settings) - set(FIELDS) - set(GROUPS))
        if unknown:
            raise ValueError(f"unknown config field(s): {', '.join(unknown)}. "
                             f"Known fields: {', '.join(sorted(FIELDS))}.")
        for name, group in GROUPS.items():
            given = settings.get(name, group())
            if not isinstance(given, group):
                raise ValueError(f"config group '{name}' must be a {group.__name__}, "
                                 f"got {type(given).__name__}")
            mine = {k: v for k, v in settings.items() if FIELDS.get(k, (None,))[0] == name}
            object.__setattr__(self, name, dataclasses.replace(given, **mine))
        for field in dataclasses.fields(self):
            if field.name not in GROUPS:
                object.__setattr__(self, field.name, settings.get(field.name, field.default))
        validate(self)

    # Derived counts (static).
    @property
    def unrolls_per_update(self) -> int:
        return self.ppo.batch_size * self.ppo.num_minibatches // self.ppo.num_envs

    @property
    def steps_per_update(self) -> int:
        return self.ppo.num_envs * self.ppo.unroll_length * self.unrolls_per_update

    @property
    def updates_per_eval(self) -> int:
        total_updates = max(1, self.total_steps // self.steps_per_update)
        return max(1, total_updates // self.num_evals)

    @property
    def num_updates(self) -> int:
        """The updates a whole run makes (num_evals chunks of updates_per_eval)."""
        return self.updates_per_eval * self.num_evals

    @property
    def steps_per_eval(self) -> int:
        return self.updates_per_eval * self.steps_per_update

    @property
    def eval_batch(self) -> int:
        """How many evals `train` runs in one batch: the largest divisor of num_evals whose
        envs (eval_batch x num_eval_envs) are no more than the rollout's num_envs.

        An eval is episode_length sequential steps of a small batch, which on a GPU costs
        nearly as much per step as a large one; within num_envs, a step of the batch steps
        no more envs than a rollout step does (experiments/results/bench_train.md)."""
        cap = max(1, self.ppo.num_envs // self.num_eval_envs)
        return max(d for d in range(1, self.num_evals + 1) if self.num_evals % d == 0 and d <= cap)

    @property
    def auxiliary_steps(self) -> tuple:
        """(disc_steps, disc_batch, rnd_steps, rnd_batch) with 0s resolved: the PPO update's
        minibatch steps, and a quarter of a minibatch's transitions."""
        steps = self.ppo.update_epochs * self.ppo.num_minibatches
        rows = max(1, self.ppo.batch_size * self.ppo.unroll_length // 4)
        return (self.pofd.disc_steps or steps, self.pofd.disc_batch or rows,
                self.rnd.rnd_steps or steps, self.rnd.rnd_batch or rows)

    @property
    def intrinsic_value_head(self) -> bool:
        return self.method == "rnd" and self.rnd.rnd_value_head

    @property
    def uses_demos(self) -> bool:
        return self.method in ("ppo_bc", "pofd", "agpo")

    def get(self, name: str) -> Any:
        """A setting by its flat name."""
        group = FIELDS[name][0]
        return getattr(getattr(self, group) if group else self, name)

    def flat(self) -> Dict[str, Any]:
        """Every setting by its flat name."""
        return {name: self.get(name) for name in FIELDS}

    def hparams(self) -> HParams:
        return HParams(**{k: jnp.asarray(self.get(k), jnp.float32) for k in TRACED})

    def replace(self, **changes) -> "TrainConfig":
        return TrainConfig(**{**self.flat(), **changes})

    def to_dict(self) -> Dict[str, Any]:
        """The groups as nested dicts: what config.json holds."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Dict[str, Any]) -> "TrainConfig":
        """From `to_dict`'s nesting, or the flat dict of an earlier version."""
        flat = {}
        for key, value in data.items():
            if key in GROUPS and isinstance(value, dict):
                flat.update(value)
            else:
                flat[key] = value
        for name, off in REMOVED.items():
            if name in flat and flat[name] != off:
                raise ValueError(f"this config sets {name}={flat[name]!r}, a setting this "
                                 f"version of agpo_jax no longer has; only {name}={off!r} "
                                 "(its behaviour now) can be loaded.")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in flat.items()
                      if k not in REMOVED})


def _fields() -> Dict[str, Tuple[Any, dataclasses.Field]]:
    """flat name -> (its group, or None for the top level; the dataclass field)."""
    out = {f.name: (None, f) for f in dataclasses.fields(TrainConfig) if f.name not in GROUPS}
    for group, cls in GROUPS.items():
        for f in dataclasses.fields(cls):
            assert f.name not in out, f"config field {f.name!r} is in two groups"
            out[f.name] = (group, f)
    return out


FIELDS = _fields()
TRACED = tuple(name for name, (_, f) in FIELDS.items() if f.metadata.get("traced"))
# Traced coefficients; each leaf is a scalar (or [S] under a vmapped sweep).
HParams = struct.dataclass(type("HParams", (), {"__annotations__": {n: Any for n in TRACED},
                                                 "__module__": __name__}))


def validate(config: TrainConfig) -> None:
    """Raises ValueError naming the first bad field and the fix."""

    def fail(field, problem, fix):
        raise ValueError(f"config field '{field}': {problem}. {fix}")

    values = config.flat()
    for name, value in values.items():  # NaN passes every comparison below
        if isinstance(value, float) and not math.isfinite(value):
            fail(name, f"must be a finite number, got {value!r}",
                 f"Give a finite value (default {FIELDS[name][1].default!r}).")
    choices = (("method", "method", METHODS), ("detector", "detector", DETECTORS),
               ("demo_inputs", "choice", DEMO_INPUTS), ("quality_buffer", "choice", QUALITY_BUFFERS),
               ("advantage_estimator", "estimator", ADVANTAGE_ESTIMATORS),
               ("entropy_estimator", "estimator", ENTROPY_ESTIMATORS))
    for name, kind, allowed in choices:
        if values[name] not in allowed:
            fail(name, f"unknown {kind} {values[name]!r}", f"Choose one of: {', '.join(allowed)}.")
    positive = ("num_envs", "unroll_length", "batch_size", "num_minibatches", "update_epochs",
                "num_evals", "num_eval_envs", "total_steps", "refit_every", "buffer_size",
                "buffer_insert", "n_trees", "bc_batch", "rnd_embedding", "ocsvm_samples")
    for name in positive:
        if not isinstance(values[name], int) or isinstance(values[name], bool) or values[name] < 1:
            fail(name, f"must be a positive integer, got {values[name]!r}", "Set it to 1 or more.")
    for name in ("disc_steps", "disc_batch", "rnd_steps", "rnd_batch"):
        if not isinstance(values[name], int) or isinstance(values[name], bool) or values[name] < 0:
            fail(name, f"must be a non-negative integer, got {values[name]!r}",
                 "Use 0 to match the PPO minibatches.")
    for name, fix in (("episode_length", "Use 0 for the task's own length."),
                      ("bc_epochs", "Use 0 to skip behaviour cloning."),
                      ("refit_every_steps", "Use 0 to count refits in updates."),
                      ("max_grad_norm", "Use 0 to turn clipping off, or a positive norm."),
                      ("entropy_cost", "Use a non-negative value."),
                      ("value_cost", "Use a non-negative value."),
                      ("bonus_scale", "Use a non-negative value."),
                      ("extrinsic_scale", "Use a non-negative value.")):
        if not values[name] >= 0:
            fail(name, f"must be >= 0, got {values[name]!r}", fix)
    for name in ("learning_rate", "clip_epsilon", "reward_scaling", "adam_eps", "policy_init_scale",
                 "disc_learning_rate", "rnd_learning_rate", "bc_learning_rate"):
        if not values[name] > 0:
            fail(name, f"must be > 0, got {values[name]!r}", "Use a positive value.")
    if not values["demo_action_weight"] > 0:
        fail("demo_action_weight", f"must be > 0, got {values['demo_action_weight']!r}",
             "Use demo_inputs=state to leave the action out.")
    for name in ("discounting", "gae_lambda", "intrinsic_discounting"):
        if not 0.0 <= values[name] <= 1.0:
            fail(name, f"must lie in [0, 1], got {values[name]!r}", "E.g. 0.99 / 0.95.")
    if not 0.0 < values["ocsvm_nu"] <= 1.0:
        fail("ocsvm_nu", f"must lie in (0, 1], got {values['ocsvm_nu']}", "E.g. 0.5.")
    if values["sample_size"] < 2:
        fail("sample_size", f"must be >= 2, got {values['sample_size']}", "Use 256, the paper's psi.")
    _validate_across(config, fail)


def _validate_across(config: TrainConfig, fail) -> None:
    """The checks that tie fields of several groups together."""
    ppo = config.ppo
    if (ppo.batch_size * ppo.num_minibatches) % ppo.num_envs:
        fail("batch_size", f"batch_size * num_minibatches = {ppo.batch_size * ppo.num_minibatches}"
             f" is not a multiple of num_envs = {ppo.num_envs}",
             "Pick num_envs that divides it (Brax's rule), e.g. num_envs = batch_size.")
    if config.agpo.buffer_insert > config.agpo.buffer_size:
        fail("buffer_insert", f"{config.agpo.buffer_insert} exceeds buffer_size "
             f"{config.agpo.buffer_size}", "Insert at most buffer_size next-states per update.")
    if config.total_steps < config.steps_per_update:
        fail("total_steps", f"{config.total_steps} is fewer than one update "
             f"({config.steps_per_update} env steps)", "Raise total_steps or shrink the batch.")
    demo = config.demo
    if (demo.demos or demo.demo_mix) and not config.uses_demos:
        fail("demos" if demo.demos else "demo_mix",
             f"method {config.method!r} learns from no demonstrations",
             "Drop the demo flags, or use ppo_bc, pofd or agpo.")


def parse_field(name: str, text: str) -> Any:
    """A TrainConfig field's value from text (CLI flags, `--set FIELD=VALUE`).

    Booleans take true/false (1/0, yes/no, on/off), tuples comma-separated integers,
    ints also 2e6. Raises ValueError naming the field."""
    if name not in FIELDS:
        raise ValueError(f"unknown config field {name!r}")
    default = FIELDS[name][1].default
    if isinstance(default, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{name}: expected true/false, got {text!r}")
    if isinstance(default, tuple):
        try:
            return tuple(int(x) for x in text.split(",") if x)
        except ValueError:
            raise ValueError(f"{name}: expected comma-separated integers, got {text!r}") from None
    try:
        return type(default)(float(text)) if isinstance(default, int) and "e" in text.lower() \
            else type(default)(text)
    except ValueError:
        raise ValueError(f"{name}: expected {type(default).__name__}, got {text!r}") from None


def parse_assignments(items) -> Dict[str, Any]:
    """["FIELD=VALUE", ...] -> {field: value}, each parsed by `parse_field`."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"{item!r}: write it as FIELD=VALUE")
        out[name] = parse_field(name, text)
    return out
