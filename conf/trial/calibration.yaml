# The paper's jig routine (Sec. V): the jig fixes the joints at a known pose, each wire is
# wound at 0.5 N until it is no longer loose, and that winding length is stored as the
# wire's initial length for the jig pose.
defaults:
  - base_calibration
  - _self_
