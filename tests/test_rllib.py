"""RLlib: the batched multi-agent adapter, one PPO iteration on a local Ray, checkpoint ->
evaluate, distributed evaluation (also with a killed worker) and ``--resume`` after a SIGKILL."""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

from splitcbf_env.agents import NearestTaskPolicy, PolicyError
from splitcbf_env.cli import main
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.envs.rllib import SplitCBFMultiAgentEnv, agent_id
from splitcbf_env.training.curve import CURVE_FIELDS
from splitcbf_env.training.evaluate import evaluate
from splitcbf_env.training.rllib_train import latest_rllib_checkpoint

TINY = ["--set", "minibatch_size=600", "--set", "num_epochs=1", "--quiet"]


def test_adapter_agents_leave_once_and_match_the_batched_env():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    options = {"action_mode": "velocity", "randomize": 40.0}
    env = SplitCBFMultiAgentEnv({"scenario": "paper_s1", "num_envs": 3, **options})
    check_multiagent_environments(env)
    ref = BatchedEnv("paper_s1", 3, **options)
    obs, _ = env.reset(seed=7)
    tr = ref.reset(seed=7)
    n = ref.n_robots
    assert set(obs) == {agent_id(e, i) for e in range(3) for i in range(n)}
    live = np.ones(3, dtype=bool)
    left: set[str] = set()
    ended_at = {}
    policy = NearestTaskPolicy(ref)  # full speed to the task: the copies arrive apart
    while live.any():
        actions = policy(tr.obs, tr.info) * live[:, None, None]
        obs, rew, terms, truncs, _ = env.step(
            {agent_id(e, i): actions[e, i] for e in np.flatnonzero(live) for i in range(n)}
        )
        tr = ref.step(actions)
        assert not left & set(obs)  # an agent that left never comes back
        for e in np.flatnonzero(live):
            for i in range(n):
                a = agent_id(e, i)
                np.testing.assert_array_equal(obs[a], tr.obs[e, i])
                assert rew[a] == tr.reward[e, i]
                assert terms[a] == tr.terminated[e] and truncs[a] == tr.truncated[e]
        for e in np.flatnonzero(live & tr.done):
            left |= {agent_id(e, i) for i in range(n)}
            ended_at[e] = int(tr.state.k[e])
        live &= ~tr.done
        assert terms["__all__"] or truncs["__all__"] or live.any()
    assert terms["__all__"] and not truncs["__all__"]  # every copy met its task: terminated
    assert len(set(ended_at.values())) > 1  # the copies ended at different steps
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step({agent_id(0, 0): np.zeros(2)})


@pytest.mark.parametrize("kwargs", [{"scenario": "failure"}, {"failure_rate": 0.05}])
def test_adapter_ignores_actions_of_agents_that_left(kwargs):
    envs = [SplitCBFMultiAgentEnv({"num_envs": 2, "max_cycles": 150, **kwargs}) for _ in "ab"]
    for env in envs:
        env.reset(seed=1)
    left = set()
    while envs[0].agents:
        live = {a: np.full(2, 0.5) for a in envs[0].agents}
        every = dict.fromkeys(envs[1].possible_agents, np.full(2, -1.0)) | live
        a, b = envs[0].step(live), envs[1].step(every)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_equal(x, y)
        assert not left & set(a[0])
        left |= {k for k, v in a[2].items() if v and k != "__all__"}
    assert envs[0].last.state.failed.any() and left
    envs[0].reset(seed=1)
    with pytest.raises(ValueError, match="unknown agent 'copy2_robot0'"):
        envs[0].step({agent_id(2, 0): np.zeros(2)})


def test_adapter_refuses_bad_reset_arguments_and_actions():
    env = SplitCBFMultiAgentEnv({"num_envs": 2})
    with pytest.raises(ValueError, match="options"):
        env.reset(options="junk")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=1.9)
    env.reset(seed=0, options={"unused": 1})
    actions = dict.fromkeys(env.agents, np.zeros(2))
    for bad in (np.array([1j, 0.0]), ["1", "0"], np.zeros(3)):
        with pytest.raises(ValueError, match="copy1_robot2"):
            env.step({**actions, agent_id(1, 2): bad})


@pytest.fixture(scope="module")
def trained(local_ray, tmp_path_factory):
    """One PPO iteration (2400 robot-steps: one episode of 2 copies x 4 robots) on search."""
    out = tmp_path_factory.mktemp("rllib")
    argv = ["train", "--engine", "rllib", "--scenario", "search", "--timesteps", "2400"]
    argv += ["--envs-per-runner", "2", "--out", str(out), *TINY]
    assert main([*argv, "--set", "train_batch_size_per_learner=2400"]) == 0
    return out


def test_one_iteration_writes_what_the_sb3_path_writes(trained):
    config = json.loads((trained / "config.json").read_text())
    assert config["engine"] == "rllib" and config["timesteps_done"] == 2400
    assert config["hyperparameters"]["minibatch_size"] == 600  # --set reached PPO
    assert 0 < config["env_share"] < 1
    curve = (trained / "progress.csv").read_text().splitlines()
    assert curve[0] == ",".join(CURVE_FIELDS)  # the same columns as the sb3 path
    assert curve[1].startswith("2400.0,") and len(curve) == 2
    assert any((trained / "tb" / "rllib_ppo").rglob("events.out.tfevents.*"))
    assert [p.name for p in (trained / "checkpoints").iterdir()] == ["step_000000002400"]
    assert (trained / "model").is_dir()


def test_evaluate_loads_the_rllib_policy_from_folder_or_checkpoint(trained, tmp_path):
    from splitcbf_env.training.rllib_policy import RLlibPolicy

    with pytest.raises(PolicyError, match=r"RLlib checkpoint is a pickle.*--trust-model"):
        evaluate(None, str(trained), 1, 5, quiet=True)  # loading it runs code: opt-in only
    res = evaluate(None, str(trained), 2, 5, trust_model=True)
    assert res["scenario"] == "search" and res["randomize"] == 30.0  # the default for every policy
    step = trained / "checkpoints" / "step_000000002400"
    assert evaluate(None, str(step), 2, 5, trust_model=True)["per_episode"] == res["per_episode"]
    policy = RLlibPolicy(trained)
    obs = np.random.default_rng(0).uniform(-1, 1, (3, 4, policy.module.observation_space.shape[0]))
    actions = policy(obs.astype(np.float32), {})
    assert actions.shape == (3, 4, 2) and np.all(np.abs(actions) <= 1.0)
    np.testing.assert_array_equal(actions, policy(obs.astype(np.float32), {}))
    argv = ["evaluate", "--policy", str(trained), "--episodes", "1", "--no-filter", "--trust-model"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    off = json.loads((tmp_path / "evaluation.json").read_text())
    assert off["safety_filter"] is False and off["summary"]["relaxed_steps"]["max"] == 0


def test_distributed_evaluation_equals_serial(trained):
    serial = evaluate(None, str(trained), 3, 11, trust_model=True)
    remote = evaluate(None, str(trained), 3, 11, workers=2, trust_model=True)
    assert remote["per_episode"] == serial["per_episode"]


def test_a_killed_worker_is_retried_with_the_same_results(local_ray):
    if local_ray.marker.exists():
        local_ray.marker.unlink()
    serial = evaluate("paper_s2", "cbf", 3, 0, randomize=20.0)
    remote = evaluate("paper_s2", "dying_policy:DyingCBF", 3, 0, randomize=20.0, workers=2)
    assert local_ray.marker.exists()  # a worker did die
    assert remote["per_episode"] == serial["per_episode"]


def test_rllib_resume_after_sigkill(local_ray, tmp_path, wait_for):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "splitcbf_env.training.train", "--engine", "rllib"]
    argv += ["--scenario", "search", "--envs-per-runner", "1", "--out", str(out), *TINY]
    argv += ["--timesteps", "6000", "--checkpoint-every", "1200", "--address", local_ray.address]
    argv += ["--set", "train_batch_size_per_learner=1200"]
    log = tmp_path / "train.log"
    with log.open("w") as f:
        proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT)
        wait_for(lambda: latest_rllib_checkpoint(out / "checkpoints") is not None, proc, log)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    killed_at = latest_rllib_checkpoint(out / "checkpoints")[1]
    assert killed_at < 6000
    resume = [sys.executable, "-m", "splitcbf_env.training.train", "--out", str(out), "--resume"]
    resume += ["--timesteps", "6000", "--quiet", "--address", local_ray.address]
    subprocess.run(resume, check=True, capture_output=True)
    config = json.loads((out / "config.json").read_text())
    assert config["engine"] == "rllib" and config["resumed_from"] == killed_at
    assert config["timesteps_done"] >= 6000
    steps = sorted(int(p.name[5:]) for p in (out / "checkpoints").glob("step_*"))
    assert steps[-1] == config["timesteps_done"] and any(s > killed_at for s in steps)
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    timesteps = [float(r.split(",")[0]) for r in rows]
    assert timesteps == sorted(timesteps) and timesteps[-1] == config["timesteps_done"]
    assert not list((out / "checkpoints").glob(".*"))  # no temporary left
