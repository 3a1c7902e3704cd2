"""Run configuration: a frozen dataclass of static settings, plus traced coefficients.

Counts, shapes and choices (num_envs, method, n_trees, ...) are static: they
fix the compiled program. Coefficients (learning rate, discount, beta, ...) are
collected by `TrainConfig.hparams()` into `HParams`, a pytree of scalars that
`train(key, hparams)` takes as a traced argument, so a sweep can `vmap` over
beta or a learning rate in one program (the rejax split).

Every field is validated in `__post_init__`, before anything compiles, with a
message that names the field and the fix.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, Tuple

import jax.numpy as jnp
from flax import struct

METHODS = ("ppo", "ppo_bc", "pofd", "rnd", "agpo")
# Settings a method brings, under the task's preset and the user's flags: RND's
# advantage coefficients are its paper's (extrinsic 2 : intrinsic 1).
METHOD_DEFAULTS = {"rnd": dict(bonus_scale=1.0, extrinsic_scale=2.0)}
DETECTORS = ("iforest", "ocsvm")
ADVANTAGE_ESTIMATORS = ("gae", "brax")
ENTROPY_ESTIMATORS = ("rollout", "resample")
DEMO_INPUTS = ("state_action", "state")
QUALITY_BUFFERS = ("ring", "reservoir")
# Settings earlier versions had, at the value that meant "off": a config.json that has one
# at that value loads without it; any other value is refused by name.
REMOVED = {"bonus_in_rollout": False, "detector_unroll": False, "solver_iterations": 0,
           "ls_iterations": 0}


@struct.dataclass
class HParams:
    """Traced coefficients; each leaf is a scalar (or [S] under a vmapped sweep)."""

    learning_rate: Any
    discounting: Any
    gae_lambda: Any
    clip_epsilon: Any
    entropy_cost: Any
    value_cost: Any
    reward_scaling: Any
    bonus_scale: Any  # beta for AGPO, lambda for POfD, the intrinsic coefficient for RND
    intrinsic_discounting: Any  # RND's intrinsic return (with rnd_value_head)
    extrinsic_scale: Any  # the extrinsic advantage's coefficient (with rnd_value_head)


_HPARAM_FIELDS = tuple(f.name for f in dataclasses.fields(HParams))


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    # What to run.
    env: str = "maze"
    method: str = "agpo"
    detector: str = "iforest"
    seed: int = 0
    total_steps: int = 2_000_000
    episode_length: int = 0  # 0: the task's own
    # PPO batch, in Brax's terms: each update collects
    # batch_size * num_minibatches / num_envs unrolls of unroll_length steps from num_envs envs.
    num_envs: int = 64
    unroll_length: int = 20
    batch_size: int = 64
    num_minibatches: int = 8
    update_epochs: int = 4
    num_evals: int = 20
    num_eval_envs: int = 32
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
    # The entropy bonus's one-sample estimate of the squashed policy's entropy, at "rollout"
    # (the stored raw action: no gradient through the tanh term) or "resample" (a fresh
    # reparameterised sample in every minibatch, as Brax's loss draws it).
    entropy_estimator: str = "rollout"
    # Traced coefficients (see HParams).
    learning_rate: float = 3e-4
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_cost: float = 1e-3
    value_cost: float = 0.5
    reward_scaling: float = 1.0
    bonus_scale: float = 0.1
    intrinsic_discounting: float = 0.99
    extrinsic_scale: float = 1.0
    # AGPO detectors (Section 4; Algorithm 1).
    refit_every: int = 5
    buffer_size: int = 16_384
    buffer_insert: int = 2_048  # next-states added to the replay per update
    n_trees: int = 100
    sample_size: int = 256
    ocsvm_nu: float = 0.5
    ocsvm_samples: int = 512
    calibrate_scores: bool = True  # map detector scores through their fit data's CDF
    # Ablations of AGPO's choices (agpo_jax/bonuses/agpo.py; experiments/results/agpo_ablations.md).
    demo_inputs: str = "state_action"  # what A_d reads: "state_action" (Eq. 8) or "state"
    demo_action_weight: float = 1.0  # scale of the standardised action in A_d's input
    refit_every_steps: int = 0  # refit A_q every this many env steps; 0: every refit_every updates
    quality_buffer: str = "ring"  # D_q: "ring" (the latest next-states) or "reservoir" (all)
    keep_warmup_rows: bool = True  # keep the initial policy's rows in D_q after its first fit
    normalize_advantages: bool = True  # per minibatch (PPO's usual); false: raw advantages
    # POfD's discriminator and RND's predictor are trained after each rollout for
    # disc_steps / rnd_steps Adam steps of disc_batch / rnd_batch rows. 0 (the default) trains
    # them as their papers do, alongside the policy: one step per PPO minibatch step
    # (update_epochs x num_minibatches), each on a quarter of a minibatch's transitions
    # (CleanRL's RND update_proportion).
    disc_hidden: Tuple[int, ...] = (64, 64)
    disc_steps: int = 0
    disc_learning_rate: float = 3e-4
    disc_batch: int = 0
    rnd_hidden: Tuple[int, ...] = (64, 64)
    rnd_embedding: int = 32
    rnd_steps: int = 0
    rnd_learning_rate: float = 1e-3
    rnd_batch: int = 0
    # RND's own value head for the intrinsic return, non-episodic, with its own discount;
    # the advantages mix as extrinsic_scale * A_E + bonus_scale * A_I (the RND paper's 2 : 1
    # is METHOD_DEFAULTS' rnd entry). False: one head learns from R + bonus_scale * B.
    rnd_value_head: bool = True
    # Behaviour cloning (ppo_bc): Section 5.1.
    bc_epochs: int = 40
    bc_learning_rate: float = 3e-4
    bc_batch: int = 256
    # Demonstrations: a path to an .npz, or "" for the task's shipped default.
    demos: str = ""
    demo_mix: str = ""  # e.g. "5,5,5,5": trajectories per source, drawn from the pool

    def __post_init__(self):
        from agpo_jax import envs  # registry only; builds nothing

        def fail(field, problem, fix):
            raise ValueError(f"config field '{field}': {problem}. {fix}")

        for field in dataclasses.fields(self):  # NaN passes every comparison below
            value = getattr(self, field.name)
            if isinstance(value, float) and not math.isfinite(value):
                fail(field.name, f"must be a finite number, got {value!r}",
                     f"Give a finite value (default {field.default!r}).")
        try:
            envs.check_name(self.env)
        except envs.EnvError as error:
            fail("env", str(error), "Choose a registered env, or brax:NAME / playground:NAME.")
        if self.method not in METHODS:
            fail("method", f"unknown method {self.method!r}", f"Choose one of: {', '.join(METHODS)}.")
        if self.detector not in DETECTORS:
            fail("detector", f"unknown detector {self.detector!r}",
                 f"Choose one of: {', '.join(DETECTORS)}.")
        for name, allowed in (("demo_inputs", DEMO_INPUTS), ("quality_buffer", QUALITY_BUFFERS)):
            if getattr(self, name) not in allowed:
                fail(name, f"unknown choice {getattr(self, name)!r}", f"Choose one of: {', '.join(allowed)}.")
        if not self.demo_action_weight > 0:
            fail("demo_action_weight", f"must be > 0, got {self.demo_action_weight!r}",
                 "Use demo_inputs=state to leave the action out.")
        if self.refit_every_steps < 0:
            fail("refit_every_steps", "must be >= 0", "Use 0 to count refits in updates.")
        if self.advantage_estimator not in ADVANTAGE_ESTIMATORS:
            fail("advantage_estimator", f"unknown estimator {self.advantage_estimator!r}",
                 f"Choose one of: {', '.join(ADVANTAGE_ESTIMATORS)}.")
        if self.entropy_estimator not in ENTROPY_ESTIMATORS:
            fail("entropy_estimator", f"unknown estimator {self.entropy_estimator!r}",
                 f"Choose one of: {', '.join(ENTROPY_ESTIMATORS)}.")
        positive = ("num_envs", "unroll_length", "batch_size", "num_minibatches", "update_epochs",
                    "num_evals", "num_eval_envs", "total_steps", "refit_every", "buffer_size",
                    "buffer_insert", "n_trees", "bc_batch", "rnd_embedding", "ocsvm_samples")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                fail(name, f"must be a positive integer, got {value!r}", "Set it to 1 or more.")
        for name in ("disc_steps", "disc_batch", "rnd_steps", "rnd_batch"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                fail(name, f"must be a non-negative integer, got {value!r}",
                     "Use 0 to match the PPO minibatches.")
        if self.episode_length < 0:
            fail("episode_length", "must be >= 0", "Use 0 for the task's own length.")
        if self.bc_epochs < 0:
            fail("bc_epochs", "must be >= 0", "Use 0 to skip behaviour cloning.")
        if self.sample_size < 2:
            fail("sample_size", f"must be >= 2, got {self.sample_size}", "Use 256, the paper's psi.")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            fail("batch_size", f"batch_size * num_minibatches = {self.batch_size * self.num_minibatches}"
                 f" is not a multiple of num_envs = {self.num_envs}",
                 "Pick num_envs that divides it (Brax's rule), e.g. num_envs = batch_size.")
        if self.buffer_insert > self.buffer_size:
            fail("buffer_insert", f"{self.buffer_insert} exceeds buffer_size {self.buffer_size}",
                 "Insert at most buffer_size next-states per update.")
        if self.total_steps < self.steps_per_update:
            fail("total_steps", f"{self.total_steps} is fewer than one update "
                 f"({self.steps_per_update} env steps)", "Raise total_steps or shrink the batch.")
        if not self.max_grad_norm >= 0:
            fail("max_grad_norm", f"must be >= 0, got {self.max_grad_norm!r}",
                 "Use 0 to turn clipping off, or a positive norm.")
        for name in ("learning_rate", "clip_epsilon", "reward_scaling", "adam_eps",
                     "policy_init_scale", "disc_learning_rate", "rnd_learning_rate", "bc_learning_rate"):
            if not getattr(self, name) > 0:
                fail(name, f"must be > 0, got {getattr(self, name)!r}", "Use a positive value.")
        for name in ("discounting", "gae_lambda", "intrinsic_discounting"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                fail(name, f"must lie in [0, 1], got {getattr(self, name)!r}", "E.g. 0.99 / 0.95.")
        if not 0.0 < self.ocsvm_nu <= 1.0:
            fail("ocsvm_nu", f"must lie in (0, 1], got {self.ocsvm_nu}", "E.g. 0.5.")
        for name in ("entropy_cost", "value_cost", "bonus_scale", "extrinsic_scale"):
            if getattr(self, name) < 0:
                fail(name, f"must be >= 0, got {getattr(self, name)!r}", "Use a non-negative value.")
        if (self.demos or self.demo_mix) and not self.uses_demos:
            fail("demos" if self.demos else "demo_mix",
                 f"method {self.method!r} learns from no demonstrations",
                 "Drop the demo flags, or use ppo_bc, pofd or agpo.")
        if self.demo_mix:
            from agpo_jax.demos import DemoError, parse_mix
            try:
                parse_mix(self.demo_mix)
            except DemoError as error:
                fail("demo_mix", str(error), "Write it as counts per source, e.g. 5,5,5,5, "
                     "or name a Table 3 set, demo1 .. demo5.")

    # Derived counts (static).
    @property
    def unrolls_per_update(self) -> int:
        return self.batch_size * self.num_minibatches // self.num_envs

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.unroll_length * self.unrolls_per_update

    @property
    def updates_per_eval(self) -> int:
        total_updates = max(1, self.total_steps // self.steps_per_update)
        return max(1, total_updates // self.num_evals)

    @property
    def steps_per_eval(self) -> int:
        return self.updates_per_eval * self.steps_per_update

    @property
    def eval_batch(self) -> int:
        """How many evals `train` runs in one batch: the largest divisor of num_evals whose
        envs (eval_batch x num_eval_envs) are no more than the rollout's num_envs.

        An eval is episode_length sequential steps of a small batch, which on a GPU costs
        nearly as much per step as a large one: halfcheetah's took 13-15 s each on an H100
        (experiments/results/bench_train.md, runs 1 and 3). Ten batched should cost little
        more than one (not yet measured on the GPU). Within num_envs, a step of the batch
        steps no more envs than a rollout step does."""
        cap = max(1, self.num_envs // self.num_eval_envs)
        return max(d for d in range(1, self.num_evals + 1) if self.num_evals % d == 0 and d <= cap)

    @property
    def auxiliary_steps(self) -> tuple:
        """(disc_steps, disc_batch, rnd_steps, rnd_batch) with 0s resolved: the PPO update's
        minibatch steps, and a quarter of a minibatch's transitions."""
        steps = self.update_epochs * self.num_minibatches
        rows = max(1, self.batch_size * self.unroll_length // 4)
        return (self.disc_steps or steps, self.disc_batch or rows,
                self.rnd_steps or steps, self.rnd_batch or rows)

    @property
    def intrinsic_value_head(self) -> bool:
        return self.method == "rnd" and self.rnd_value_head

    @property
    def uses_demos(self) -> bool:
        return self.method in ("ppo_bc", "pofd", "agpo")

    def hparams(self) -> HParams:
        return HParams(**{k: jnp.asarray(getattr(self, k), jnp.float32) for k in _HPARAM_FIELDS})

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Dict[str, Any]) -> "TrainConfig":
        known = {f.name: f for f in dataclasses.fields(cls)}
        for name, off in REMOVED.items():
            if name in data and data[name] != off:
                raise ValueError(f"this config sets {name}={data[name]!r}, a setting this "
                                 f"version of agpo_jax no longer has; only {name}={off!r} "
                                 "(its behaviour now) can be loaded.")
        data = {k: v for k, v in data.items() if k not in REMOVED}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"unknown config field(s): {', '.join(unknown)}. "
                             f"Known fields: {', '.join(sorted(known))}.")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)



def parse_field(name: str, text: str) -> Any:
    """A TrainConfig field's value from text (CLI flags, `--set FIELD=VALUE`).

    Booleans take true/false (1/0, yes/no, on/off), tuples comma-separated integers,
    ints also 2e6. Raises ValueError naming the field."""
    known = {f.name: f for f in dataclasses.fields(TrainConfig)}
    if name not in known:
        raise ValueError(f"unknown config field {name!r}")
    default = known[name].default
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
