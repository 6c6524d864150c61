"""The receding-horizon core (control.receding_horizon) on hand cases: latency, NaN fallback, exhaustion; numpy and
jax.numpy give the same actions."""

import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.control import receding_horizon as rh
from dynaflow_drake.errors import UserInputError


class RecedingHorizon:
    """The core's functions with their state held, for the hand cases below."""

    def __init__(self, batch, horizon, actions_per_plan, latency_ticks=0, ensemble_plans=1, xp=np, dtype=np.float64):
        rh.check_timing(horizon, actions_per_plan, latency_ticks, ensemble_plans)
        self.batch, self.horizon, self.actions_per_plan, self.latency_ticks, self.xp = batch, horizon, actions_per_plan, latency_ticks, xp
        self.plans = rh.initial(batch, horizon, ensemble_plans, dtype=dtype)

    def wants_plan(self, k):
        return rh.wants_plan(k, self.actions_per_plan)

    def submit(self, k, actions, ok):
        self.plans = rh.submit(self.plans, k, actions, ok, self.latency_ticks, self.xp)

    def action(self, k):
        self.plans, a = rh.action(self.plans, k, self.xp)
        return np.asarray(a)

    @property
    def hold_ticks(self):
        return np.asarray(self.plans.hold_ticks)


def coded(plan: int, batch: int = 1, horizon: int = 16) -> np.ndarray:
    """Plan number `plan` whose action i is the constant 100 * plan + i + 1 (never 0, the hold action)."""
    return np.broadcast_to((100.0 * plan + np.arange(horizon) + 1)[None, :, None], (batch, horizon, 12)).copy()


def run(core: RecedingHorizon, ticks: int, usable=lambda j: True) -> np.ndarray:
    """(ticks, B) first action component per tick; plan j (made at tick j * actions_per_plan) is coded(j)."""
    out = []
    for k in range(ticks):
        if core.wants_plan(k):
            j = k // core.actions_per_plan
            actions = coded(j, core.batch, core.horizon)
            ok = np.broadcast_to(usable(j), (core.batch,))
            actions[~ok] = np.nan  # an unusable plan's content must never reach an action
            core.submit(k, actions, ok)
        out.append(core.action(k)[:, 0])
    return np.array(out)


def test_no_latency_executes_the_first_actions_of_each_plan():
    a = run(RecedingHorizon(1, 16, 5), 12)[:, 0]
    np.testing.assert_array_equal(a, [1, 2, 3, 4, 5, 101, 102, 103, 104, 105, 201, 202])


def test_latency_holds_until_the_first_plan_then_shifts_every_plan():
    core = RecedingHorizon(1, 16, 5, latency_ticks=2)
    a = run(core, 13)[:, 0]
    # plan j is made at tick 5j, takes effect at 5j + 2, and its index i is the action of tick 5j + i
    np.testing.assert_array_equal(a, [0, 0, 3, 4, 5, 6, 7, 103, 104, 105, 106, 107, 203])
    assert core.hold_ticks.tolist() == [2]


def test_latency_equal_to_actions_per_plan_keeps_each_pending_plan():
    a = run(RecedingHorizon(1, 4, 2, latency_ticks=2), 7)[:, 0]
    np.testing.assert_array_equal(a, [0, 0, 3, 4, 103, 104, 203])


def test_unusable_plan_falls_back_per_trial_then_holds_when_exhausted():
    # Trial 1 rejects plans 1-3: plan 0 runs to its horizon (ticks 0-15), then the zero action until plan 4.
    core = RecedingHorizon(2, 16, 5)
    a = run(core, 22, usable=lambda j: np.array([True, j not in (1, 2, 3)]))
    np.testing.assert_array_equal(a[:, 0], [100 * (k // 5) + k % 5 + 1 for k in range(22)])
    np.testing.assert_array_equal(a[:16, 1], np.arange(1, 17))
    np.testing.assert_array_equal(a[16:, 1], [0, 0, 0, 0, 401, 402])
    assert core.hold_ticks.tolist() == [0, 4]


def test_state_vector_round_trip_resumes_the_same_actions():
    core = RecedingHorizon(2, 16, 5, latency_ticks=3)
    run(core, 7)  # a pending plan (made at tick 5, due at tick 8) is in flight
    fresh = RecedingHorizon(2, 16, 5, latency_ticks=3)
    fresh.plans = rh.from_vector(rh.to_vector(core.plans), fresh.plans)
    np.testing.assert_array_equal([fresh.action(k) for k in (7, 8)], [core.action(k) for k in (7, 8)])
    assert fresh.action(8)[0, 0] == 104  # plan 1 (made at 5) index 3
    with pytest.raises(ValueError, match="expected"):
        rh.from_vector(rh.to_vector(core.plans)[:-1], fresh.plans)


@pytest.mark.parametrize("apc,latency", [(0, 0), (5, 6), (14, 3), (17, 0)])
def test_impossible_timing_is_a_user_error(apc, latency):
    with pytest.raises(UserInputError, match="latency_ticks <= actions_per_plan"):
        RecedingHorizon(1, 16, apc, latency)


def test_ensemble_of_one_is_the_plain_core_bit_for_bit():
    rng = np.random.default_rng(0)
    plain, ens = RecedingHorizon(3, 16, 2, latency_ticks=1), RecedingHorizon(3, 16, 2, latency_ticks=1, ensemble_plans=1)
    for k in range(30):
        if plain.wants_plan(k):
            actions, ok = rng.normal(size=(3, 16, 12)), rng.random(3) > 0.2
            plain.submit(k, actions, ok)
            ens.submit(k, actions, ok)
        np.testing.assert_array_equal(plain.action(k), ens.action(k))


def test_ensemble_averages_the_overlapping_plans_for_each_tick():
    # Every tick plans; plan j (made at tick j) gives tick k the value 100 j + (k - j) + 1.
    a = run(RecedingHorizon(1, 16, 1, ensemble_plans=3), 6)[:, 0]
    # tick k averages plans max(0, k-2) .. k: mean of 100 j + k - j + 1
    want = [np.mean([99 * j + k + 1 for j in range(max(0, k - 2), k + 1)]) for k in range(6)]
    np.testing.assert_allclose(a, want)


def test_ensemble_drops_plans_past_their_horizon_and_skips_unusable_ones():
    # horizon 4, a plan every 2 ticks, 3 plans kept: the plan from 4 ticks ago no longer covers tick k.
    core = RecedingHorizon(1, 4, 2, ensemble_plans=3)
    a = run(core, 8, usable=lambda j: j != 2)[:, 0]
    plan = lambda j, k: 100 * j + (k - 2 * j) + 1  # noqa: E731 — plan j's value at tick k
    want = [plan(0, 0), plan(0, 1), np.mean([plan(0, 2), plan(1, 2)]), np.mean([plan(0, 3), plan(1, 3)]),
            plan(1, 4), plan(1, 5), plan(3, 6), plan(3, 7)]  # plan 2 (tick 4) rejected
    np.testing.assert_allclose(a, want)
    assert core.hold_ticks.tolist() == [0]


def test_ensemble_state_vector_round_trip():
    core = RecedingHorizon(2, 16, 1, latency_ticks=1, ensemble_plans=4)
    run(core, 9)
    fresh = RecedingHorizon(2, 16, 1, latency_ticks=1, ensemble_plans=4)
    fresh.plans = rh.from_vector(rh.to_vector(core.plans), fresh.plans)
    np.testing.assert_array_equal(fresh.action(9), core.action(9))


def test_ensemble_size_is_checked():
    with pytest.raises(UserInputError, match="ensemble_plans"):
        RecedingHorizon(1, 16, 1, ensemble_plans=0)


@pytest.mark.parametrize("ensemble", [1, 3])
def test_jax_core_gives_numpy_s_actions(ensemble):
    """The batched executor runs the core in jax.numpy inside its scan, the Drake system in numpy: the same actions, bit
    for bit with one plan; an ensemble's mean may differ by one float32 rounding (XLA divides by a broadcast count as a
    multiplication by its reciprocal)."""
    rng = np.random.default_rng(1)
    a, b = RecedingHorizon(3, 16, 2, 1, ensemble, dtype=np.float32), RecedingHorizon(3, 16, 2, 1, ensemble, xp=jnp)
    b.plans = rh.Plans(*(jnp.asarray(x) for x in a.plans))
    for k in range(30):
        if a.wants_plan(k):
            actions, ok = rng.normal(size=(3, 16, 12)).astype(np.float32), rng.random(3) > 0.2
            a.submit(k, actions, ok)
            b.submit(k, jnp.asarray(actions), jnp.asarray(ok))
        if ensemble == 1:
            np.testing.assert_array_equal(a.action(k), b.action(k))
        else:
            np.testing.assert_allclose(a.action(k), b.action(k), rtol=2 ** -23, atol=0)
    np.testing.assert_array_equal(a.hold_ticks, b.hold_ticks)
