"""PettingZoo parallel environment: the task-deadline world with the split-CBF safety filter.

| property | value |
|---|---|
| API | PettingZoo Parallel (``parallel_env``); AEC via ``env()`` / ``raw_env()`` |
| agents | ``robot_0 ... robot_{N-1}``, all alive until the episode ends |
| action space | ``Box(-1, 1, (2,), float32)`` for every robot |
| observation space | ``Box(-1, 1, (D,), float32)``, D = 5 + 6 M + 3 K_team + 4 K_obs + 3 K_tgt |
| state | ``Box(-1, 1, (N * D,), float32)``: all observations concatenated |

**Actions.** ``action_mode="coverage"`` (default): the action is the coverage velocity of eq. 13,
``p3 a / (2 p1)`` with a = the proposed coverage gradient, in units of v_max; the reference is
``u_ref = v_max * action + deadline_pull`` (the p2 term of eq. 13) and eq. 19 filters it, so the
deadline stays enforced whatever the policy proposes. ``action_mode="velocity"``: the action is a
nominal velocity in units of v_max, and the filter returns the closest safe velocity. Actions
are float64-accepted; finite out-of-range actions are clipped to [-1, 1] and flagged
(``info["action_clipped"]``); NaN/inf, wrong shapes, unknown or missing agents raise ``ValueError``
naming the agent.

**Observations** (see :mod:`splitcbf_env.core.observations` for the field-by-field layout): own
position and velocity, time left, per task (relative position, h, own alpha, satisfied,
warning), the K nearest teammates, sensed obstacles and sensed undetected targets (padded, with
a present flag).

**Rewards**: :mod:`splitcbf_env.core.rewards` (team reward by default).

**Episode end**: terminated when every task is satisfied or missed and every target is
detected; truncated after ``max_cycles`` steps (default horizon / dt).

**Infos** (fresh objects every step, no wall-clock values): ``tasks_satisfied``,
``deadline_missed``, ``deadline_warning`` (M bools), ``alpha``, ``h`` (M floats, the robot's own
coefficient and eq. 6 value), ``u_nominal``, ``u_safe`` (2 floats, physical units),
``filter_status`` (``ok``/``relaxed``/``fallback``), ``slack`` (largest row slack), ``relaxed``
(names of relaxed rows), ``collision`` (bool), ``action_clipped`` (bool), ``coverage_grad``
(dH/dx over sensed targets, 2 floats), ``targets_detected`` (team total).
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from ..config import Scenario, load_scenario
from ..core.nominal import coverage_gradient, deadline_pull
from ..core.observations import ObservationConfig, observation_size, observe
from ..core.rewards import RewardConfig, rewards
from ..core.world import World, WorldState, initial_state
from ..engine import Backend, StepOutput, step
from ..safety.problem import STATUS_NAMES
from ..types import FloatArray

__all__ = ["ACTION_MODES", "SplitCBFParallelEnv"]

ACTION_MODES = ("coverage", "velocity")


class SplitCBFParallelEnv(ParallelEnv):
    """The split-CBF task-deadline world as a PettingZoo ``ParallelEnv`` (see module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        action_mode: ``"coverage"`` or ``"velocity"``.
        safety_filter: apply the CBF-QP filter (default); ``False`` is for ablations only and
            applies the reference clipped to the speed disc.
        backend: ``"exact"`` or ``"qpsolvers"``; solver: qpsolvers solver name.
        max_cycles: steps before truncation (default ``round(horizon / dt)``).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        randomize: radius (scenario length units) of a uniform perturbation of every robot's
            start, drawn from the env's seeded RNG at each reset; 0 keeps the scenario's starts.
        observation: neighbour slot counts; reward: reward weights.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "splitcbf_v0",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(
        self,
        scenario: str | Scenario = "paper_s1",
        action_mode: str = "coverage",
        safety_filter: bool = True,
        backend: Backend = "exact",
        solver: str = "osqp",
        max_cycles: int | None = None,
        render_mode: str | None = None,
        randomize: float = 0.0,
        observation: ObservationConfig | None = None,
        reward: RewardConfig | None = None,
    ) -> None:
        """Validate the options and build the spaces (see class docstring)."""
        self.scenario = load_scenario(scenario)
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if backend not in ("exact", "qpsolvers"):
            raise ValueError(f"backend must be 'exact' or 'qpsolvers', got {backend!r}")
        if not isinstance(safety_filter, bool):
            raise TypeError(f"safety_filter must be a bool, got {safety_filter!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None,"
                f" got {render_mode!r}"
            )
        if not (isinstance(randomize, int | float) and np.isfinite(randomize) and randomize >= 0):
            raise ValueError(f"randomize must be a finite number >= 0, got {randomize!r}")
        self.action_mode = action_mode
        self.safety_filter = safety_filter
        self.backend: Backend = backend
        self.solver = solver
        self.max_cycles = self.scenario.steps if max_cycles is None else max_cycles
        self._check_max_cycles()
        self.render_mode = render_mode
        self.randomize = float(randomize)
        self.obs_config = observation or ObservationConfig()
        self.reward_config = reward or RewardConfig()
        self.world = World.from_scenario(self.scenario)
        self.possible_agents = [f"robot_{i}" for i in range(self.world.n_robots)]
        self.agents: list[str] = []
        self._dim = observation_size(self.world, self.obs_config)
        self._np_random, _ = seeding.np_random(None)
        self._state: WorldState | None = None
        self._renderer: Any = None
        self._last: dict[str, Any] = {}

    def _check_max_cycles(self) -> None:
        mc = self.max_cycles
        if isinstance(mc, bool) or not isinstance(mc, int | np.integer) or mc <= 0:
            raise ValueError(f"max_cycles must be a positive int, got {mc!r}")

    @functools.cache  # parallel_api_test checks the identity of returned spaces (B019 off)
    def observation_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (D,), float32)``, the same for every robot."""
        return spaces.Box(-1.0, 1.0, (self._dim,), np.float32)

    @functools.cache  # parallel_api_test checks the identity of returned spaces (B019 off)
    def action_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (2,), float32)``, the same for every robot."""
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    @property
    def world_state(self) -> WorldState:
        """The current batched (B = 1) world state; raises before ``reset``."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    def _start_positions(self) -> FloatArray:
        x0 = self.world.x0
        if self.randomize == 0.0:
            return x0.copy()
        for _ in range(1000):
            ang = self._np_random.uniform(0, 2 * np.pi, len(x0))
            rad = self.randomize * np.sqrt(self._np_random.uniform(0, 1, len(x0)))
            x = x0 + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
            if self._valid_start(x):
                return x
        raise RuntimeError(
            f"no valid randomized start found in 1000 draws (randomize="
            f"{self.randomize}); lower randomize"
        )

    def _valid_start(self, x: FloatArray) -> bool:
        w, s = self.world, self.scenario
        d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(len(x)) * 1e9
        if np.any(d < w.radius[:, None] + w.radius[None] + 1e-6):
            return False
        if len(w.obstacle_radius):
            do = np.linalg.norm(x[:, None] - w.obstacle_center[None], axis=-1)
            if np.any(do <= w.radius[:, None] + w.obstacle_radius[None]):
                return False
        if s.connectivity is not None:
            dc = np.linalg.norm(x - np.asarray(s.connectivity.center), axis=-1)
            if np.any(dc >= s.connectivity.radius):
                return False
        return True

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` reseeds the env's RNG (used by ``randomize``)."""
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self._check_max_cycles()
        self.agents = list(self.possible_agents)
        self._state = initial_state(self.world, self._start_positions()[None])
        self._cycles = 0
        zero = np.zeros((1, self.world.n_robots, 2))
        h, _ = self.world.deadline_h(self._state.x, self._state.time(self.world.dt))
        warning = self._state.pending & (np.max(h, axis=-1) < 0.0)
        self._last = {"u": zero, "h": h, "warning": warning}
        obs = observe(self.world, self._state, zero, h, warning, self.obs_config)[0]
        infos = self._infos(None, zero, np.zeros(self.world.n_robots, bool))
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _decode(self, actions: dict[str, Any]) -> tuple[FloatArray, np.ndarray]:
        """Validate the action dict; return actions ``(N, 2)`` float64 and a clipped flag."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict of agent -> action, got {type(actions).__name__}"
            )
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(
                f"action given for unknown or finished agent {unknown[0]!r}; "
                f"live agents are {self.agents}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action given for live agent {missing[0]!r}")
        out = np.zeros((len(self.possible_agents), 2))
        for i, agent in enumerate(self.possible_agents):
            try:
                act = np.asarray(actions[agent], dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"action of {agent!r} is not numeric: {actions[agent]!r}"
                ) from None
            if act.shape != (2,):
                raise ValueError(f"action of {agent!r} must have shape (2,), got {act.shape}")
            if not np.all(np.isfinite(act)):
                raise ValueError(f"action of {agent!r} contains NaN or inf: {act.tolist()}")
            out[i] = act
        clipped = np.any(np.abs(out) > 1.0, axis=-1)
        return np.clip(out, -1.0, 1.0), clipped

    def reference(self, action: FloatArray) -> FloatArray:
        """Reference velocities ``(1, N, 2)`` for decoded actions ``(N, 2)`` in this mode."""
        scaled = action[None] * self.world.v_max[None, :, None]
        if self.action_mode == "velocity":
            return scaled
        return scaled + deadline_pull(self.world, self.world_state)

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Filter, integrate, detect events, update coefficients (Algorithm 1), then report."""
        action, clipped = self._decode(actions)
        state = self.world_state
        u_ref = self.reference(action)
        new_state, out = step(
            self.world, state, u_ref, self.backend, self.solver, self.safety_filter
        )
        self._state = new_state
        self._cycles += 1
        self._last = {"u": out.u, "h": out.h, "warning": out.events.warning, "out": out}
        reward = rewards(self.world, new_state, out.u, out.events, self.reward_config)[0]
        obs = observe(self.world, new_state, out.u, out.h, out.events.warning, self.obs_config)[0]
        done = bool(np.all(~new_state.pending) and np.all(new_state.detected))
        trunc = self._cycles >= self.max_cycles
        infos = self._infos(out, u_ref, clipped)
        agents = self.agents
        result = (
            {a: obs[i] for i, a in enumerate(agents)},
            {a: float(reward[i]) for i, a in enumerate(agents)},
            dict.fromkeys(agents, done),
            dict.fromkeys(agents, trunc and not done),
            infos,
        )
        if done or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return result

    def _infos(
        self, out: StepOutput | None, u_ref: FloatArray, clipped: np.ndarray
    ) -> dict[str, dict[str, Any]]:
        state = self.world_state
        u = self._last["u"][0]
        h = self._last["h"][0]
        grad = coverage_gradient(self.world, state)[0]
        infos = {}
        for i, agent in enumerate(self.possible_agents):
            if out is None:
                status, slack, relaxed, collision = "ok", 0.0, [], False
            else:
                res = out.result
                status = STATUS_NAMES[int(res.status[i])]
                slack = float(np.max(res.slack[i], initial=0.0))
                relaxed = res.relaxed_rows(i)
                ev = out.events
                collision = bool(ev.robot_collision[0, i] or ev.obstacle_collision[0, i])
            infos[agent] = {
                "tasks_satisfied": state.satisfied[0].copy(),
                "deadline_missed": state.missed[0].copy(),
                "deadline_warning": self._last["warning"][0].copy(),
                "alpha": state.alpha[0, :, i].copy(),
                "h": h[:, i].copy(),
                "u_nominal": np.array(u_ref[0, i], dtype=np.float64),
                "u_safe": np.array(u[i], dtype=np.float64),
                "filter_status": status,
                "slack": slack,
                "relaxed": relaxed,
                "collision": collision,
                "action_clipped": bool(clipped[i]),
                "coverage_grad": grad[i].copy(),
                "targets_detected": int(np.sum(state.detected[0])),
            }
        return infos

    def state(self) -> np.ndarray:
        """Global state: every robot's observation concatenated ``(N * D,)`` float32."""
        st = self.world_state
        return observe(
            self.world, st, self._last["u"], self._last["h"], self._last["warning"], self.obs_config
        )[0].reshape(-1)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw and return None."""
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None", UserWarning, stacklevel=2)
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.scenario)
        st = self.world_state
        out = self._last.get("out")
        u_nom = None if out is None else out.u_ref[0]
        rgb = self._renderer.frame(
            float(st.time(self.world.dt)[0]),
            st.x[0],
            st.alpha[0],
            st.satisfied[0],
            st.detected[0],
            self._last["u"][0],
            u_nom,
        )
        return rgb if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle everything but the renderer (rebuilt on demand), so copies continue exactly."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
