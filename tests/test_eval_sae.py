"""SAE through dynaflow_drake.eval.sae: ≈ 0 on feasible transitions, growing with perturbation, per-group breakdown.

All transitions of this module are solved in one batch (one compile of the inverse-dynamics solver):
feasible transitions, the same with their next state perturbed at several sizes, and with only the
base position perturbed.
"""

import numpy as np
import pytest

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.report import admissibility
from dynaflow_drake.eval.sae import reached_states, solve_inverse_dynamics
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S

N_TRAJ, STEPS = 3, 16
SIGMAS = (0.0, 1e-3, 1e-2, 1e-1, 1.0)  # norm of the perturbation added to each next state
BASE_SIGMA = 5e-2  # norm of a base-position-only perturbation
# What "≈ 0" means: MJX float32 at the true action vs the float64 MuJoCo C data is median 7e-5, max
# 2.5e-4 here; measured SAE (f re-evaluated at ID, as the report does) median 8e-5.
SAE_PRECISION = 1e-3
# A foot at the edge of contact makes f jump in u, which can trap the solver on the wrong side:
# measured 2 of these 48 (SAE 0.012 and 0.026), see eval/sae.py.
FEASIBLE_SHARE = 0.9
STALL_MAX = 0.1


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
    # The true actions reach the data's next states (f in the solver's chunks, as admissibility evaluates it: one compile).
    reached = reached_states(cfg, x, u)
    assert np.linalg.norm(reached - x_next, axis=1).max() < SAE_PRECISION


def test_sae_of_feasible_transitions_is_near_zero(solved):
    sae0 = solved["levels"][0]
    assert np.median(sae0) < SAE_PRECISION / 4, f"median SAE {np.median(sae0):.3g} on feasible data"
    assert np.mean(sae0 < SAE_PRECISION) >= FEASIBLE_SHARE, np.sort(sae0)[-5:]
    assert sae0.max() < STALL_MAX, np.sort(sae0)[-5:]


def test_sae_grows_monotonically_with_state_perturbation(solved):
    medians = [float(np.median(v)) for v in solved["levels"][: len(SIGMAS)]]
    assert all(b > a for a, b in zip(medians, medians[1:])), medians
    # At most the perturbation (the true action is a candidate), and most of it: a random 37-d direction
    # lies mostly outside the 12-d set of reachable next states (sqrt(25/37) = 0.82 of it on average).
    for s, med in zip(SIGMAS[1:], medians[1:]):
        assert 0.5 * s < med <= s + SAE_PRECISION, (s, medians)


def test_group_breakdown_splits_the_residual_and_locates_the_perturbation(solved):
    sae, groups = solved["sae"], solved["groups"]
    np.testing.assert_allclose(np.sqrt(sum(v ** 2 for v in groups.values())), sae, rtol=1e-3, atol=1e-5)
    base_only = solved["level_groups"][-1]
    clean = solved["level_groups"][0]
    increase = {g: float(np.median(base_only[g]) - np.median(clean[g])) for g in groups}
    assert 0.5 * BASE_SIGMA < increase["base_position"] <= 1.1 * BASE_SIGMA, increase
    assert max(v for g, v in increase.items() if g != "base_position") < 0.5 * increase["base_position"], increase


@pytest.mark.parametrize("bad", [{"iterations": 0}, {"tol": -1.0}, {"damping": 0.0}, {"batch": 0}, {"restarts": -1}])
def test_solver_rejects_bad_settings(cfg, home, bad):
    with pytest.raises(UserInputError, match="inverse dynamics settings"):
        solve_inverse_dynamics(cfg, home, home, **bad)
