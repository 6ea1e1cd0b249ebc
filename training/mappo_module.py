"""The MAPPO RLModule: a shared actor on each robot's observation, a critic on the global state.

Centralised training, decentralised execution: the env (``global_state=True``,
:class:`~splitcbf_env.envs.rllib.SplitCBFMultiAgentEnv`) hands every agent a dict with its own
observation (``"obs"``, D) and its copy's global state (``"state"``, N x D, the PettingZoo env's
``state()``). The actor reads only ``"obs"``; the value function, which only PPO's learner uses
(advantages and the value loss), reads only ``"state"``. Env runners build the module without its
critic (RLlib's inference-only mode), and so does evaluation: acting needs no global state.
"""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI, ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from torch import nn

__all__ = ["MAPPOModule", "mlp"]

_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


def mlp(inputs: int, hidden: list[int], outputs: int, activation: str) -> nn.Sequential:
    """A fully connected net ``inputs -> hidden... -> outputs`` (linear output layer)."""
    if activation not in _ACTIVATIONS:
        raise ValueError(
            f"fcnet_activation must be one of {sorted(_ACTIVATIONS)}, got {activation}"
        )
    sizes = [inputs, *hidden]
    layers: list[nn.Module] = []
    for a, b in pairwise(sizes):
        layers += [nn.Linear(a, b), _ACTIVATIONS[activation]()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], outputs))


class MAPPOModule(TorchRLModule, ValueFunctionAPI, InferenceOnlyAPI):
    """Actor ``obs -> (mean, log std)`` of a diagonal Gaussian, critic ``state -> value``.

    ``model_config``: ``fcnet_hiddens`` and ``fcnet_activation`` (``tanh`` or ``relu``), the same
    keys and defaults as the PPO path's network, for both nets.
    """

    def setup(self) -> None:
        """Build the actor and the critic (RLlib drops the critic of an inference-only module)."""
        config: Any = self.model_config  # RLlib types it loosely; the trainer fills both keys
        hidden, activation = list(config["fcnet_hiddens"]), config["fcnet_activation"]
        spaces: Any = self.observation_space
        obs, state = spaces["obs"], spaces["state"]
        action: Any = self.action_space
        outputs = 2 * action.shape[0]
        self.actor = mlp(obs.shape[0], hidden, outputs, activation)
        self.critic = mlp(state.shape[0], hidden, 1, activation)

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        """The action distribution's inputs from each agent's own observation."""
        return {Columns.ACTION_DIST_INPUTS: self.actor(batch[Columns.OBS]["obs"])}

    def compute_values(self, batch: dict[str, Any], embeddings: Any | None = None) -> torch.Tensor:
        """The value of the global state ``(batch,)`` (``embeddings`` are not used)."""
        return self.critic(batch[Columns.OBS]["state"]).squeeze(-1)

    def get_non_inference_attributes(self) -> list[str]:
        """The critic: acting never needs it."""
        return ["critic"]
