# The paper's energy shaping (Sec. IV, eq. (3)) with its masses: E and E_des with the body
# mass m_B alone (no spool inertia in E), and the take-off speed from the commanded height
# as xd_des = sqrt(2 g h)/cos a — our reading of the paper's "it can also be determined from
# the target hopping height" (the paper gives no formula; the /cos a is this project's):
# no pick-up of the leg resting on the ground, so a command h gives at most (m_B/M)^2 h of
# CoG rise. ASSUMED: that the paper's robot ran this form (docs/plant.md §5).
# Every other gain as default.yaml, including what the paper does not have: the hop-to-hop
# energy adaptation (it acts from the second stance on, never in a single jump) and the
# foot placement's velocity term k_vel_s.
# The plant fit drives plant=lab with it (analysis/fit_lab_plant.py BASE_OVERRIDES): the
# numbers it compares with are the paper's experiments, made with the paper's controller
# (docs/plant.md §5). The default controller jumps higher on the same robot.
defaults:
  - default
  - _self_

use_spool_mass: false
leg_pickup_compensation: false
