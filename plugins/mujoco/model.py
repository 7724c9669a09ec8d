"""The RAMIEL MuJoCo model, built with :class:`mujoco.MjSpec` from :class:`RobotParams` only.

Every physical number comes from the robot config (``conf/robot/ramiel.yaml``); the backend
config only adds numerics (timestep, integrator, solver) and the virtual parts that have no
physical counterpart (spool slider mass, wire reserve, spool end stops). See README.md in
this folder for the modelling choices.

Tree (world frame z up)::

    world
    ├── floor (plane)
    └── ramiel            free joint "root"; origin = gimbal centre; core inertial
        ├── landing_leg0..2   hinge + torsion spring, capsule + foot sphere
        ├── spool0..5         slide "spool{i}" (armature = reflected rotor inertia)
        └── gimbal_roll       hinge "roll" about x
            └── gimbal_pitch  hinge "pitch" about y
                └── leg       slide "slide" along -z (leg frame = body at slide 0)

Wire i is a limited spatial tendon ``spool{i}`` -> ``transit{i}`` (body) -> ``anchor{i}``
(leg), range [0, D0 + L_ref_i]: a rope, zero force while slack. The spool site sits D0 from
the transit point and slides away from it as the motor winds in, so the tendon length is
D0 + s_i + g_i(q) and the rope is taut when s_i + g_i(q) = L_ref_i.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import asdict, dataclass, is_dataclass
from typing import Any

import mujoco
import numpy as np

from ramiel_lab.kinematics import WireKinematics
from ramiel_lab.robot import EXTEND_WIRES, N_WIRES, RobotParams

from .config import MujocoBackendConfig

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1  # robot never collides with itself
FLOOR_CONTYPE, FLOOR_CONAFFINITY = 1, 2


def _cfg(backend_cfg: Any) -> Any:
    return MujocoBackendConfig() if backend_cfg is None else backend_cfg


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _pa(m: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis term of a point mass m at offset d."""
    d = np.asarray(d, float)
    return m * (float(d @ d) * np.eye(3) - np.outer(d, d))


def _full(i: np.ndarray) -> list[float]:
    """3x3 inertia -> MuJoCo fullinertia (xx, yy, zz, xy, xz, yz)."""
    return [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]


def joint_grid(robot: RobotParams, n: int = 9) -> np.ndarray:
    """An n x n x n grid over (roll, pitch, slide) including the range corners."""
    axes = [np.linspace(robot.q_min[k], robot.q_max[k], n) for k in range(3)]
    return np.array(list(itertools.product(*axes)))


def wire_reference_lengths(robot: RobotParams, reserve_m: float) -> np.ndarray:
    """L_ref per wire: the longest path g_i(q) over the joint range plus a reserve, so a
    taut wire always has at least ``reserve_m`` of winding (s_i >= reserve_m)."""
    kin = WireKinematics(robot)
    g = np.array([kin.lengths(q) for q in joint_grid(robot, 11)])
    return g.max(axis=0) + float(reserve_m)


@dataclass(frozen=True)
class LandingLegGeometry:
    hinge_m: np.ndarray  # (3,) body frame
    axis: np.ndarray  # (3,) hinge axis, + splays outward
    direction: np.ndarray  # (3,) unit vector hinge -> foot at the rest angle


def landing_legs(robot: RobotParams) -> list[LandingLegGeometry]:
    ll = robot.cfg.landing_legs
    out = []
    for az_deg in list(ll.azimuth_deg)[: int(ll.count)]:
        az = np.deg2rad(az_deg)  # config is in degrees by name; the model is in radians
        radial = np.array([np.cos(az), np.sin(az), 0.0])
        tangent = np.array([-np.sin(az), np.cos(az), 0.0])  # z x radial
        th = float(ll.rest_angle_rad)
        direction = np.sin(th) * radial - np.cos(th) * np.array([0.0, 0.0, 1.0])
        hinge = ll.hinge_radius_m * radial + np.array([0.0, 0.0, ll.hinge_z_m])
        out.append(LandingLegGeometry(hinge, -tangent, direction))
    return out


def _spool_direction(robot: RobotParams, i: int) -> np.ndarray:
    """Unit vector from the transit point away from the leg, at the mid pose: the spool
    sits on the continuation of the wire beyond its transit point."""
    q_mid = 0.5 * (robot.q_min + robot.q_max)
    q_mid[:2] = 0.0
    a = robot.leg_anchors_m[i].copy()
    a[2] -= q_mid[2]  # leg frame -> body frame; rotation is identity at roll = pitch = 0
    return _unit(robot.body_anchors_m[i] - a)


def build_spec(robot: RobotParams, backend_cfg: Any = None) -> mujoco.MjSpec:
    """The full scene (floor + robot) as an MjSpec, not yet compiled."""
    bc = _cfg(backend_cfg)
    c = robot.cfg
    spec = mujoco.MjSpec()
    spec.modelname = f"{c.name}_scene"
    spec.compiler.degree = False  # <compiler angle="radian">: every angle here is radians
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.autolimits = True
    opt = spec.option
    opt.timestep = 1.0 / float(bc.physics_rate_hz)
    if bc.integrator not in _INTEGRATORS:
        from ramiel_lab.errors import ConfigError

        raise ConfigError(f"backend.integrator: {bc.integrator!r} not in {sorted(_INTEGRATORS)} "
                          "(RK4 cannot split mj_step1/mj_step2)")
    opt.integrator = _INTEGRATORS[bc.integrator]
    opt.iterations = int(bc.solver_iterations)
    opt.tolerance = float(bc.solver_tolerance)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.stat.center = [0.0, 0.0, 0.6]
    spec.stat.extent = 1.5

    world = spec.worldbody
    world.add_light(pos=[0.0, 0.0, 4.0], dir=[0.0, 0.0, -1.0], diffuse=[0.8, 0.8, 0.8])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
                   rgba=[0.55, 0.6, 0.65, 1.0], contype=FLOOR_CONTYPE,
                   conaffinity=FLOOR_CONAFFINITY)

    def robot_geom(body, **kw):
        return body.add_geom(contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, **kw)

    # ---------------------------------------------------------------- masses and inertia
    lls = landing_legs(robot)
    ll = c.landing_legs
    d0 = float(c.wire.spool_virtual_length_m)
    spool_dirs = [_spool_direction(robot, i) for i in range(N_WIRES)]
    spool_pos = [robot.body_anchors_m[i] + d0 * spool_dirs[i] for i in range(N_WIRES)]
    ring_m = float(c.gimbal.ring_mass_kg)
    ring_i = ring_m * float(c.gimbal.ring_radius_m) ** 2 * np.array([0.5, 0.5, 1.0])
    spool_m = float(bc.spool_mass_kg)
    spool_i = spool_m * 1e-4  # a 1e-5 kg point-like slider

    ll_parts = []  # (mass, com, inertia about own com) of every part rigid with the body
    for g in lls:
        com = g.hinge_m + 0.5 * ll.length_m * g.direction
        perp = np.eye(3) - np.outer(g.direction, g.direction)
        i_rod = ll.mass_kg * ll.length_m**2 / 12.0 * perp
        i_rod += ll.mass_kg * ll.foot_radius_m**2 * 0.4 * np.eye(3)
        ll_parts.append((float(ll.mass_kg), com, i_rod))
    others = list(ll_parts)
    others += [(ring_m, np.zeros(3), np.diag(ring_i))] * 2
    others += [(spool_m, p, spool_i * np.eye(3)) for p in spool_pos]
    m_body = float(c.body.mass_kg)
    com_body = np.asarray(c.body.com_m, float)
    m_core = m_body - sum(p[0] for p in others)
    if m_core <= 0:
        from ramiel_lab.errors import ConfigError

        raise ConfigError("robot.body.mass_kg is smaller than its landing legs, rings, spools")
    com_core = (m_body * com_body - sum(p[0] * p[1] for p in others)) / m_core
    i_core = np.diag(np.asarray(c.body.inertia_kgm2, float)).copy()
    for m, com, i_own in others:
        i_core -= i_own + _pa(m, com - com_body)
    i_core -= _pa(m_core, com_core - com_body)

    # ---------------------------------------------------------------- robot body
    body = world.add_body(name="ramiel", pos=[0.0, 0.0, float(c.seated_height_m)])
    body.add_freejoint(name="root")
    body.explicitinertial = True
    body.mass = m_core
    body.ipos = com_core
    body.fullinertia = _full(i_core)
    robot_geom(
        body,
        name="body",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(c.body.half_size_m),
        pos=list(c.body.box_center_m),
        rgba=[0.85, 0.85, 0.9, 0.6],
    )
    body.add_site(
        name="imu", pos=list(c.body.imu_pos_m), size=[0.01, 0.01, 0.01], rgba=[1.0, 0.5, 0.0, 1.0]
    )

    for k, (g, part) in enumerate(zip(lls, ll_parts, strict=False)):
        b = body.add_body(name=f"landing_leg{k}", pos=g.hinge_m)
        b.explicitinertial = True
        b.mass = part[0]
        b.ipos = part[1] - g.hinge_m
        b.fullinertia = _full(part[2])
        b.add_joint(
            name=f"landing_leg{k}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=g.axis,
            stiffness=float(ll.spring_stiffness_nm_per_rad),
            springref=0.0,
            damping=float(ll.spring_damping_nms_per_rad),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=list(ll.range_rad),
        )
        end = ll.length_m * g.direction
        robot_geom(
            b,
            name=f"landing_leg{k}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.0, 0.0, 0.0, *end],
            size=[0.5 * ll.foot_radius_m, 0, 0],
            rgba=[0.3, 0.3, 0.35, 1.0],
        )
        robot_geom(
            b,
            name=f"landing_foot{k}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            pos=end,
            size=[float(ll.foot_radius_m), 0, 0],
            rgba=[0.1, 0.1, 0.1, 1.0],
        )

    spool_lo, spool_hi = float(bc.spool_min_m), float(bc.spool_max_m)
    if not -d0 < spool_lo < 0.0:
        from ramiel_lab.errors import ConfigError

        raise ConfigError(f"backend.spool_min_m must lie in (-D0, 0) = ({-d0}, 0)")
    mot = c.motor
    for i in range(N_WIRES):
        b = body.add_body(name=f"spool{i}", pos=spool_pos[i])
        b.explicitinertial = True
        b.mass = spool_m
        b.ipos = [0.0, 0.0, 0.0]  # (MjSpec.to_xml writes an <inertial> only with ipos set)
        b.inertia = [spool_i] * 3
        b.add_joint(
            name=f"spool{i}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=spool_dirs[i],
            armature=robot.spool_armature_kg,
            frictionloss=float(mot.spool_friction_n),
            damping=float(mot.spool_damping_ns_per_m),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=[spool_lo, spool_hi],
        )
        b.add_site(name=f"spool{i}", size=[0.006, 0.006, 0.006], rgba=[0.2, 0.2, 0.9, 1.0])
        body.add_site(
            name=f"transit{i}",
            pos=robot.body_anchors_m[i],
            size=[0.008, 0.008, 0.008],
            rgba=[0.9, 0.2, 0.2, 1.0],
        )

    # ---------------------------------------------------------------- gimbal and leg
    gm = c.gimbal
    roll = body.add_body(name="gimbal_roll")
    roll.explicitinertial = True
    roll.mass = ring_m
    roll.ipos = [0.0, 0.0, 0.0]
    roll.inertia = ring_i
    roll.add_joint(
        name="roll",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[1.0, 0.0, 0.0],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        range=list(gm.roll_range_rad),
        damping=float(gm.hinge_damping_nms_per_rad),
    )
    pitch = roll.add_body(name="gimbal_pitch")
    pitch.explicitinertial = True
    pitch.mass = ring_m
    pitch.ipos = [0.0, 0.0, 0.0]
    pitch.inertia = ring_i
    pitch.add_joint(
        name="pitch",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 1.0, 0.0],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        range=list(gm.pitch_range_rad),
        damping=float(gm.hinge_damping_nms_per_rad),
    )
    lg = c.leg
    leg = pitch.add_body(name="leg")
    leg.explicitinertial = True
    leg.mass = float(lg.mass_kg)
    leg.ipos = [0.0, 0.0, float(lg.com_z_m)]
    leg.inertia = list(lg.inertia_kgm2)
    leg.add_joint(
        name="slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[0.0, 0.0, -1.0],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        range=list(gm.slide_range_m),
        damping=float(gm.slide_damping_ns_per_m),
        frictionloss=float(gm.slide_friction_n),
    )
    half_len = 0.5 * (lg.top_z_m - lg.foot_z_m)
    robot_geom(
        leg,
        name="pipe",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.0, 0.0, 0.5 * (lg.top_z_m + lg.foot_z_m)],
        size=[lg.pipe_half_width_m, lg.pipe_half_width_m, half_len],
        rgba=[0.75, 0.75, 0.78, 1.0],
    )
    robot_geom(
        leg,
        name="foot",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=[0.0, 0.0, lg.foot_z_m],
        size=[lg.foot_radius_m, 0, 0],
        friction=[lg.foot_friction, 0.005, 0.0001],
        solref=list(lg.foot_solref),
        rgba=[0.1, 0.1, 0.1, 1.0],
    )
    for i in range(N_WIRES):
        leg.add_site(
            name=f"anchor{i}",
            pos=robot.leg_anchors_m[i],
            size=[0.008, 0.008, 0.008],
            rgba=[0.2, 0.8, 0.2, 1.0],
        )

    # ---------------------------------------------------------------- wires and motors
    l_ref = wire_reference_lengths(robot, bc.wire_reserve_m)
    w = c.wire
    for i in range(N_WIRES):
        t = spec.add_tendon(
            name=f"wire{i}",
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=[0.0, d0 + float(l_ref[i])],
            width=0.5 * float(w.diameter_m),
            solref_limit=[float(w.solreflimit_timeconst_s), float(w.solreflimit_dampratio)],
            rgba=[0.9, 0.5, 0.1, 1.0] if i in EXTEND_WIRES else [0.1, 0.6, 0.9, 1.0],
        )
        t.wrap_site(f"spool{i}")
        t.wrap_site(f"transit{i}")
        t.wrap_site(f"anchor{i}")
    gear = robot.wire_force_per_amp_n
    imax = float(mot.current_limit_a)
    for i in range(N_WIRES):
        a = spec.add_actuator(
            name=f"motor{i}", target=f"spool{i}", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        a.gear[0] = gear  # ctrl = current [A]; + winds in (increases s, tightens the wire)
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [-imax, imax]
    for i in range(N_WIRES):
        spec.add_sensor(
            name=f"tension{i}",
            type=mujoco.mjtSensor.mjSENS_TENDONLIMITFRC,
            objtype=mujoco.mjtObj.mjOBJ_TENDON,
            objname=f"wire{i}",
        )
    for nm, typ in (
        ("imu_acc", mujoco.mjtSensor.mjSENS_ACCELEROMETER),
        ("imu_gyro", mujoco.mjtSensor.mjSENS_GYRO),
        ("imu_vel", mujoco.mjtSensor.mjSENS_VELOCIMETER),
    ):
        spec.add_sensor(name=nm, type=typ, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")

    # ---------------------------------------------------------------- calibration jig
    solref, solimp = list(bc.jig_solref), list(bc.jig_solimp)
    for jn in ("roll", "pitch", "slide"):
        spec.add_equality(
            name=f"jig_{jn}",
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1=jn,
            active=False,
            solref=solref,
            solimp=solimp,
        )
    spec.add_equality(
        name="jig_weld",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="ramiel",
        name2="world",
        active=False,
        solref=solref,
        solimp=solimp,
    )
    return spec


def build_model(robot: RobotParams, backend_cfg: Any = None) -> mujoco.MjModel:
    return build_spec(robot, backend_cfg).compile()


def scene_xml(robot: RobotParams, backend_cfg: Any = None) -> str:
    """The compiled scene as MJCF text that MuJoCo's own tools open (``simulate``,
    ``MjModel.from_xml_path``); same bodies, tendons, actuators as :func:`build_model`."""
    spec = build_spec(robot, backend_cfg)
    spec.compile()
    return spec.to_xml()


def model_hash(xml: str) -> str:
    return hashlib.sha256(xml.encode()).hexdigest()[:16]


#: compiled scenes of this process, by :func:`_scene_key`: ``ramiel-lab run``'s range
#: check compiles the scene (``MujocoBackend.check_config``) and the backend then builds
#: the same one; building the spec costs ~20 ms, its MJCF text ~1.5 ms, the copy ~0.3 ms
_compiled: dict[str, tuple[mujoco.MjModel, str]] = {}
_COMPILED_MAX = 8  # a series' jobs in one worker each build one or two scenes


def _plain(x: Any) -> Any:
    """``x`` as JSON-able values (what :func:`build_spec` reads from it)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(x, (DictConfig, ListConfig)):
        return OmegaConf.to_container(x, resolve=True)
    if is_dataclass(x) and not isinstance(x, type):
        return asdict(x)
    if isinstance(x, np.ndarray):
        return [x.dtype.str, list(x.shape), x.tobytes().hex()]
    return x


def _scene_key(robot: RobotParams, backend_cfg: Any) -> str | None:
    """Everything :func:`build_spec` reads (the robot's config tree and every field of
    :class:`RobotParams`, the backend config), as one string; None if some value has no
    exact JSON form (then the scene is compiled afresh)."""
    fields = {k: _plain(v) for k, v in vars(robot).items()}
    try:
        return json.dumps([type(robot).__qualname__, fields, _plain(_cfg(backend_cfg))],
                          sort_keys=True, allow_nan=True)
    except (TypeError, ValueError):
        return None


def compiled_scene(robot: RobotParams, backend_cfg: Any = None) -> tuple[mujoco.MjModel, str]:
    """The compiled scene and the SHA-256 prefix of its MJCF (:func:`model_hash`), compiled
    once per process for the same inputs: each call returns its own copy of the model
    (the backend's plant changes its parameters), equal bit for bit to a fresh
    ``build_model(robot, backend_cfg)``. MuJoCo's ``ValueError`` for a bad model passes."""
    key = _scene_key(robot, backend_cfg)
    hit = _compiled.get(key) if key is not None else None
    if hit is None:
        spec = build_spec(robot, backend_cfg)
        model = spec.compile()
        hit = (model, model_hash(spec.to_xml()))
        if key is not None:
            if len(_compiled) >= _COMPILED_MAX:
                _compiled.pop(next(iter(_compiled)))
            _compiled[key] = hit
    return copy.deepcopy(hit[0]), hit[1]


@dataclass(frozen=True)
class ModelIndex:
    """Ids and addresses the backend and tests need, looked up by name once."""

    body: int
    leg: int
    root_qpos: int  # 7: pos, quat (w, x, y, z)
    root_dof: int  # 6
    joint_qpos: np.ndarray  # (3,) roll, pitch, slide
    joint_dof: np.ndarray  # (3,)
    landing_qpos: np.ndarray  # (nl,)
    spool_qpos: np.ndarray  # (6,)
    spool_dof: np.ndarray  # (6,)
    tendon: np.ndarray  # (6,)
    tension_adr: np.ndarray  # (6,) sensordata addresses
    acc_adr: int
    gyro_adr: int
    vel_adr: int
    imu_site: int
    foot_geom: int
    floor_geom: int
    robot_geoms: np.ndarray
    eq_joint: np.ndarray  # (3,) jig roll, pitch, slide
    eq_weld: int
    d0_m: float
    l_ref_m: np.ndarray  # (6,)

    @staticmethod
    def of(model: mujoco.MjModel, robot: RobotParams) -> ModelIndex:
        def jid(n):
            return model.joint(n).id

        def sadr(n):
            return int(model.sensor_adr[model.sensor(n).id])

        joints = [jid(n) for n in ("roll", "pitch", "slide")]
        spools = [jid(f"spool{i}") for i in range(N_WIRES)]
        landing = [
            j for j in range(model.njnt) if (model.joint(j).name or "").startswith("landing_leg")
        ]
        tendons = np.array([model.tendon(f"wire{i}").id for i in range(N_WIRES)])
        body = model.body("ramiel").id
        floor = model.geom("floor").id
        robot_geoms = np.array([g for g in range(model.ngeom) if g != floor])
        d0 = float(robot.cfg.wire.spool_virtual_length_m)
        root = jid("root")
        return ModelIndex(
            body=body,
            leg=model.body("leg").id,
            root_qpos=int(model.jnt_qposadr[root]),
            root_dof=int(model.jnt_dofadr[root]),
            joint_qpos=model.jnt_qposadr[joints].copy(),
            joint_dof=model.jnt_dofadr[joints].copy(),
            landing_qpos=model.jnt_qposadr[landing].copy(),
            spool_qpos=model.jnt_qposadr[spools].copy(),
            spool_dof=model.jnt_dofadr[spools].copy(),
            tendon=tendons,
            tension_adr=np.array([sadr(f"tension{i}") for i in range(N_WIRES)]),
            acc_adr=sadr("imu_acc"),
            gyro_adr=sadr("imu_gyro"),
            vel_adr=sadr("imu_vel"),
            imu_site=model.site("imu").id,
            foot_geom=model.geom("foot").id,
            floor_geom=floor,
            robot_geoms=robot_geoms,
            eq_joint=np.array([model.equality(f"jig_{n}").id for n in ("roll", "pitch", "slide")]),
            eq_weld=model.equality("jig_weld").id,
            d0_m=d0,
            l_ref_m=model.tendon_range[tendons, 1] - d0,
        )


def pose_wire_kinematics(
    model: mujoco.MjModel, data: mujoco.MjData, idx: ModelIndex, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """g(q) (6,) and J_m(q) = dg/dq (6, 3) evaluated by MuJoCo: poses ``data`` (use a
    scratch MjData, not the simulation's) at joint state q and reads the tendon lengths and
    the tendon Jacobian columns of roll, pitch, slide. Matches
    :class:`ramiel_lab.kinematics.WireKinematics` to ~1e-15 (tests/test_kinematics.py)."""
    data.qpos[idx.joint_qpos] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    g = data.ten_length[idx.tendon] - idx.d0_m - data.qpos[idx.spool_qpos]
    if data.ten_J.ndim == 1:  # sparse (MuJoCo >= 4)
        dense = np.zeros((model.ntendon, model.nv))
        mujoco.mju_sparse2dense(
            dense, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind
        )
    else:
        dense = data.ten_J.reshape(model.ntendon, model.nv)
    return g, dense[np.ix_(idx.tendon, idx.joint_dof)]
