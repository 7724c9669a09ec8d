# ramiel-lab top-level config. Groups: trial, backend, robot. See `ramiel-lab run --help`.
defaults:
  - ramiel_schema
  - robot: ramiel
  - backend: mujoco
  - trial: calibration
  - _self_

seed: 0                 # trial RNG (sensor noise, disturbances); robot.instance.seed is the power-up
results_dir: runs       # every trial writes one folder below this
calibration: latest     # "latest" for this robot instance, or a path to a calibration record
control_rate_hz: 1000.0

hydra:
  run:
    dir: ${results_dir}/${ramiel_trial_dirname:${trial.name},${seed}}
  sweep:
    dir: ${results_dir}/${ramiel_series_dirname:${trial.name}}
    subdir: ${ramiel_trial_dirname:${trial.name},${seed}}
  job:
    chdir: false
  job_logging:
    formatters:
      simple:
        format: "[%(asctime)s][%(levelname)s] %(message)s"
