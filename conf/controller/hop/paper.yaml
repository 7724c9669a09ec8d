# The paper's energy shaping (Sec. IV, eq. (3)) as published: E and E_des with the body
# mass m_B alone, the take-off speed from the commanded height, xd_des = sqrt(2 g h)/cos a
# (no spool inertia in E, no pick-up of the leg resting on the ground: a command h gives
# at most (m_B/M)^2 h of CoG rise). Every other gain as default.yaml, including what the
# paper does not have: the hop-to-hop energy adaptation (it acts from the second stance
# on, never in a single jump) and the foot placement's velocity term k_vel_s.
# The plant fit drives plant=lab with it (analysis/fit_lab_plant.py BASE_OVERRIDES): the
# numbers it compares with are the paper's experiments, made with the paper's controller
# (docs/plant.md §5). The default controller jumps higher on the same robot.
defaults:
  - default
  - _self_

use_spool_mass: false
leg_pickup_compensation: false
