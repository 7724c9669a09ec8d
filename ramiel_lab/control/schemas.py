"""Schemas of the ``controller`` config group: one controller for every backend.

``conf/controller/default.yaml`` holds the pipeline settings (tension QP, pretension,
stale-calibration threshold) and pulls the phase controllers' gains from two nested
groups: ``controller/stand`` (:class:`StandGains`, used by :mod:`ramiel_lab.control.stand`)
and ``controller/hop`` (:class:`HopGains`, :mod:`ramiel_lab.control.hopping`).

A leaf module: it imports nothing of ``ramiel_lab`` but the core schema leaf and the
exception tree, so the config layer (:mod:`ramiel_lab.config`) registers these without
importing the controllers, and the controllers import their schema without importing the
config layer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from ..errors import ConfigError
from ..schemas import STALE_RESIDUAL_M


@dataclass
class TensionQPConfig:
    """Settings of the tension QP (``controller.qp``, :mod:`ramiel_lab.control.tension`)."""

    solver: str = "daqp"  # one of solver_names(): "daqp" (hot path), "cvxpy" (reference)
    f_min_n: float = 5.0  # keep every wire taut
    f_max_n: float = 230.0  # drive limit (50 A)
    # accept the equality QP only if max|−J_mᵀ f − τ| ≤ eq_tol  [N·m for roll/pitch, N for slide]
    eq_tol: float = 1e-6
    # fallback W = diag(roll [1/(N·m)], pitch [1/(N·m)], slide [1/N]): attitude above thrust
    fallback_weights: list[float] = field(default_factory=lambda: [1000.0, 1000.0, 1.0])
    # fallback ε [1/N²]: tension penalty that makes the fallback unique; biases the
    # achieved τ by about ε·|f|/w (≈ 0.02 N of slide force at the defaults)
    fallback_reg: float = 1e-4


@dataclass
class StandGains:
    """Schema of ``controller/stand`` (``conf/controller/stand/default.yaml``): the gains of
    :mod:`ramiel_lab.control.stand`."""

    # ---- slide (along the leg), PD on the reference + weight feed-forward --------------
    slide_kp_n_per_m: float = 4000.0
    slide_kd_ns_per_m: float = 300.0
    slide_ki_n_per_m_s: float = 0.0  # integral on the slide error while holding
    slide_ff_ramp_s: float = 0.3  # weight feed-forward ramps in over this time
    # ---- balance LQR (per plane) on [leg angle, body angle, rates, ∫ joint angle] ------
    lqr_q_leg_per_rad2: float = 300.0
    lqr_q_body_per_rad2: float = 1000.0
    lqr_q_leg_rate: float = 3.0
    lqr_q_body_rate: float = 3.0
    lqr_q_joint_integral: float = 300.0
    lqr_r_per_nm2: float = 1.0
    # ---- seated (landing legs carry the body): PD on the joint angle -------------------
    joint_kp_nm_per_rad: float = 200.0
    joint_kd_nms_per_rad: float = 10.0
    max_attitude_torque_nm: float = 20.0  # clip of the commanded gimbal torque
    rate_filter_tc_s: float = 0.01  # first-order low-pass on gyro and joint rates (0: off)
    # Madgwick gain while balancing on the foot: the IMU sits on top of an inverted
    # pendulum whose horizontal accelerations (~0.2 m/s² per N m of gimbal torque) the
    # accelerometer reads as tilt; at the estimator's seated gain the attitude error
    # they cause feeds back through the LQR and the body sways (measured: 0.07 rad at
    # β = 0.01, unstable at 0.04). 0: pure gyro integration from the seated level
    # reference (with the 2.4 s align; at 0.6 s align β = 0.002 did better, 0 worse).
    # Seated, the estimator's own β applies.
    madgwick_beta_standing: float = 0.0

    def __post_init__(self) -> None:  # runs where the controller reads them (as_dataclass)
        for k in ("slide_kp_n_per_m", "slide_kd_ns_per_m", "lqr_r_per_nm2",
                  "max_attitude_torque_nm"):
            if not float(getattr(self, k)) > 0.0:
                raise ConfigError(f"controller.stand.{k} must be > 0")


@dataclass
class HopGains:
    """Schema of ``controller/hop`` (``conf/controller/hop/*.yaml``): every gain of
    :mod:`ramiel_lab.control.hopping` (its module docstring explains them)."""

    # ---- phase detection (estimated slide against x0) --------------------------------
    x0_m: float = 0.72  # slide held in flight (leg length at touchdown)
    phase_threshold_m: float = 0.02  # flight when x̂ > x0 − this (lift-off) …
    touchdown_threshold_m: float = 0.01  # … stance again when x̂ < x0 − this (touchdown)
    min_flight_s: float = 0.06  # a touchdown is not accepted this soon after lift-off
    min_stance_s: float = 0.03  # a lift-off is not accepted this soon after touchdown
    liftoff_min_speed_mps: float = 0.3  # lift-off only while extending at least this fast
    # ---- stance ------------------------------------------------------------------
    kp_att_nm_per_rad: float = 60.0  # body levelling PD on roll/pitch
    kd_att_nms_per_rad: float = 10.0
    ff_force_n: float = 450.0  # F_F along the slide
    k_energy: float = 8.0  # k_E [1/(m/s · J) · N] = N / (J · m/s)
    f_slide_max_n: float = 2000.0  # |slide force| clip before the QP (the QP saturates)
    stance_min_force_n: float = 20.0  # stance slide force ≥ this: the foot stays pressed
    use_spool_mass: bool = True  # m_eff = m_B + armature · Σ J_is² in E
    # ẋ_des = √(2gh)·(M/m_B)/cos α: the leg resting on the ground at lift-off is picked up
    # by the body (DESIGN.md §5 'Thrust'). False: ẋ_des = √(2gh)/cos α, our reading of the
    # paper's (the CoG then rises (m_B/M)² h at most; controller/hop=paper)
    leg_pickup_compensation: bool = True
    # hop-to-hop energy adaptation (0 = off): after each lift-off the estimated lift-off
    # energy E_lo is compared with a reference E_ref (E_des at the first lift-off, then
    # the first hop's own E_lo: docs/hopping.md); the stance target becomes E_des + δ with
    # δ ← clip(δ + gain·(E_ref − E_lo), 0, max) when |E_ref − E_lo| > deadband·E_ref
    energy_adapt_gain: float = 1.5
    energy_adapt_deadband: float = 0.1
    energy_adapt_max_j: float = 150.0
    # ---- flight ------------------------------------------------------------------
    kp_slide_n_per_m: float = 4000.0  # hold x0
    kd_slide_ns_per_m: float = 150.0
    kp_leg_nm_per_rad: float = 150.0  # gimbal PD to the foot-placement angles
    kd_leg_nms_per_rad: float = 6.0
    k_foot_s: float = 0.12  # p0 = k · v_H
    k_vel_s: float = 0.08  # + k_v (v_H − v_des)
    k_pos_per_s: float = 1.0  # v_des = −k_pos (p̂ − p_start)
    v_des_max_mps: float = 0.2
    max_foot_angle_rad: float = 0.35  # clip of the foot-placement leg angle (world)
    # ---- start (seated) ------------------------------------------------------------
    align_time_s: float = 0.25  # seated: turn the leg vertical (world) before the push
    align_slide_force_n: float = -3.0  # … with the foot almost unloaded
    push_force_n: float = 450.0
    push_time_s: float = 0.06
    # ---- end (onto the landing legs) -------------------------------------------------
    land_kd_ns_per_m: float = 3000.0  # the paper's large D gain …
    land_descent_mps: float = 1.0  # … towards this sinking speed onto the landing legs
    land_min_force_n: float = 15.0  # keep the foot pressed (no bounce off the ground)
    land_leg_hold_m: float = 0.1  # below seated slide + this: gimbal only damped
    land_level: bool = True  # keep the body level while landing
    seated_slide_tol_m: float = 0.06  # seated: x̂ < seated slide + this …
    seated_speed_mps: float = 0.05  # … and |ẋ| below this …
    seated_hold_s: float = 0.3  # … for this long
    sit_time_s: float = 0.5  # then hold this long before the trial ends
    # (the seated slide is robot.seated_slide_m, the stroke end robot.q_max[2])
    # ---- end stop and wires -----------------------------------------------------------
    endstop_guard_m: float = 0.08  # extra braking within this of the stroke end
    endstop_k_n_per_m: float = 20000.0
    k_wire_ns_per_m: float = 50.0  # slack wire: extra tension per m/s of spool lag
    k_slack_per_s: float = 5.0  # close the slack at k·slack …
    slack_close_max_mps: float = 0.3  # … at most this fast relative to the path
    slack_deadband_m: float = 0.003  # calibration / stretch: below this a wire is taut
    wire_extra_max_n: float = 150.0
    # ---- until failure (trial.until_failure=true only): early warnings, estimates only ----
    warn_speed_mps: float = 0.8  # flight: T265 horizontal speed above this …
    warn_joint_margin_rad: float = 0.15  # … or a gimbal joint within this of its range …
    warn_tilt_rad: float = 0.5  # … or the body tilted more than this (stance/flight) …
    warn_persist_s: float = 0.02  # … for this long: stop hopping, land and sit


@dataclass
class ControllerConfig:
    qp: TensionQPConfig = field(default_factory=TensionQPConfig)
    pretension_n: float = 5.0  # every wire, seated, before the estimator starts
    pretension_s: float = 0.4
    # seated and limp before the pretension: the mean gyro rate is the gyro's bias (the
    # pretension itself rocks the body, so it cannot be measured then)
    gyro_bias_s: float = 1.0
    stale_residual_m: float = STALE_RESIDUAL_M  # RMS misfit of six lengths to one pose
    stand: Any = MISSING  # controller/stand/*.yaml (StandGains)
    hop: Any = MISSING  # controller/hop/*.yaml (HopGains)
