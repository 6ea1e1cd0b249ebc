"""BenchMARL MAPPO on a custom task: the PettingZoo env as a BenchMARL ``TaskClass``.

BenchMARL 1.5 pins ``torchrl < 0.12`` (this package's test extra has a newer torchrl), so it runs
in its own virtual environment: ``pip install torch==2.13.0``, then ``pip install -c c.txt
benchmarl==1.5.2 -e .`` with ``torch==2.13.0`` in ``c.txt`` (else its torchvision pulls a CUDA
torch; ``.ci/run`` does this and runs ``--tiny``). The task wraps ``splitcbf_env.parallel_env`` in TorchRL's
``PettingZooWrapper`` (one group ``robot``, continuous actions, ``use_mask=True`` so a failed
robot is masked out: scenario ``failure``, robot 1 stops at 5 s) and hands BenchMARL its specs;
``MappoConfig`` and ``MlpConfig`` are BenchMARL's defaults. ``--tiny`` runs one iteration of one
150-step episode (past the failure) and one evaluation episode (what CI runs). Run times, each
measured once under load from other jobs on the 2-core project machine: 492 s for the default
budget (load average 3-5), 149 s for ``--tiny`` (load average near 12)::

    python examples/benchmarl_mappo.py --iterations 5
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from collections.abc import Callable

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import splitcbf_env


class SplitCBFTask(TaskClass):
    """A scenario of splitcbf-env as a BenchMARL task; ``config``: ``parallel_env`` keywords."""

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: str
    ) -> Callable[[], EnvBase]:
        """One env per call (BenchMARL batches them in a ``SerialEnv`` of ``num_envs``)."""

        def make() -> EnvBase:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
                return PettingZooWrapper(
                    env=splitcbf_env.parallel_env(**self.config),
                    group_map=None,
                    use_mask=True,
                    done_on_any=False,
                    categorical_actions=False,
                    seed=seed,
                    device=device,
                )

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.max_cycles

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _group_entries(self, env: EnvBase, key: str) -> Composite:
        """``env.observation_spec`` with only ``(group, key)`` kept in every group."""
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for name in list(spec[group].keys()):
                if name != key:
                    del spec[group][name]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "info")

    def state_spec(self, env: EnvBase) -> None:
        return None  # MAPPO's critic then reads every robot's observation

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "splitcbf"


def main(argv: list[str] | None = None) -> float:
    """Train; return (and print) the mean return of the last iteration's finished episodes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--frames", type=int, default=2000, help="frames per iteration")
    parser.add_argument("--tiny", action="store_true", help="one iteration: one 150-step episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    iterations, frames = (1, 150) if args.tiny else (args.iterations, args.frames)
    episode = {"max_cycles": 150} if args.tiny else {}
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = iterations
    config.max_n_frames = None
    config.on_policy_collected_frames_per_batch = frames
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_minibatch_size = min(frames, 400)
    config.on_policy_n_minibatch_iters = 1 if args.tiny else 10
    config.evaluation_interval = frames * iterations
    config.evaluation_episodes = 1
    config.render = False
    config.loggers = ["csv"]
    config.save_folder = tempfile.mkdtemp(prefix="benchmarl_")
    experiment = Experiment(
        task=SplitCBFTask("failure", {"scenario": "failure", "randomize": 20.0, **episode}),
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=config,
    )
    experiment.run()
    print(f"{experiment.total_frames} frames; mean episode return {experiment.mean_return:.3f}")
    print(f"BenchMARL's logs (the evaluation's among them): {config.save_folder}")
    return float(experiment.mean_return)


if __name__ == "__main__":
    main()
