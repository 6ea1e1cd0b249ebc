"""Environments: the batched core (:mod:`.batched`) and thin adapters over it.

- :mod:`.parallel_env`: PettingZoo parallel (B = 1) and AEC envs;
- :mod:`.gym_env`: a Gymnasium ``Env`` (B = 1) with one joint action for all robots;
- :mod:`.vec_env`: the stable-baselines3 ``VecEnv`` (needs stable-baselines3);
- :mod:`.rllib`: the RLlib ``MultiAgentEnv`` of E copies (needs ray[rllib]).

Nothing is imported here, so using one adapter loads no other trainer's stack.
"""
