"""The Go1 MultibodyPlant built from the compiled MuJoCo model, and the state conversions between the two.

Everything comes from the MjModel that physics.model.load_model compiles (MuJoCo has already resolved the
MJCF's class defaults, fromto capsules and inertial frames there): body frames, masses, COMs and principal
inertias with their orientation, hinge axes and limits, armature (Drake: actuator rotor inertia, gear 1),
joint damping, the position actuators' kp / kv / force range (Drake: PD-controlled actuators with effort
limits, or plain actuators with the gains kept for an explicit PD), every geom as illustration geometry,
and as collision geometry only the geoms MuJoCo's contype/conaffinity let touch the world (the foot
spheres), with the pair friction MuJoCo uses (higher priority, else the larger). Drake's own MJCF parser
("basic support") is not used: on this model it loses the actuators' class defaults (kp, kv, force range).

Contact compliance has no MJCF equivalent: each foot is stiff enough to sink `static_penetration` under
its share of the robot's weight (point contact: k = m g / (n_feet δ); hydroelastic: modulus E with
E π δ² = m g / n_feet for a sphere on a rigid floor), critically damped at that stance.

Conventions: MuJoCo x = [p_WB, quat_WB (w,x,y,z), joints | v_WB (world), ω (body), joint rates];
Drake orders q and v by its tree, with the floating base as [quat, p] and [ω_W, v_W].
"""

from __future__ import annotations

import dataclasses
import logging

import mujoco
import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, AddRigidHydroelasticProperties,
                              CollisionFilterDeclaration, GeometrySet, HalfSpace, ProximityProperties)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import FixedOffsetFrame, PdControllerGains, RevoluteJoint, RotationalInertia, SpatialInertia

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.systems.visualization import _shape

log = logging.getLogger(__name__)

MODEL_INSTANCE = "go1"
HYDRO_RESOLUTION = 0.5  # tetrahedral mesh edge of a compliant foot sphere, as a fraction of its radius


@dataclasses.dataclass
class Go1Model:
    """Handles into a finalized plant: the floating base, joints and foot geometries, and the q/v layout."""

    plant: object
    instance: object
    trunk: object
    joints: list
    foot_geometries: list  # GeometryId per leg, in the MuJoCo foot-geom order
    trunk_com: np.ndarray  # trunk COM in the trunk frame
    total_mass: float
    kp: np.ndarray  # motor gains and torque limits per actuated joint, from the MuJoCo position actuators
    kd: np.ndarray
    effort_limit: np.ndarray
    _q_base: int = 0
    _v_base: int = 0
    _q_joints: np.ndarray = None
    _v_joints: np.ndarray = None

    def finalize_layout(self) -> None:
        """Read the q/v index layout (call after plant.Finalize())."""
        self._q_base = self.trunk.floating_positions_start()
        self._v_base = self.trunk.floating_velocities_start_in_v()
        self._q_joints = np.array([j.position_start() for j in self.joints])
        self._v_joints = np.array([j.velocity_start() for j in self.joints])

    def to_drake(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the plant from a MuJoCo-convention state x (37,)."""
        x = np.asarray(x, dtype=float)
        q, v = np.zeros(self.plant.num_positions()), np.zeros(self.plant.num_velocities())
        quat = x[S.BASE_QUAT] / np.linalg.norm(x[S.BASE_QUAT])
        q[self._q_base:self._q_base + 4], q[self._q_base + 4:self._q_base + 7] = quat, x[S.BASE_POS]
        q[self._q_joints] = x[S.JOINT_POS]
        v[self._v_base:self._v_base + 3] = _rotation(quat) @ x[S.BASE_ANGVEL]
        v[self._v_base + 3:self._v_base + 6] = x[S.BASE_LINVEL]
        v[self._v_joints] = x[S.JOINT_VEL]
        return q, v

    def to_mujoco(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The MuJoCo-convention state (37,) of plant positions q and velocities v (the quaternion normalized, as
        MuJoCo keeps it; Drake's discrete step lets its norm drift)."""
        x = np.empty(S.STATE_DIM)
        quat = q[self._q_base:self._q_base + 4] / np.linalg.norm(q[self._q_base:self._q_base + 4])
        x[S.BASE_POS], x[S.BASE_QUAT] = q[self._q_base + 4:self._q_base + 7], quat
        x[S.JOINT_POS] = q[self._q_joints]
        x[S.BASE_LINVEL] = v[self._v_base + 3:self._v_base + 6]
        x[S.BASE_ANGVEL] = _rotation(quat).T @ v[self._v_base:self._v_base + 3]
        x[S.JOINT_VEL] = v[self._v_joints]
        return x

    def explicit_pd_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_x (12, nq+nv), K_d (12, 24)) with clip(K_x [q; v] + K_d [q*; dq*]) = clip(kp (q* - q) + kd (dq* - q̇))."""
        nq, nv = self.plant.num_positions(), self.plant.num_velocities()
        K_x = np.zeros((len(self.joints), nq + nv))
        rows = np.arange(len(self.joints))
        K_x[rows, self._q_joints], K_x[rows, nq + self._v_joints] = -self.kp, -self.kd
        return K_x, np.hstack([np.diag(self.kp), np.diag(self.kd)])

    def base_rotation(self, q: np.ndarray) -> np.ndarray:
        """R_WB (3, 3) of plant positions q."""
        return _rotation(q[self._q_base:self._q_base + 4])

    def base_linear_acceleration(self, vdot: np.ndarray) -> np.ndarray:
        """World-frame acceleration of the trunk origin from generalized accelerations."""
        return vdot[self._v_base + 3:self._v_base + 6]


def _rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quat_wxyz / np.linalg.norm(quat_wxyz)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _pose(pos, quat_wxyz) -> RigidTransform:
    q = np.asarray(quat_wxyz, dtype=float)
    return RigidTransform(RotationMatrix(Quaternion(q / np.linalg.norm(q))), np.asarray(pos, dtype=float))


def _name(m: mujoco.MjModel, kind, i: int, fallback: str) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"{fallback}{i}"


@dataclasses.dataclass(frozen=True)
class ContactSettings:
    """The contact model of the feet (see the module docstring)."""

    contact_model: str
    static_penetration: float


def add_go1(plant, scene_graph, m: mujoco.MjModel, contact: ContactSettings, pd_actuators: bool = True) -> Go1Model:
    """Add the Go1 of MjModel m (bodies, joints, actuators, geometry, floor) to an unfinalized plant. pd_actuators:
    the actuators are Drake's PD-controlled ones (else plain torque actuators; Go1Model has the gains)."""
    instance = plant.AddModelInstance(MODEL_INSTANCE)
    plant.mutable_gravity_field().set_gravity_vector(m.opt.gravity.copy())
    bodies = {0: plant.world_body()}
    joints = {}
    for b in range(1, m.nbody):
        M = SpatialInertia.MakeFromCentralInertia(
            float(m.body_mass[b]), m.body_ipos[b].copy(),
            RotationalInertia(*m.body_inertia[b], 0.0, 0.0, 0.0).ReExpress(_pose(np.zeros(3), m.body_iquat[b]).rotation()))
        bodies[b] = plant.AddRigidBody(_name(m, mujoco.mjtObj.mjOBJ_BODY, b, "body"), instance, M)
        joints.update(_add_body_joint(plant, m, b, bodies))
    if m.body_parentid[1] != 0 or m.body_jntnum[1] != 1 or m.jnt_type[m.body_jntadr[1]] != mujoco.mjtJoint.mjJNT_FREE:
        raise UserInputError("robot.model: expected the first body to be the free-floating trunk")
    actuated = [int(m.actuator_trnid[a, 0]) for a in range(m.nu)]
    for j, joint in joints.items():
        if j not in actuated and m.dof_armature[m.jnt_dofadr[j]] > 0:
            raise UserInputError(f"robot.model: joint {joint.name()} has armature but no actuator (Drake keeps it on actuators)")
    gains = np.array([_add_actuator(plant, m, a, joints[j], pd_actuators) for a, j in enumerate(actuated)])
    feet = _add_geometry(plant, scene_graph, m, bodies, contact)
    return Go1Model(plant, instance, bodies[1], [joints[j] for j in actuated], feet,
                    m.body_ipos[1].copy(), float(m.body_subtreemass[1]), *gains.T)


def _add_body_joint(plant, m: mujoco.MjModel, b: int, bodies: dict) -> dict:
    """The joint of body b to its parent: a revolute joint for a hinge, none for the free trunk, else an error."""
    parent, name = bodies[int(m.body_parentid[b])], bodies[b].name()
    X_PB = _pose(m.body_pos[b], m.body_quat[b])
    if m.body_jntnum[b] == 0:
        plant.WeldFrames(parent.body_frame(), bodies[b].body_frame(), X_PB)
        return {}
    j = int(m.body_jntadr[b])
    kind = m.jnt_type[j]
    if b == 1 and m.body_jntnum[b] == 1 and kind == mujoco.mjtJoint.mjJNT_FREE:
        return {}  # the floating base: Drake adds its free joint at Finalize()
    if m.body_jntnum[b] != 1 or kind != mujoco.mjtJoint.mjJNT_HINGE:
        raise UserInputError(f"robot.model: body {name}: expected one hinge joint (Drake plant supports hinges and the free base)")
    if m.qpos0[m.jnt_qposadr[j]] != 0.0:
        raise UserInputError(f"robot.model: joint {_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, 'joint')} has a nonzero ref")
    dof = int(m.jnt_dofadr[j])
    if m.dof_frictionloss[dof] > 0:
        log.warning("Drake Go1: frictionloss of joint %d is not modelled", j)
    X_BJ = RigidTransform(m.jnt_pos[j].copy())
    jname = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
    F = plant.AddFrame(FixedOffsetFrame(f"{jname}_parent", parent.body_frame(), X_PB @ X_BJ))
    Mf = plant.AddFrame(FixedOffsetFrame(f"{jname}_child", bodies[b].body_frame(), X_BJ))
    joint = plant.AddJoint(RevoluteJoint(jname, F, Mf, m.jnt_axis[j].copy(), float(m.dof_damping[dof])))
    if m.jnt_limited[j]:
        joint.set_position_limits([m.jnt_range[j, 0]], [m.jnt_range[j, 1]])
    return {j: joint}


def _add_actuator(plant, m: mujoco.MjModel, a: int, joint, pd: bool) -> tuple[float, float, float]:
    """The actuator of MuJoCo's position actuator a, tau = clip(kp (q* - q) - kv q̇, forcerange), PD-controlled if pd;
    returns (kp, kv, force limit)."""
    kp, bias = float(m.actuator_gainprm[a, 0]), m.actuator_biasprm[a, :3]
    if m.actuator_gear[a, 0] != 1.0 or bias[0] != 0.0 or bias[1] != -kp:
        raise UserInputError(f"robot.model: actuator {a}: expected a position actuator with gear 1")
    lo, hi = m.actuator_forcerange[a]
    if not m.actuator_forcelimited[a] or lo != -hi:
        raise UserInputError(f"robot.model: actuator {a}: expected a symmetric force range")
    actuator = plant.AddJointActuator(_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator"), joint, float(hi))
    if pd:
        actuator.set_controller_gains(PdControllerGains(p=kp, d=float(-bias[2])))
    actuator.set_default_rotor_inertia(float(m.dof_armature[m.jnt_dofadr[int(m.actuator_trnid[a, 0])]]))
    actuator.set_default_gear_ratio(1.0)
    return kp, float(-bias[2]), float(hi)


def _collides(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    return bool((m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1]))


def _pair_friction(m: mujoco.MjModel, g1: int, g2: int) -> float:
    """The sliding friction MuJoCo uses for a geom pair: the higher-priority geom's, else the larger."""
    p1, p2 = m.geom_priority[g1], m.geom_priority[g2]
    if p1 != p2:
        return float(m.geom_friction[g1 if p1 > p2 else g2, 0])
    return float(max(m.geom_friction[g1, 0], m.geom_friction[g2, 0]))


def _add_geometry(plant, scene_graph, m: mujoco.MjModel, bodies: dict, contact: ContactSettings) -> list:
    """Illustration geometry for every robot geom; collision for the feet and the world geoms they touch."""
    world = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0]
    robot = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    feet = [g for g in robot if any(_collides(m, g, w) for w in world)]
    floors = [w for w in world if any(_collides(m, g, w) for g in feet)]
    if not feet:
        raise UserInputError("robot.model: no robot geom can touch the world (check contype/conaffinity)")
    body = m.geom_bodyid
    self_pairs = [(a, b) for a in robot for b in robot if a < b and body[a] != body[b] and _collides(m, a, b)
                  and body[a] != m.body_parentid[body[b]] and body[b] != m.body_parentid[body[a]]]
    if self_pairs:
        raise UserInputError(f"robot.model: {len(self_pairs)} robot self-collision pairs; the Drake plant models foot-floor contact only")
    mu = {_pair_friction(m, g, w) for g in feet for w in floors}
    if len(mu) != 1:
        raise UserInputError(f"robot.model: foot-floor pairs have different frictions {sorted(mu)}; expected one value")
    mu_pair = mu.pop()
    friction = CoulombFriction(mu_pair, mu_pair)
    for g in robot:
        shape = _shape(m, g)
        if shape is None:
            raise UserInputError(f"robot.model: geom {g} has a type the Drake plant does not draw ({m.geom_type[g]})")
        rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
        plant.RegisterVisualGeometry(bodies[int(m.geom_bodyid[g])], _pose(m.geom_pos[g], m.geom_quat[g]), shape,
                                     f"{_name(m, mujoco.mjtObj.mjOBJ_GEOM, g, 'geom')}_visual", np.asarray(rgba, dtype=float))
    g = float(np.linalg.norm(m.opt.gravity))
    weight = float(m.body_subtreemass[1]) * g / len(feet)
    ids = []
    for g in feet:
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_SPHERE:
            raise UserInputError(f"robot.model: contact geom {g} is not a sphere (the Drake plant's feet are spheres)")
        props = _foot_properties(contact, float(m.geom_size[g, 0]), weight, g, friction)
        ids.append(plant.RegisterCollisionGeometry(bodies[int(m.geom_bodyid[g])], _pose(m.geom_pos[g], m.geom_quat[g]),
                                                   _shape(m, g), _name(m, mujoco.mjtObj.mjOBJ_GEOM, g, "geom"), props))
    for w in floors:
        if m.geom_type[w] != mujoco.mjtGeom.mjGEOM_PLANE:
            raise UserInputError(f"robot.model: world geom {w} touched by the feet is not a plane")
        props = _half_pair_material(contact.static_penetration, weight, g, friction)
        if contact.contact_model != "point":
            AddRigidHydroelasticProperties(props)
        plant.RegisterCollisionGeometry(plant.world_body(), _pose(m.geom_pos[w], m.geom_quat[w]), HalfSpace(),
                                        _name(m, mujoco.mjtObj.mjOBJ_GEOM, w, "floor"), props)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))
    return ids


def _half_pair_material(delta: float, weight: float, g: float, friction) -> ProximityProperties:
    """Point-contact material of one side of a foot-floor pair; Drake combines two equal sides into stiffness k with
    k δ = weight, critically damped at that stance (springs in series: k = k₁k₂/(k₁+k₂), relaxation times add)."""
    stiffness = weight / delta
    tau = 2.0 * np.sqrt(delta / g)  # Kelvin-Voigt c = k τ = 2 sqrt(k m), m = weight / g; Hunt-Crossley c = k δ d
    props = ProximityProperties()
    AddContactMaterial(dissipation=tau / delta, point_stiffness=2.0 * stiffness, friction=friction, properties=props)
    props.AddProperty("material", "relaxation_time", tau / 2.0)
    return props


def _foot_properties(contact: ContactSettings, radius: float, weight: float, g: float, friction) -> ProximityProperties:
    """Contact material of a foot sphere: compliant hydroelastic with E π δ² = weight unless the model is point."""
    delta = contact.static_penetration
    props = _half_pair_material(delta, weight, g, friction)
    if contact.contact_model != "point":
        AddCompliantHydroelasticProperties(HYDRO_RESOLUTION * radius, weight / (np.pi * delta**2), props)
    return props
