"""Robot parameters as numpy arrays, built once from the ``robot`` config group."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

N_WIRES = 6
EXTEND_WIRES = (0, 1, 2)  # lift the body
RETRACT_WIRES = (3, 4, 5)  # pull the foot up
JOINT_NAMES = ("roll", "pitch", "slide")


@dataclass(frozen=True)
class RobotParams:
    cfg: Any  # the resolved robot config (a plain dict-like tree, read-only)
    body_anchors_m: np.ndarray  # (6, 3), body frame
    leg_anchors_m: np.ndarray  # (6, 3), leg frame
    q_min: np.ndarray  # (3,) roll, pitch [rad], slide [m]
    q_max: np.ndarray
    # drive constants read once (the config tree is slow to walk in a physics step)
    i_max_a: float = 0.0  # current limit
    i_stall_a: float = 0.0  # supply voltage / winding resistance
    i_emf_per_mps: float = 0.0  # back-EMF current per wire speed: Ke (rad/m) / R

    # ---- motor / drive, derived -------------------------------------------------
    @property
    def wire_force_per_amp_n(self) -> float:
        m = self.cfg.motor
        return m.torque_constant_nm_per_a * m.reduction / m.pulley_radius_m

    @property
    def motor_rad_per_wire_m(self) -> float:
        """Motor shaft angle per metre of wire wound (rad/m)."""
        m = self.cfg.motor
        return m.reduction / m.pulley_radius_m

    @property
    def spool_armature_kg(self) -> float:
        """Rotor inertia reflected to the wire, as an equivalent mass (kg)."""
        return self.cfg.motor.rotor_inertia_kgm2 * self.motor_rad_per_wire_m**2

    @property
    def total_mass_kg(self) -> float:
        return float(self.cfg.body.mass_kg + self.cfg.leg.mass_kg)

    def current_limits_a(self, wire_speed_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on motor current at a given winding speed (+ = winding in).

        The drive pushes at most ``current_limit_a`` and at most what the supply voltage
        can drive through the winding against the back-EMF:
        I in [max(-Imax, (-V - Ke w)/R), min(Imax, (V - Ke w)/R)],  w = motor rad/s.
        """
        i_emf = self.i_emf_per_mps * np.asarray(wire_speed_mps)
        hi = np.minimum(self.i_max_a, self.i_stall_a - i_emf)
        lo = np.maximum(-self.i_max_a, -self.i_stall_a - i_emf)
        return lo, hi


#: RobotParams by the JSON of the robot node's values: building the read-only tree costs
#: ~25 ms and a run needs it three to four times (the range check, the calibration
#: look-up, the trial); each caller gets its own arrays (see :func:`robot_params`)
_built: dict[str, RobotParams] = {}


def robot_params(robot_cfg: DictConfig | Any) -> RobotParams:
    """Build :class:`RobotParams` from the composed ``robot`` config node.

    A DictConfig's build is kept per process by its values; every call returns its own
    copies of the arrays (callers may change them), sharing the read-only config tree."""
    if isinstance(robot_cfg, DictConfig):
        values = OmegaConf.to_container(robot_cfg, resolve=True)
        key = json.dumps(values, sort_keys=True, default=repr)
        built = _built.get(key)
        if built is None:
            cfg = OmegaConf.create(values)
            OmegaConf.set_readonly(cfg, True)
            built = _build(cfg)
            if len(_built) >= _BUILT_MAX:  # a fit's worker meets many perturbed robots
                _built.pop(next(iter(_built)))
            _built[key] = built
        return dataclasses.replace(built, **{
            f.name: getattr(built, f.name).copy() for f in dataclasses.fields(built)
            if isinstance(getattr(built, f.name), np.ndarray)})
    return _build(robot_cfg)


_BUILT_MAX = 8


def _build(cfg: Any) -> RobotParams:
    wires = list(cfg.wires)
    if len(wires) != N_WIRES:
        from .errors import ConfigError

        raise ConfigError(f"robot.wires: expected {N_WIRES} wires, got {len(wires)}")
    g = cfg.gimbal
    m = cfg.motor
    r = float(m.winding_resistance_ohm)
    return RobotParams(
        cfg=cfg,
        body_anchors_m=np.array([w.body_anchor_m for w in wires], dtype=float),
        leg_anchors_m=np.array([w.leg_anchor_m for w in wires], dtype=float),
        q_min=np.array([g.roll_range_rad[0], g.pitch_range_rad[0], g.slide_range_m[0]], float),
        q_max=np.array([g.roll_range_rad[1], g.pitch_range_rad[1], g.slide_range_m[1]], float),
        i_max_a=float(m.current_limit_a),
        i_stall_a=float(m.supply_voltage_v) / r,
        i_emf_per_mps=float(m.back_emf_v_s_per_rad) * float(m.reduction / m.pulley_radius_m) / r,
    )
