"""Bonuses the trainer adds to the env reward, one file per method.

    base.py  - the Bonus interface (init, warmup, compute, update) and the zero bonus
    agpo.py  - AGPO, B = A_q(s') (1 - A_d(s, a))
    pofd.py  - POfD's discriminator bonus, -log D(s, a)
    rnd.py   - Random Network Distillation
"""

from agpo_jax.bonuses.agpo import make_agpo_bonus
from agpo_jax.bonuses.base import Bonus, BonusBatch, zero_bonus
from agpo_jax.bonuses.pofd import make_pofd_bonus
from agpo_jax.bonuses.rnd import make_rnd_bonus

__all__ = ["Bonus", "BonusBatch", "make_agpo_bonus", "make_pofd_bonus", "make_rnd_bonus",
           "zero_bonus"]
