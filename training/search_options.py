"""The env's search options on the command line: ``--coverage-memory``, the lidar
(``--lidar-rays``, ``--lidar-range``, ``--lidar-fov``), ``--randomize-targets`` and the
reward options ``--coverage-reward``, ``--target-reward`` and ``--robot-reward``.

``train``, ``evaluate`` and ``compare`` take the first four, ``sweep`` ``--randomize-targets``,
``train`` alone the reward weights for newly covered cells and for detected targets and
``--robot-reward`` (per-robot instead of team rewards) (docs/model.md §8, §9.5, §9.7); a
training run records them in ``config.json`` and a resumed run takes them from there. A model
trained with coverage memory or lidar rays observes more than one trained without, so it refuses
an env without the same slots.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.errors import checked_float, non_negative_float, non_negative_int

__all__ = ["NO_SEARCH", "Search", "add_search_args"]

_PLAIN = ObservationConfig()  # the default lidar range and field of view
_REWARD = RewardConfig()  # the default reward weights


@dataclass(frozen=True, slots=True)
class Search:
    """Coverage memory slots (0: none), lidar rays (0: none, their range and field of view),
    random target layouts, the coverage and detection reward weights and per-robot (not team)
    rewards."""

    coverage_memory: int = 0
    randomize_targets: bool = False
    lidar_rays: int = 0
    lidar_range: float = _PLAIN.lidar_range
    lidar_fov: float = _PLAIN.lidar_fov
    coverage_reward: float = _REWARD.coverage
    robot_reward: bool = False
    target_reward: float = _REWARD.target

    @classmethod
    def of(cls, values: Mapping[str, Any] | argparse.Namespace) -> Search:
        """From parsed arguments or a ``config.json`` (missing entries: off)."""
        get = values.get if isinstance(values, Mapping) else vars(values).get
        return cls(
            int(get("coverage_memory", 0) or 0),
            bool(get("randomize_targets", False)),
            int(get("lidar_rays", 0) or 0),
            float(get("lidar_range", _PLAIN.lidar_range)),
            float(get("lidar_fov", _PLAIN.lidar_fov)),
            float(get("coverage_reward", _REWARD.coverage) or _REWARD.coverage),
            bool(get("robot_reward", False)),
            float(get("target_reward", _REWARD.target)),
        )

    def env_options(self) -> dict[str, Any]:
        """The matching :class:`~splitcbf_env.envs.batched.BatchedEnv` keywords."""
        return {
            "observation": ObservationConfig(
                coverage_memory=self.coverage_memory,
                lidar_rays=self.lidar_rays,
                lidar_range=self.lidar_range,
                lidar_fov=self.lidar_fov,
            ),
            "randomize_targets": self.randomize_targets,
            "reward": RewardConfig(
                target=self.target_reward, coverage=self.coverage_reward, team=not self.robot_reward
            ),
        }

    def config(self) -> dict[str, Any]:
        """The entries of a run's ``config.json``."""
        return {
            "coverage_memory": self.coverage_memory,
            "randomize_targets": self.randomize_targets,
            "lidar_rays": self.lidar_rays,
            "lidar_range": self.lidar_range,
            "lidar_fov": self.lidar_fov,
            "coverage_reward": self.coverage_reward,
            "robot_reward": self.robot_reward,
            "target_reward": self.target_reward,
        }


NO_SEARCH = Search()
"""Every option off (the default)."""


def add_search_args(p: argparse.ArgumentParser, memory: bool = True, reward: bool = False) -> None:
    """``--randomize-targets``, with ``memory`` ``--coverage-memory K`` and the lidar, with
    ``reward`` ``--coverage-reward W``, ``--target-reward W`` and ``--robot-reward``."""
    if memory:
        p.add_argument(
            "--coverage-memory",
            type=non_negative_int,
            default=0,
            metavar="K",
            help="observe the K nearest cells the team's coverage grid has not covered "
            "(docs/model.md §9.5; default 0: no coverage memory)",
        )
        p.add_argument(
            "--lidar-rays",
            type=non_negative_int,
            default=0,
            metavar="N",
            help="observe N range-sensor rays: the distance to the first wall, obstacle or "
            "robot along each (docs/model.md §9.7; default 0: no lidar)",
        )
        p.add_argument(
            "--lidar-range",
            type=checked_float(lambda v: ObservationConfig(lidar_range=v).lidar_range),
            default=_PLAIN.lidar_range,
            metavar="R",
            help=f"the rays' range (default {_PLAIN.lidar_range:g})",
        )
        p.add_argument(
            "--lidar-fov",
            type=checked_float(lambda v: ObservationConfig(lidar_fov=v).lidar_fov),
            default=_PLAIN.lidar_fov,
            metavar="RAD",
            help="the rays' field of view about the heading, in radians (default 2 pi)",
        )
    p.add_argument(
        "--randomize-targets",
        action="store_true",
        help="draw the targets uniformly over the map at every reset from the episode's seed",
    )
    if reward:
        p.add_argument(
            "--coverage-reward",
            type=non_negative_float,
            default=_REWARD.coverage,
            metavar="W",
            help="reward W per coverage-grid cell newly covered "
            f"(docs/model.md §8; default {_REWARD.coverage:g})",
        )
        p.add_argument(
            "--target-reward",
            type=non_negative_float,
            default=_REWARD.target,
            metavar="W",
            help=f"reward W per target detected (docs/model.md §8; default {_REWARD.target:g})",
        )
        p.add_argument(
            "--robot-reward",
            action="store_true",
            help="per-robot rewards: each robot is paid for its own detections, tasks, energy "
            "and newly covered cells (docs/model.md §8; default: team rewards)",
        )
