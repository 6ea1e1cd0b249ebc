"""Training and evaluation with stable-baselines3 (installed as ``splitcbf_env.training``).

Needs the ``train`` extra (stable-baselines3, SuperSuit, torch); nothing else in the package
imports this subpackage.
"""
