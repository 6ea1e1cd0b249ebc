"""Baseline policies for the splitcbf env (installed as ``splitcbf_env.agents``).

Every policy follows :class:`Policy`: ``policy(observations, infos) -> actions`` over dicts keyed
by agent, plus ``reset(seed)``.
"""

from .adversarial import AdversarialPolicy
from .base import Policy, rollout
from .cbf import CBFBaseline
from .nearest import NearestTaskPolicy
from .random_policy import RandomPolicy

__all__ = [
    "AdversarialPolicy",
    "CBFBaseline",
    "NearestTaskPolicy",
    "Policy",
    "RandomPolicy",
    "rollout",
]
