"""Baseline policies for the splitcbf env (installed as ``splitcbf_env.agents``).

Every policy follows :class:`Policy`: ``policy(obs, info) -> actions`` on the batched arrays
(``(B, N, D)`` observations, the numeric infos, ``(B, N, 2)`` actions) plus ``reset(seed)``;
:class:`DictPolicy` serves PettingZoo's dicts; :func:`make_policy` builds one from a name, a model
path or ``module:Class``; :func:`rollout` is the one episode loop.
"""

from .adversarial import AdversarialPolicy
from .base import DictPolicy, EnvPolicy, Policy, core_env, rollout
from .cbf import CBFBaseline
from .frontier import FrontierPolicy
from .nearest import NearestTaskPolicy
from .oracle import OraclePolicy
from .random_policy import RandomPolicy
from .registry import POLICIES, PolicyError, make_policy, policy_action_mode

__all__ = [
    "POLICIES",
    "AdversarialPolicy",
    "CBFBaseline",
    "DictPolicy",
    "EnvPolicy",
    "FrontierPolicy",
    "NearestTaskPolicy",
    "OraclePolicy",
    "Policy",
    "PolicyError",
    "RandomPolicy",
    "core_env",
    "make_policy",
    "policy_action_mode",
    "rollout",
]
