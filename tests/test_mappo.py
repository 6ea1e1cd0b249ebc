"""RLlib MAPPO: the global state the env hands over, one iteration, the critic's input, resume
and evaluation of the checkpoint."""

import json

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

import splitcbf_env
from splitcbf_env.cli import main
from splitcbf_env.envs.rllib import SplitCBFMultiAgentEnv, agent_id
from splitcbf_env.training.evaluate import evaluate

TINY = ["--set", "minibatch_size=600", "--set", "num_epochs=1", "--quiet"]


def test_global_state_is_the_pettingzoo_state_of_each_copy():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    env = SplitCBFMultiAgentEnv({"scenario": "search", "num_envs": 2, "global_state": True})
    check_multiagent_environments(env)
    pz = splitcbf_env.parallel_env("search")
    obs, _ = env.reset(seed=3)
    pz_obs, _ = pz.reset(seed=4)  # copy 1 of the batch is seeded with 3 + 1
    space = env.observation_spaces[agent_id(1, 0)]
    assert space["state"] == pz.state_space and space["obs"] == pz.observation_space("robot_0")
    for i in range(pz.num_agents):
        mine = obs[agent_id(1, i)]
        assert space.contains(mine)
        np.testing.assert_array_equal(mine["obs"], pz_obs[f"robot_{i}"])
        np.testing.assert_array_equal(mine["state"], pz.state())
    actions = {a: np.full(2, 0.3) for a in env.agents}
    obs = env.step(actions)[0]
    pz.step({a: np.full(2, 0.3) for a in pz.agents})
    np.testing.assert_array_equal(obs[agent_id(1, 2)]["state"], pz.state())
    np.testing.assert_array_equal(env.state()[1], pz.state())
    plain = SplitCBFMultiAgentEnv({"scenario": "search", "num_envs": 2})
    assert isinstance(plain.reset(seed=3)[0][agent_id(0, 0)], np.ndarray)  # off by default


@pytest.fixture(scope="module")
def mappo(local_ray, tmp_path_factory):
    """One MAPPO iteration (2400 robot-steps: one episode of 2 copies x 4 robots) on search."""
    out = tmp_path_factory.mktemp("mappo")
    argv = ["train", "--engine", "rllib", "--algo", "mappo", "--scenario", "search"]
    argv += ["--timesteps", "2400", "--envs-per-runner", "2", "--out", str(out), *TINY]
    assert main([*argv, "--set", "train_batch_size_per_learner=2400"]) == 0
    return out


def test_one_mappo_iteration_writes_the_ppo_outputs(mappo):
    config = json.loads((mappo / "config.json").read_text())
    assert config["engine"] == "rllib" and config["algo"] == "mappo"
    assert config["timesteps_done"] == 2400 and config["seed"] == 0
    assert len((mappo / "progress.csv").read_text().splitlines()) == 2
    assert [p.name for p in (mappo / "checkpoints").iterdir()] == ["step_000000002400"]
    assert any((mappo / "tb" / "rllib_mappo").rglob("events.out.tfevents.*")), sorted(
        map(str, mappo.rglob("*"))
    )
    assert (mappo / "model").is_dir()


def test_the_critic_reads_the_global_state_and_the_actor_the_observation(mappo):
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule

    from splitcbf_env.training.rllib_policy import module_path

    module = RLModule.from_checkpoint(module_path(mappo / "checkpoints" / "step_000000002400"))
    pz = splitcbf_env.parallel_env("search")
    assert module.critic[0].in_features == pz.state_space.shape[0]
    assert module.actor[0].in_features == pz.observation_space("robot_0").shape[0]
    rng = np.random.default_rng(0)
    dims = (pz.observation_space("robot_0").shape[0], pz.state_space.shape[0])
    obs, state = (torch.from_numpy(rng.uniform(-1, 1, (2, n)).astype(np.float32)) for n in dims)
    values = module.compute_values({"obs": {"obs": obs, "state": state}})
    assert values.shape == (2,)
    same = module.compute_values({"obs": {"obs": -obs, "state": state}})
    torch.testing.assert_close(same, values)  # the observation does not reach the critic
    assert not torch.allclose(module.compute_values({"obs": {"obs": obs, "state": -state}}), values)


def test_evaluate_runs_the_mappo_checkpoint(mappo):
    res = evaluate(None, str(mappo), 2, 5, trust_model=True)
    assert res["scenario"] == "search" and len(res["per_episode"]) == 2
    step = mappo / "checkpoints" / "step_000000002400"
    assert evaluate(None, str(step), 2, 5, trust_model=True)["per_episode"] == res["per_episode"]


def test_mappo_resumes_from_its_checkpoint(mappo, tmp_path):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(mappo, out)
    argv = ["train", "--out", str(out), "--resume", "--timesteps", "4800", "--quiet"]
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == "mappo" and config["resumed_from"] == 2400
    assert config["timesteps_done"] == 4800 and config["hyperparameters"]["minibatch_size"] == 600
    assert max(p.name for p in (out / "checkpoints").iterdir()) == "step_000000004800"


def test_the_seed_fixes_the_initial_nets(local_ray):
    from splitcbf_env.config import load_scenario
    from splitcbf_env.training.rllib_train import ppo_config

    tiny = {"minibatch_size": 512}

    def weights(seed):
        config, _ = ppo_config(load_scenario("search"), seed, "coverage", 30.0, 0, 1, tiny, "mappo")
        algo = config.build_algo()
        try:
            return algo.learner_group.get_state()["learner"]["rl_module"]["shared"]
        finally:
            algo.stop()

    first, again, other = weights(3), weights(3), weights(4)
    assert set(first) >= {"critic.0.weight", "actor.0.weight"}
    for key, value in first.items():
        np.testing.assert_array_equal(value, again[key])
    assert not np.array_equal(first["critic.0.weight"], other["critic.0.weight"])
