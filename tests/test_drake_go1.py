"""The Drake Go1 plant against the MuJoCo model it is built from, and as a drop-in station."""

import base64
import re

import msgpack
import mujoco
import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import foot_geom_ids, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.composition.station import make_station
from dynaflow_drake.systems.drake_go1 import DrakeGo1Plant, TickSampler
from dynaflow_drake.robot.low_level import LOW_STATE
from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant
from dynaflow_drake.systems.open_loop import OpenLoopActionSource
from dynaflow_drake.systems.visualization import make_meshcat


@pytest.fixture(scope="module")
def drake_plant(cfg, home):
    return DrakeGo1Plant(sc.DrakeGo1(), cfg, home)


@pytest.fixture(scope="module")
def mj(cfg):
    return load_model(cfg)


def _random_state(rng, cfg, home):
    x = home.copy()
    x[S.BASE_POS] += rng.uniform(-0.2, 0.2, 3)
    x[S.BASE_QUAT] = rng.normal(size=4)
    x[S.BASE_QUAT] /= np.linalg.norm(x[S.BASE_QUAT])
    x[S.JOINT_POS] = rng.uniform(cfg.joint_lower, cfg.joint_upper)
    x[S.NQ:] = rng.normal(size=S.NV)
    return x


def test_bodies_joints_and_actuators_equal_the_mjcf(drake_plant, mj):
    plant, model = drake_plant.plant, drake_plant.model
    context = plant.CreateDefaultContext()
    for b in range(1, mj.nbody):
        body = plant.GetBodyByName(mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, b))
        assert body.default_mass() == pytest.approx(mj.body_mass[b], rel=1e-12)
        np.testing.assert_allclose(body.CalcCenterOfMassInBodyFrame(context), mj.body_ipos[b], atol=1e-12)
    assert model.total_mass == pytest.approx(mj.body_subtreemass[1])
    for i, joint in enumerate(model.joints):
        j = mj.actuator_trnid[i, 0]
        assert joint.name() == mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, j)
        np.testing.assert_allclose([joint.position_lower_limits()[0], joint.position_upper_limits()[0]], mj.jnt_range[j], atol=0)
        actuator = plant.get_joint_actuator(plant.GetJointActuatorIndices(model.instance)[i])
        assert actuator.effort_limit() == pytest.approx(mj.actuator_forcerange[i, 1])
        gains = actuator.get_controller_gains()
        assert (gains.p, gains.d) == pytest.approx((mj.actuator_gainprm[i, 0], -mj.actuator_biasprm[i, 2]))


def test_mass_matrix_and_foot_spheres_equal_mujocos(drake_plant, mj, cfg, home):
    """Inertias with their orientation, COMs, kinematics and armature at once: M(q) in either velocity convention;
    and the collision spheres (radius, pose, friction) where MuJoCo has its foot geoms."""
    plant, model = drake_plant.plant, drake_plant.model
    inspector = drake_plant.scene_graph.model_inspector()
    context = plant.CreateDefaultContext()
    d = mujoco.MjData(mj)
    feet = foot_geom_ids(mj)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = _random_state(rng, cfg, home)
        q, _ = model.to_drake(x)
        plant.SetPositions(context, q)
        T = np.stack([model.to_drake(np.concatenate([x[: S.NQ], e]))[1] for e in np.eye(S.NV)], axis=1)  # v_drake = T qvel
        d.qpos[:] = x[: S.NQ]
        mujoco.mj_forward(mj, d)
        M_mj = np.zeros((S.NV, S.NV))
        mujoco.mj_fullM(mj, d, M_mj)
        np.testing.assert_allclose(T.T @ plant.CalcMassMatrix(context) @ T, M_mj, atol=1e-10)
        for leg, g in enumerate(feet):
            gid = model.foot_geometries[leg]
            X_WB = plant.EvalBodyPoseInWorld(context, plant.GetBodyFromFrameId(inspector.GetFrameId(gid)))
            np.testing.assert_allclose((X_WB @ inspector.GetPoseInFrame(gid)).translation(), d.geom_xpos[g], atol=1e-10)
    for leg, g in enumerate(feet):
        gid = model.foot_geometries[leg]
        assert inspector.GetShape(gid).radius() == mj.geom_size[g, 0]
        mu = inspector.GetProximityProperties(gid).GetProperty("material", "coulomb_friction")
        assert mu.static_friction() == mu.dynamic_friction() == max(mj.geom_friction[g, 0], mj.geom_friction[0, 0])
    assert inspector.NumGeometriesWithRole(Role.kIllustration) == mj.ngeom - 1  # every robot geom is drawn
    assert inspector.NumGeometriesWithRole(Role.kProximity) == len(feet) + 1  # the feet and the floor collide


def test_state_round_trip(drake_plant, cfg, home):
    x = _random_state(np.random.default_rng(1), cfg, home)
    np.testing.assert_allclose(drake_plant.model.to_mujoco(*drake_plant.model.to_drake(x)), x, atol=1e-12)


def test_holds_the_nominal_pose(drake_plant, mj, home):
    sim = Simulator(drake_plant)
    sim.AdvanceTo(2.0)
    context = sim.get_context()
    x = drake_plant.GetOutputPort("state").Eval(context)
    low = drake_plant.GetOutputPort("low_state").Eval(context)
    assert abs(x[2] - home[2]) < 0.02
    weight = mj.body_subtreemass[1] * np.linalg.norm(mj.opt.gravity)
    assert low[LOW_STATE["foot_force"]].sum() == pytest.approx(weight, rel=0.05)
    assert (low[LOW_STATE["foot_force"]] > 0.1 * weight / 4).all()  # on all four feet
    assert np.abs(x[S.NQ:]).max() < 1e-2  # settled


@pytest.mark.parametrize("motor_pd", ["implicit", "explicit"])
def test_motor_torque_is_the_clipped_pd_law(cfg, home, motor_pd):
    """implicit: the PD law at the step's end state (solved with the contacts); explicit: at its start state, as MuJoCo."""
    plant = DrakeGo1Plant(sc.DrakeGo1(motor_pd=motor_pd), cfg, home)
    h = plant.plant.time_step()
    sim = Simulator(plant)
    context = sim.get_context()
    x = home.copy()
    x[S.JOINT_VEL] = 30.0 * np.sign(np.sin(np.arange(12)))  # fast enough that kd alone exceeds some limits
    plant.set_state(context, x)
    u = np.random.default_rng(2).uniform(-1, 1, 12)
    plant.GetInputPort("action").FixValue(context, u)
    limit = np.asarray(cfg.torque_limit)
    saturated = 0
    for k in range(60):  # one plant step per AdvanceTo: `tau` is what that step applied
        start = np.array(plant.GetOutputPort("state").Eval(context))
        sim.AdvanceTo((k + 1) * h)
        x = start if motor_pd == "explicit" else plant.GetOutputPort("state").Eval(context)
        tau = plant.GetOutputPort("low_state").Eval(context)[LOW_STATE["tau"]]
        raw = cfg.kp * (cfg.action_to_target(u) - x[S.JOINT_POS]) - cfg.kd * x[S.JOINT_VEL]
        np.testing.assert_allclose(tau, np.clip(raw, -limit, limit), atol=1e-6)
        saturated += int((np.abs(raw) > limit).sum())
    assert saturated > 0  # the clip was exercised


class _Probe(LeafSystem):
    """Records its input in a discrete update at every plant step: what a plant step sees."""

    def __init__(self, size, period):
        super().__init__()
        self.rows = []
        self._in = self.DeclareVectorInputPort("u", size)
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, lambda c, s: self.rows.append((c.get_time(), np.array(self._in.Eval(c)))))


def test_inputs_are_sampled_at_the_ticks_like_mujoco(drake_plant, cfg):
    """An open-loop source advances its counter at every tick; every plant step of tick k must still see actions[k]."""
    actions = np.random.default_rng(3).uniform(-1, 1, (5, 12))
    h = drake_plant.plant.time_step()
    b = DiagramBuilder()
    source = b.AddSystem(OpenLoopActionSource(actions, cfg.control_dt))
    sampler = b.AddSystem(TickSampler(cfg, drake_plant.model))
    probe = b.AddSystem(_Probe(24, h))
    b.Connect(source.get_output_port(), sampler.GetInputPort("action"))
    b.Connect(sampler.GetOutputPort("desired_state"), probe.get_input_port())
    Simulator(b.Build()).AdvanceTo(len(actions) * cfg.control_dt - h / 2)
    assert len(probe.rows) == round(len(actions) * cfg.control_dt / h)
    for t, row in probe.rows:
        k = int(np.floor(t / cfg.control_dt + 1e-9))
        np.testing.assert_allclose(row[:12], cfg.action_to_target(actions[k]))


def _push_displacement(plant, wrench, seconds=0.3):
    sim = Simulator(plant)
    context = sim.get_context()
    x0 = np.array(plant.GetOutputPort("state").Eval(context))
    plant.GetInputPort("applied_wrench").FixValue(context, wrench)
    sim.AdvanceTo(seconds)
    return np.array(plant.GetOutputPort("state").Eval(context))[:3] - x0[:3]


def test_a_push_moves_the_base_the_way_it_moves_in_mujoco(drake_plant, cfg, home):
    wrench = np.array([0.0, 0.0, 0.0, 20.0, 40.0, 0.0])  # [torque; force] at the trunk CoM
    d_drake = _push_displacement(drake_plant, wrench)
    d_mj = _push_displacement(MujocoGo1Plant(cfg, initial_state=home), wrench)
    for d in (d_drake, d_mj):
        assert np.linalg.norm(d[:2]) > 0.01
    cos = d_drake[:2] @ d_mj[:2] / (np.linalg.norm(d_drake[:2]) * np.linalg.norm(d_mj[:2]))
    assert cos > np.cos(np.radians(20)), (d_drake, d_mj)


def _ports(system):
    return ({system.get_input_port(i).get_name(): system.get_input_port(i).size() for i in range(system.num_input_ports())},
            {system.get_output_port(i).get_name(): system.get_output_port(i).size() for i in range(system.num_output_ports())})


@pytest.mark.parametrize("observation", [sc.Observation(), sc.Observation(latency_ticks=1, noise_std={"joint_velocity": 0.1})])
def test_station_swap_keeps_every_port(cfg, observation):
    mujoco_station = make_station(sc.MujocoGo1(observation=observation), cfg)
    drake_station = make_station(sc.DrakeGo1(observation=observation), cfg)
    assert _ports(drake_station) == _ports(mujoco_station)


def test_the_replay_records_the_drake_plant_and_its_contacts(cfg, home):
    from dynaflow_drake.systems.visualization import finish_recording, start_recording

    meshcat = make_meshcat()
    station = make_station(sc.DrakeGo1(), cfg, meshcat=meshcat)
    start_recording(meshcat, cfg.control_dt, live=False)
    Simulator(station).AdvanceTo(0.2)
    html = finish_recording(meshcat)
    paths = set()
    for blob in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html):
        message = msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False)
        if message.get("type") == "set_animation":
            paths |= {a["path"] for a in message["animations"]}
    assert any(p.endswith("drake_go1/go1/trunk") for p in paths), sorted(paths)[:5]
    assert sum("contact_forces" in p and p.endswith("calf+world") for p in paths) == 4


@pytest.mark.parametrize("settings, key", [
    (dict(time_step=0.003), "robot.time_step"),
    (dict(contact_model="soft"), "robot.contact_model"),
    (dict(discrete_contact_approximation="tamsi"), "robot.discrete_contact_approximation"),
    (dict(static_penetration=0.0), "robot.static_penetration"),
    (dict(motor_pd="pid"), "robot.motor_pd"),
])
def test_bad_settings_are_one_line_errors(cfg, settings, key):
    with pytest.raises(UserInputError, match=re.escape(key)):
        make_station(sc.DrakeGo1(**settings), cfg)


def test_a_moving_initial_state_is_refused(cfg, mid_stride):
    with pytest.raises(UserInputError, match="starts at rest"):
        make_station(sc.DrakeGo1(), cfg, x0=mid_stride)


def test_plant_parameters_reach_the_drake_plant(cfg, home):
    """A disturbed MjModel (disturbances: payload, motor strength) is what the Drake plant is built from."""
    from dynaflow_drake.disturbances import motor_strength, payload, registry

    edits = ((motor_strength, motor_strength.MotorStrength([0.8], [1.0])), (payload, payload.Payload(2.0, [0.0, 0.0, 0.0])))
    m = registry.edit_model(load_model(cfg), edits)
    plant = DrakeGo1Plant(sc.DrakeGo1(), cfg, home, model=m)
    assert plant.model.total_mass == pytest.approx(load_model(cfg).body_subtreemass[1] + 2.0)
    np.testing.assert_allclose(plant.model.kp, 0.8 * cfg.kp)
    sim = Simulator(plant)
    sim.AdvanceTo(1.0)
    forces = plant.GetOutputPort("low_state").Eval(sim.get_context())[LOW_STATE["foot_force"]]
    assert forces.sum() == pytest.approx(m.body_subtreemass[1] * np.linalg.norm(m.opt.gravity), rel=0.05)
