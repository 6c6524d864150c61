"""SAE through dynaflow_drake.eval.sae: ≈ 0 on feasible transitions, growing with perturbation, per-group breakdown.

All transitions of this module are solved in one batch (one compile of the inverse-dynamics solver):
feasible transitions, the same with their next state perturbed at several sizes, and with only the
base position perturbed.
"""

import numpy as np
import pytest

from dynaflow_drake.eval.report import admissibility
from dynaflow_drake.eval.tracking import batched_step
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S

N_TRAJ, STEPS = 3, 16
SIGMAS = (0.0, 0.1, 0.3, 1.0)  # norm of the perturbation added to each next state (above the solver's floor)
BASE_SIGMA = 0.3  # norm of a base-position-only perturbation
# The solver's floor on feasible data (measured median 0.039, step size median 1.57): the one-step map jumps
# where a foot contact switches within the step, and projected Adam stalls there (eval/sae.py docstring).
SAE_FLOOR_MEDIAN = 0.1
SAE_FLOOR_RELATIVE = 0.05  # median SAE / median |x_next - x|


@pytest.fixture(scope="module")
def transitions(cfg, home, mid_stride):
    """Feasible transitions (x, u, x_next) from smooth random actions, rolled out in MuJoCo C."""
    rng = np.random.default_rng(0)
    starts = [home, mid_stride, home]
    U = np.clip(np.cumsum(rng.normal(0, 0.05, (N_TRAJ, STEPS, 12)), axis=1), -1, 1)
    roll = MujocoRollout(cfg)
    traj = np.stack([np.concatenate([x0[None], roll.rollout(x0, u)]) for x0, u in zip(starts, U)])
    return traj[:, :-1].reshape(-1, 37), U.reshape(-1, 12), traj[:, 1:].reshape(-1, 37)


@pytest.fixture(scope="module")
def solved(cfg, transitions):
    """SAE and its group breakdown for every perturbation level, solved together."""
    x, _, x_next = transitions
    rng = np.random.default_rng(1)
    full = rng.normal(size=x_next.shape)
    full /= np.linalg.norm(full, axis=1, keepdims=True)
    base = np.zeros_like(x_next)
    base[:, S.BASE_POS] = rng.normal(size=(len(x), 3))
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    targets = [x_next + s * full for s in SIGMAS] + [x_next + BASE_SIGMA * base]
    x_all = np.concatenate([x] * len(targets))
    sae, groups = admissibility(cfg, x_all, np.concatenate(targets)[:, None], batch=len(x_all))
    m = len(x)
    levels = [sae[i * m:(i + 1) * m, 0] for i in range(len(targets))]
    level_groups = [{g: v[i * m:(i + 1) * m, 0] for g, v in groups.items()} for i in range(len(targets))]
    return {"x": x_all, "sae": sae[:, 0], "groups": {g: v[:, 0] for g, v in groups.items()}, "levels": levels, "level_groups": level_groups}


def test_data_transitions_are_feasible_under_phi(cfg, transitions, solved):
    x, u, x_next = transitions
    # The true actions reach the data's next states (same batch shape as the solver's check: one compile):
    # the floor above is the solver's, not the data's.
    reps = len(solved["x"]) // len(x)
    reached = np.asarray(batched_step(cfg)(np.tile(x, (reps, 1)).astype(np.float32), np.tile(u, (reps, 1)).astype(np.float32)))[: len(x)]
    assert np.linalg.norm(reached - x_next, axis=1).max() < 1e-3


def test_sae_of_feasible_transitions_is_at_the_solver_floor(transitions, solved):
    x, _, x_next = transitions
    sae0 = solved["levels"][0]
    step_size = np.linalg.norm(x_next - x, axis=1)
    msg = f"median SAE {np.median(sae0):.3g} on feasible data (step size median {np.median(step_size):.3g})"
    assert np.median(sae0) < SAE_FLOOR_MEDIAN, msg
    assert np.median(sae0) < SAE_FLOOR_RELATIVE * np.median(step_size), msg


def test_sae_grows_monotonically_with_state_perturbation(solved):
    # Medians: a transition whose contact switches inside the step can trap the solver at any level.
    medians = [float(np.median(v)) for v in solved["levels"][: len(SIGMAS)]]
    assert all(b > a for a, b in zip(medians, medians[1:])), medians
    # A 37-d perturbation is mostly outside the 12-d reachable set: most of it must show.
    assert medians[-1] - medians[0] > 0.5 * SIGMAS[-1], medians


def test_group_breakdown_splits_the_residual_and_locates_the_perturbation(solved):
    sae, groups = solved["sae"], solved["groups"]
    np.testing.assert_allclose(np.sqrt(sum(v ** 2 for v in groups.values())), sae, rtol=1e-3, atol=1e-5)
    base_only = solved["level_groups"][-1]
    clean = solved["level_groups"][0]
    increase = {g: float(np.median(base_only[g]) - np.median(clean[g])) for g in groups}
    assert 0.5 * BASE_SIGMA < increase["base_position"] <= 1.1 * BASE_SIGMA, increase
    assert max(v for g, v in increase.items() if g != "base_position") < 0.5 * increase["base_position"], increase
