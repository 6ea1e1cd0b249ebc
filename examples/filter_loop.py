"""The safety filter in your own loop: your dynamics (noisy), your nominal velocities.

Run: ``python examples/filter_loop.py``. The five robots of the paper's scenario 2 are driven at
full speed by an arbitrary nominal controller (straight at the task, or half of the time straight
at a neighbour); the filter returns the safe velocities, the robots move with actuation noise,
and each call tells the filter where they really are. Disturbances are not in the filter's
model, so contact can reach the noise's size; the barriers push the robots apart again.
"""

import numpy as np

from splitcbf_env import SafetyFilter, load_scenario

scenario = load_scenario("paper_s2")
f = SafetyFilter(scenario, backend="exact")
rng = np.random.default_rng(0)
x = np.array([r.position for r in scenario.robots])
radius = np.array([r.radius for r in scenario.robots])
v_max = np.array([r.v_max for r in scenario.robots])[:, None]
task = np.array(scenario.tasks[0].center)
f.reset(x)
dt, t, min_gap = 0.05, 0.0, np.inf
for _ in range(400):
    target = np.roll(x, 1, axis=0) if rng.random() < 0.5 else task
    heading = target - x
    u_nominal = v_max * heading / np.linalg.norm(heading, axis=1, keepdims=True)
    out = f(x, u_nominal, t)
    x = x + dt * out.u + rng.normal(0.0, 0.02, x.shape)  # your integrator, with disturbances
    t += dt
    gaps = np.linalg.norm(x[:, None] - x[None], axis=-1) - radius[:, None] - radius[None]
    min_gap = min(min_gap, float(np.min(gaps + 1e9 * np.eye(len(x)))))
state = f.state
print(f"task satisfied: {bool(state.satisfied[0, 0])}, at t = {state.satisfied_at[0, 0]:.2f} s")
print(f"smallest surface gap between robots: {min_gap:.3f} (noise std 0.02 per step)")
print(
    f"last call: statuses {out.status.tolist()}, |u| <= v_max: {bool(np.all(np.linalg.norm(out.u, axis=1) <= v_max[:, 0] + 1e-9))}"
)
