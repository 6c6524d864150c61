"""Disturbance injectors: their definitions, the Drake diagram against the batched backend on shared seeds, and
zero-magnitude entries leaving a trial bit-identical to none.

Every batched rollout here has N trials (as in test_montecarlo_batched), so the MJX steps and the sampler compile
once for the module (and hit the persistent cache afterwards).
"""

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.control import command_link as link_core
from dynaflow_drake.control import observation as obs
from dynaflow_drake.disturbances import ground, latency, motor_strength, payload, registry
from dynaflow_drake.disturbances.base import LINK_STREAM
from dynaflow_drake.composition import batched
from dynaflow_drake.physics.model import body_id, load_model
from dynaflow_drake.robot import state as S

N = 16
TROT = """duration: 1.0
failure: push
robot: !MujocoGo1 {}
controller: !DynaFlow {planner: {checkpoint: models/checkpoints/dynaflow_go1}, actions_per_plan: 3}
commands: [{start_time: 0.0, gait: trot, velocity: [1.0, 0.0, 0.0], ramp_time: 0.5}]
plots: false
visualization: {replay_html: false}
"""
# One random variant per kind, strong enough to change the trace well beyond the agreement tolerances.
INJECTORS = {
    "sensor_noise": "!SensorNoise {joint_position_std: !U [0.01, 0.03], joint_velocity_std: !U [0.1, 0.3], "
                    "gyro_std: !U [0.05, 0.2], orientation_std: !U [0.01, 0.03], base_velocity_std: !U [0.02, 0.05], "
                    "joint_position_bias: !U [-0.02, 0.02], gyro_bias: !U [-0.05, 0.05], orientation_bias: !U [-0.05, 0.05], "
                    "base_velocity_bias: !U [-0.1, 0.1]}",
    "latency": "!Latency {observation_ticks: !U [0, 2], actuation_ticks: !U [0, 2], drop_probability: !U [0.0, 0.3], "
               "late_probability: !U [0.0, 0.3], late_ticks: !U [1, 3]}",
    "motor_strength": "!MotorStrength {strength: !U [0.5, 0.9], torque_limit: !U [0.4, 0.8]}",
    "payload": "!Payload {mass: !U [2.0, 5.0], com_offset: [!U [-0.05, 0.05], !U [-0.03, 0.03], !U [-0.02, 0.02]]}",
    "ground": "!Ground {friction: !U [0.2, 0.5], slope_deg: !U [3.0, 8.0], slope_direction_deg: !U [0.0, 360.0]}",
}
ZERO = ("!SensorNoise {}, !Latency {}, !MotorStrength {}, "
        "!Payload {mass: 0.0, com_offset: [0.0, 0.0, 0.0]}, !Ground {friction: 0.8}")


def _uniform(text: str) -> str:
    """The injectors above with `!U [a, b]` written out as !Uniform {min: a, max: b}."""
    return re.sub(r"!U \[([^,\]]+), ([^\]]+)\]", r"!Uniform {min: \1, max: \2}", text)


def _trials(extra: str = "") -> list:
    s = sc.load_scenario(scenario_text=TROT + (f"disturbances: [{_uniform(extra)}]\n" if extra else ""))
    return [dataclasses.replace(s, random_seed=100 + 7 * b) for b in range(N)]


def _drake(trial):
    from dynaflow_drake.composition.station import build_diagram
    from dynaflow_drake.composition.runner import simulate, summarize

    built = build_diagram(trial, progress=False)
    result = simulate(built, progress=False)
    return result.states()[1], result.logs["action"], summarize(built, result)


# ----------------------------------------------------------------------------------- definitions


def _link_reference(delay, late, p_drop, p_late, draws, U):
    """The CommandLink rule written out: arrival tick per send, then newest arrival per tick, else hold."""
    arrival = [None if r < p_drop else k + delay + (late if r < p_drop + p_late else 0) for k, r in enumerate(draws)]
    applied, last = [], np.zeros(U.shape[1])
    for k in range(len(U)):
        sends = [j for j, a in enumerate(arrival) if a == k]
        if sends:
            last = U[max(sends)]
        applied.append(last)
    return np.array(applied)


@pytest.mark.parametrize("delay, late, p_drop, p_late", [(0, 1, 0.0, 0.0), (2, 1, 0.0, 0.0), (0, 2, 0.0, 1.0),
                                                         (1, 3, 0.2, 0.4), (0, 1, 1.0, 0.0)])
def test_command_link_follows_its_rule(delay, late, p_drop, p_late):
    seeds, ticks = [11, 12, 13], 60
    U = np.random.default_rng(0).uniform(-1, 1, (ticks, 3, 12))
    entry = latency.Latency(0, delay, p_drop, p_late, late)
    arrivals = np.stack([latency.command_arrivals(entry, seed, 4, ticks) for seed in seeds])
    state, got = link_core.link_state(3, delay + late + 1, 12), []
    for k in range(ticks):
        state, applied = link_core.link_step(state, k, U[k], arrivals[:, k])
        got.append(applied)
    got = np.stack(got, axis=1)
    for b, seed in enumerate(seeds):
        draws = [np.random.default_rng([seed, LINK_STREAM, 4, k]).random() if p_drop + p_late else 1.0 for k in range(ticks)]
        assert np.array_equal(got[b], _link_reference(delay, late, p_drop, p_late, draws, U[:, b]))
    if p_drop == 1.0:
        assert not got.any()  # nothing ever arrives: the nominal pose
    if delay and not (p_drop or p_late):
        assert np.array_equal(got[:, delay:], U[:-delay].transpose(1, 0, 2)) and not got[:, :delay].any()


def test_delay_line_per_trial_delays():
    x0, delays = np.zeros((3, 2)), [0, 1, 3]
    buffer, outs = obs.delay_buffer(x0, delays), []
    for k in range(1, 7):
        x = np.full((3, 2), float(k))
        outs.append(obs.delayed(buffer, x, delays)[:, 0])
        buffer = obs.push(buffer, x)
    assert np.array_equal(np.array(outs).T, [[1, 2, 3, 4, 5, 6], [0, 1, 2, 3, 4, 5], [0, 0, 0, 1, 2, 3]])


def test_corrupt_state_bias_and_rotation(home):
    zero = np.zeros((1, obs.NOISE_DIM))
    assert np.array_equal(obs.corrupt(home[None], *obs.noise_parts(zero))[0], home)
    bias = np.zeros(obs.NOISE_DIM)
    bias[:12], bias[24:27], bias[30:] = 0.01, [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]  # joints, gyro, a 0.2 rad pitch rotation
    x = obs.corrupt(home[None], *obs.noise_parts(bias[None]))[0]
    assert np.allclose(x[S.JOINT_POS] - home[S.JOINT_POS], 0.01) and np.allclose(x[S.BASE_ANGVEL] - home[S.BASE_ANGVEL], [0.1, 0, 0])
    assert np.linalg.norm(x[S.BASE_QUAT]) == pytest.approx(1.0)
    assert 2 * np.arccos(abs(x[S.BASE_QUAT] @ home[S.BASE_QUAT])) == pytest.approx(0.2, abs=1e-9)


def test_plant_params_identity_is_exact_and_payload_is_physical(cfg):
    identity = ((motor_strength, motor_strength.MotorStrength([1.0], [1.0])), (payload, payload.Payload(0.0, [0.0] * 3)),
                (ground, ground.Ground(None, 0.0, 0.0)))
    m, m0 = registry.edit_model(load_model(cfg), identity), load_model(cfg)
    for name in ("body_mass", "body_ipos", "body_inertia", "body_iquat", "body_subtreemass", "geom_friction",
                 "actuator_gainprm", "actuator_biasprm", "actuator_forcerange"):
        assert np.array_equal(getattr(m, name), getattr(m0, name)), name
    offset = np.array([0.04, -0.02, 0.01])
    m = registry.edit_model(load_model(cfg), ((payload, payload.Payload(3.0, list(offset))),))
    t = body_id(m, "trunk")
    assert m.body_mass[t] == pytest.approx(m0.body_mass[t] + 3.0)
    assert np.allclose(m.body_ipos[t], m0.body_ipos[t] + offset)
    assert m.body_subtreemass[0] == pytest.approx(m0.body_subtreemass[0] + 3.0)  # mj_setConst ran
    rot0, rot = np.empty(9), np.empty(9)
    mujoco.mju_quat2Mat(rot0, m0.body_iquat[t])
    mujoco.mju_quat2Mat(rot, m.body_iquat[t])
    rot0, rot = rot0.reshape(3, 3), rot.reshape(3, 3)
    point = m0.body_ipos[t] + offset * (m0.body_mass[t] + 3.0) / 3.0  # where the point mass sits

    def shift(d):
        return d @ d * np.eye(3) - np.outer(d, d)

    expected = (rot0 @ np.diag(m0.body_inertia[t]) @ rot0.T + m0.body_mass[t] * shift(-offset)
                + 3.0 * shift(point - m.body_ipos[t]))
    assert np.allclose(rot @ np.diag(m.body_inertia[t]) @ rot.T, expected, atol=1e-12)


def test_plant_steps_the_edited_model_as_mujoco_does(mid_stride, step_edited):
    """MujocoGo1Plant (its own PD law, scaled by the model's gain) against the edited model's position actuators
    (what MJX steps), for weak motors with reduced torque limits."""
    u = np.random.default_rng(3).uniform(-1, 1, 12)
    weak = motor_strength.MotorStrength(list(np.linspace(0.4, 0.9, 12)), [0.3])
    states = []
    for entry in (weak, motor_strength.MotorStrength([1.0], [1.0])):
        x, x_mujoco = step_edited(((motor_strength, entry),), mid_stride, u)
        assert np.abs(x - x_mujoco).max() < 1e-9
        states.append(x)
    assert np.abs(states[0] - states[1]).max() > 1e-2  # the weak motors matter


# ------------------------------------------------------------------------- Drake against batched


@pytest.mark.parametrize("kind", INJECTORS)
def test_drake_and_batched_agree_on_shared_seeds(kind):
    trials = _trials(INJECTORS[kind])
    r = batched.rollout_trials(trials)
    plain = batched.rollout_trials(_trials())
    n = min(r.states.shape[1], plain.states.shape[1])
    assert np.abs(r.states[:, :n, :3] - plain.states[:, :n, :3]).max() > 0.1, "the injector should change the trace"
    for b in (0, 5):
        X, U, s = _drake(trials[b])
        # Same per-trial draws and planner noise: what is left is MJX float32 vs MuJoCo C float64 rounding (see
        # test_montecarlo_batched), amplified by contacts later in the run. Measured over the first plan:
        # actions <= 8e-4, base height <= 1e-5 m (a disturbance off by one tick or one draw moves the trace by
        # 0.2-0.4 m within the second, the check above).
        # The first plan is made from the same start state in both engines, so its actions agree to rounding; later
        # plans start from states that the two simulators' rounding has moved apart (on the slippery slope sliding
        # feet amplify it enough to change a plan within 20 ticks), so they are judged through the trace below.
        first = trials[b].controller.actions_per_plan
        assert np.abs(U[:first] - r.actions[b, :first]).max() < 2e-3
        assert np.abs(X[: first + 1, 2] - r.states[b, : first + 1, 2]).max() < 1e-4
        # Over the whole second: once the plans differ (the slope), both runs are trots whose base height swings over
        # ~0.25-0.28 m, so the traces stay within that swing (5 cm; measured 2.7 cm on the slope, <= 1e-4 m
        # elsewhere), far above the 0.15 m failure height, and survival is the same.
        assert np.abs(X[:, 2] - r.states[b, : len(X), 2]).max() < 0.05 and bool(r.survived[b]) == s["survived"]


def test_zero_magnitude_entries_are_bit_identical_to_none():
    none, zero = _trials(), _trials(ZERO)
    r0, rz = batched.rollout_trials(none), batched.rollout_trials(zero)
    assert np.array_equal(r0.states, rz.states) and np.array_equal(r0.actions, rz.actions)
    X0, U0, _ = _drake(none[3])
    Xz, Uz, _ = _drake(zero[3])
    assert np.array_equal(X0, Xz) and np.array_equal(U0, Uz)
