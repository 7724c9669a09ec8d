# Rise from seated onto the one leg, hold the body level at the slide target, sit down
# (trials/stand.py). Gains: controller/stand (conf/controller/stand/default.yaml).
defaults:
  - base_stand
  - _self_

slide_target_m: 0.30      # x0 [m]; seated, the foot touches the floor at slide ~0.16
rise_s: 2.0
hold_s: 3.0
sit_s: 3.0
release_s: 0.5
max_body_tilt_rad: 0.25   # fall limits, judged on the estimates
max_leg_tilt_rad: 0.35
min_landing_clearance_m: 0.0
seated_clearance_m: 0.01
align_s: 2.4              # seated: foot lifted align_lift_m off the floor, leg aligned to the body;
                          # the last half averages the accelerometer for the level reference
align_lift_m: 0.01
liftoff_clearance_m: -0.005
