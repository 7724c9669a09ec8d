# The paper's high jump (Sec. V): one jump from seated to a commanded CoG jump height,
# land on the leg, sit back onto the landing legs. Schema: ramiel_lab_trials.hop.HighJumpConfig.
defaults:
  - base_high_jump
  - _self_

commanded_height: 1.0   # CoG jump height [m] = apex CoG height - CoG height at lift-off
beyond_bound: refuse    # refuse | saturate a height beyond the physics bound
max_duration_s: 15.0
