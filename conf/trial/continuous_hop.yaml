# The paper's continuous hop (Sec. V): N hops in place from seated, then sit.
# Schema: ramiel_lab_trials.hop.ContinuousHopConfig.
defaults:
  - base_continuous_hop
  - _self_

hops: 7                 # number of lift-offs
hop_height_m: 0.4       # CoG jump height of each hop [m]
until_failure: false    # true: hop until the controller sees a failing hop coming, then
                        # land and sit (docs/hopping.md 'Until failure')
max_duration_s: 30.0
