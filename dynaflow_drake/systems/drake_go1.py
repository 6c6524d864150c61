"""The Go1 as a Drake MultibodyPlant with the MuJoCo plant's ports: a drop-in for MujocoGo1Plant.

A discrete MultibodyPlant (time_step, contact model and discrete contact approximation from the
`!DrakeGo1` scenario entry) holds the Go1 built from the compiled MJCF (drake_go1_model). The motor law
tau = clip(kp (q* - q) - kd q̇, ±tau_max), with the MuJoCo actuators' gains and force ranges and
q* = clip(nominal + scale ⊙ u, limits) (Go1Config), is either Drake's PD-controlled actuators, solved
implicitly with the contacts (motor_pd: implicit), or the torque from the state at the start of each plant
step, as MuJoCo computes it (explicit; C++ gain, adder and saturation systems, no constraint in the solver).

Inputs are sampled like the MuJoCo plant samples them: once per control tick, at the tick, then held
for control_dt (TickSampler). Outputs (MeasurementSystem): `state` (37, MuJoCo's qpos||qvel convention)
and `low_state` (50, robot.low_level.LOW_STATE; tau = the plant's net actuation, accel = body-frame
specific force of the trunk origin over the last plant step, foot force = vertical contact force).
With a Meshcat, Drake's MeshcatVisualizer (illustration geometry) and ContactVisualizer draw the plant.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import AddMultibodyPlant, ContactResults, ExternallyAppliedSpatialForce, MultibodyPlantConfig
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, MatrixGain, Saturation

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.drake_go1_model import ContactSettings, Go1Model, add_go1
from dynaflow_drake.robot.low_level import LOW_STATE_SIZE

CONTACT_MODELS = ("point", "hydroelastic", "hydroelastic_with_fallback")
APPROXIMATIONS = ("sap", "lagged", "similar")  # the SAP-based ones: Drake's PD actuators need one of them
MOTOR_PD = ("implicit", "explicit")
_TICK_TOL = 1e-9  # s: a plant step this close to a control tick samples the inputs


def check_settings(robot, cfg: Go1Config, key: str = "robot") -> None:
    """Raise UserInputError naming the `key.field` unless the !DrakeGo1 entry's plant settings are usable."""
    def need(ok: bool, field: str, expected: str, got) -> None:
        if not ok:
            raise UserInputError(f"{key}.{field}: expected {expected}, got {got!r}")

    need(robot.time_step > 0, "time_step", "> 0 seconds", robot.time_step)
    ratio = cfg.control_dt / robot.time_step
    need(abs(ratio - round(ratio)) < 1e-6, "time_step", f"control_dt ({cfg.control_dt:g} s) / an integer", robot.time_step)
    need(robot.contact_model in CONTACT_MODELS, "contact_model", f"one of {list(CONTACT_MODELS)}", robot.contact_model)
    need(robot.discrete_contact_approximation in APPROXIMATIONS, "discrete_contact_approximation",
         f"one of {list(APPROXIMATIONS)}", robot.discrete_contact_approximation)
    need(0 < robot.static_penetration < 0.01, "static_penetration", "a depth in (0, 0.01) m", robot.static_penetration)
    need(robot.motor_pd in MOTOR_PD, "motor_pd", f"one of {list(MOTOR_PD)}", robot.motor_pd)


class DrakeGo1Plant(Diagram):
    """Go1 in Drake. Inputs: `action` (12), `applied_wrench` (6, world, Drake order [torque; force] at the trunk
    CoM), both optional. Outputs: `state` (37), `low_state` (50). `robot` is a !DrakeGo1 scenario entry; `model`:
    an MjModel to build from instead of load_model(cfg) (e.g. edited by disturbances.registry.edit_model)."""

    def __init__(self, robot, cfg: Go1Config, initial_state: np.ndarray, meshcat=None, publish_period: float | None = None,
                 model=None):
        super().__init__()
        check_settings(robot, cfg)
        x0 = np.asarray(initial_state, dtype=float)
        S.check_state(x0, "initial_state", batch=False)
        if np.any(x0[S.NQ:] != 0.0):
            raise UserInputError("robot.initial_state: the Drake plant starts at rest (Drake has no default velocities), "
                                 f"but this state moves (|qvel| max {np.abs(x0[S.NQ:]).max():.3g})")
        self.cfg = cfg
        b = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
            time_step=robot.time_step, contact_model=robot.contact_model,
            discrete_contact_approximation=robot.discrete_contact_approximation), b)
        self.plant, self.scene_graph = plant, scene_graph
        implicit = robot.motor_pd == "implicit"
        self.model = add_go1(plant, scene_graph, load_model(cfg) if model is None else model,
                             ContactSettings(robot.contact_model, robot.static_penetration), pd_actuators=implicit)
        plant.Finalize()
        self.model.finalize_layout()
        q0, _ = self.model.to_drake(x0)
        plant.SetDefaultPositions(q0)
        sampler = b.AddNamedSystem("tick_sampler", TickSampler(cfg, self.model))
        if implicit:
            b.Connect(sampler.GetOutputPort("desired_state"), plant.get_desired_state_input_port(self.model.instance))
        else:
            self._add_explicit_pd(b, sampler)
        b.Connect(sampler.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())
        meas = b.AddNamedSystem("measurements", MeasurementSystem(self.model))
        b.Connect(plant.get_state_output_port(), meas.GetInputPort("plant_state"))
        b.Connect(plant.get_generalized_acceleration_output_port(), meas.GetInputPort("generalized_acceleration"))
        b.Connect(plant.get_net_actuation_output_port(), meas.GetInputPort("net_actuation"))
        b.Connect(plant.get_contact_results_output_port(), meas.GetInputPort("contact_results"))
        for name in ("action", "applied_wrench"):
            b.ExportInput(sampler.GetInputPort(name), name)
        for name in ("state", "low_state"):
            b.ExportOutput(meas.GetOutputPort(name), name)
        if meshcat is not None:
            period = publish_period or cfg.control_dt
            MeshcatVisualizer.AddToBuilder(b, scene_graph, meshcat, MeshcatVisualizerParams(
                publish_period=period, role=Role.kIllustration, prefix="drake_go1"))
            ContactVisualizer.AddToBuilder(b, plant, meshcat, ContactVisualizerParams(publish_period=period))
        b.BuildInto(self)

    def _add_explicit_pd(self, b: DiagramBuilder, sampler) -> None:
        """actuation = clip(K_x [q; v] + K_d [q*; dq*], ±tau_max) from the plant state, all in C++ systems."""
        K_x, K_d = self.model.explicit_pd_gains()
        from_state, from_target = b.AddNamedSystem("pd_state_gain", MatrixGain(K_x)), b.AddNamedSystem("pd_target_gain", MatrixGain(K_d))
        total = b.AddNamedSystem("pd_sum", Adder(2, len(K_x)))
        clip = b.AddNamedSystem("pd_torque_limit", Saturation(-self.model.effort_limit, self.model.effort_limit))
        b.Connect(self.plant.get_state_output_port(), from_state.get_input_port())
        b.Connect(sampler.GetOutputPort("desired_state"), from_target.get_input_port())
        b.Connect(from_state.get_output_port(), total.get_input_port(0))
        b.Connect(from_target.get_output_port(), total.get_input_port(1))
        b.Connect(total.get_output_port(), clip.get_input_port())
        b.Connect(clip.get_output_port(), self.plant.get_actuation_input_port())

    def set_state(self, context, x: np.ndarray) -> None:
        """Overwrite the plant's state in a (root) context with the 37-d MuJoCo-convention state x."""
        S.check_state(x, "x", batch=False)
        q, v = self.model.to_drake(x)
        self.plant.SetPositionsAndVelocities(self.plant.GetMyMutableContextFromRoot(context), np.concatenate([q, v]))


class TickSampler(LeafSystem):
    """Inputs `action` (12), `applied_wrench` (6); outputs `desired_state` ([q*, 0], 24) and `spatial_forces`
    (the wrench on the trunk CoM). At a control tick the outputs follow the inputs as they are at the tick
    (after the controller's update there); between ticks they hold the tick's values (discrete state)."""

    def __init__(self, cfg: Go1Config, model: Go1Model):
        super().__init__()
        self.cfg = cfg
        self._dt = cfg.control_dt
        self._trunk, self._com = model.trunk.index(), model.trunk_com
        self._lower, self._upper = np.asarray(cfg.joint_lower), np.asarray(cfg.joint_upper)
        self._nominal, self._scale = np.asarray(cfg.nominal_pose), np.asarray(cfg.action_scale)
        self._action = self.DeclareVectorInputPort("action", S.ACTION_DIM)
        self._wrench = self.DeclareVectorInputPort("applied_wrench", 6)
        self._held = self.DeclareDiscreteState(self._sample_values(np.zeros(S.ACTION_DIM), np.zeros(6)))
        self.DeclarePeriodicDiscreteUpdateEvent(cfg.control_dt, 0.0, self._hold)
        deps = {self.time_ticket(), self.xd_ticket(), self._action.ticket(), self._wrench.ticket()}
        self.DeclareVectorOutputPort("desired_state", 2 * S.ACTION_DIM, self._calc_desired, prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                       self._calc_forces, prerequisites_of_calc=deps)

    def _sample_values(self, u: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """[q* (12), dq* = 0 (12), wrench (6)]."""
        q_target = np.clip(self._nominal + self._scale * u, self._lower, self._upper)
        return np.concatenate([q_target, np.zeros(S.ACTION_DIM), wrench])

    def _sample(self, context) -> np.ndarray:
        u = np.asarray(self._action.Eval(context)) if self._action.HasValue(context) else np.zeros(S.ACTION_DIM)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"DrakeGo1Plant: non-finite value on input port `action` at t={context.get_time():.3f}")
        w = np.asarray(self._wrench.Eval(context)) if self._wrench.HasValue(context) else np.zeros(6)
        return self._sample_values(u, w)

    def _current(self, context) -> np.ndarray:
        t = context.get_time()
        if abs(t - round(t / self._dt) * self._dt) < _TICK_TOL:
            return self._sample(context)
        return context.get_discrete_state(self._held).get_value()

    def _hold(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._held).SetFromVector(self._sample(context))

    def _calc_desired(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._current(context)[: 2 * S.ACTION_DIM])

    def _calc_forces(self, context, output) -> None:
        w = self._current(context)[2 * S.ACTION_DIM:]
        if not w.any():
            output.set_value([])
            return
        force = ExternallyAppliedSpatialForce()
        force.body_index, force.p_BoBq_B, force.F_Bq_W = self._trunk, self._com, SpatialForce(w[:3], w[3:])
        output.set_value([force])


class MeasurementSystem(LeafSystem):
    """Plant signals -> `state` (37, MuJoCo convention) and `low_state` (50, robot.low_level.LOW_STATE layout)."""

    def __init__(self, model: Go1Model):
        super().__init__()
        plant = model.plant
        self._model = model
        self._nq = plant.num_positions()
        self._feet = {g: leg for leg, g in enumerate(model.foot_geometries)}
        self._gravity = plant.gravity_field().gravity_vector()
        self._x = self.DeclareVectorInputPort("plant_state", plant.num_positions() + plant.num_velocities())
        self._vdot = self.DeclareVectorInputPort("generalized_acceleration", plant.num_velocities())
        self._tau = self.DeclareVectorInputPort("net_actuation", plant.num_actuators())
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("state", S.STATE_DIM, self._calc_state, prerequisites_of_calc={self._x.ticket()})
        self.DeclareVectorOutputPort("low_state", LOW_STATE_SIZE, self._calc_low_state,
                                     prerequisites_of_calc={self._x.ticket(), self._vdot.ticket(), self._tau.ticket(),
                                                            self._contacts.ticket()})

    def _state(self, context) -> np.ndarray:
        qv = np.asarray(self._x.Eval(context))
        return self._model.to_mujoco(qv[: self._nq], qv[self._nq:])

    def _calc_state(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._state(context))

    def foot_forces(self, contacts: ContactResults) -> np.ndarray:
        """Vertical contact force (N) on each foot, leg order FR, FL, RR, RL."""
        forces = np.zeros(len(self._feet))
        for i in range(contacts.num_point_pair_contacts()):
            info = contacts.point_pair_contact_info(i)
            pair = info.point_pair()
            for g in (pair.id_A, pair.id_B):
                if g in self._feet:
                    forces[self._feet[g]] += abs(info.contact_force()[2])
        for i in range(contacts.num_hydroelastic_contacts()):
            info = contacts.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            for g in (surface.id_M(), surface.id_N()):
                if g in self._feet:
                    forces[self._feet[g]] += abs(info.F_Ac_W().translational()[2])
        return forces

    def _calc_low_state(self, context, output: BasicVector) -> None:
        x = self._state(context)
        q = np.asarray(self._x.Eval(context))[: self._nq]
        a_W = self._model.base_linear_acceleration(np.asarray(self._vdot.Eval(context)))
        accel = self._model.base_rotation(q).T @ (a_W - self._gravity)
        output.SetFromVector(np.concatenate([
            x[S.JOINT_POS], x[S.JOINT_VEL], np.asarray(self._tau.Eval(context)), x[S.BASE_QUAT], x[S.BASE_ANGVEL], accel,
            self.foot_forces(self._contacts.Eval(context)),
        ]))
