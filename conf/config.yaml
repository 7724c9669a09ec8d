# ramiel-lab top-level config. Groups: trial, backend, plant, robot. See `ramiel-lab run --help`.
defaults:
  - ramiel_schema
  - robot: ramiel
  - estimator: default
  - controller: default
  - backend: mujoco
  - plant: ideal
  - trial: calibration
  - _self_
  # a series (-m) runs its trials in parallel, one worker per core (hydra.launcher.n_jobs
  # to change); hydra/launcher=slurm sends them to a SLURM cluster (conf/hydra/launcher/)
  - override hydra/launcher: joblib

seed: 0                 # trial RNG (sensor noise, disturbances); robot.instance.seed is the power-up
results_dir: runs       # every trial writes one folder below this
calibration: latest     # "latest" for this robot instance, or a path to a calibration record
control_rate_hz: 1000.0

hydra:
  run:
    dir: ${results_dir}/${ramiel_trial_dirname:${trial.name},${seed}}
  sweep:
    dir: ${ramiel_series_dir:${results_dir},${trial.name}}  # runs/series-<id>/ (see README, Series)
    subdir: ${ramiel_trial_dirname:${trial.name},${seed}}
  job:
    chdir: false
  job_logging:
    formatters:
      simple:
        format: "[%(asctime)s][%(levelname)s] %(message)s"
  help:
    app_name: ramiel-lab run
    header: |
      ramiel-lab run [OVERRIDES...] [-m] [--cfg job|hydra|all] [--info]
      Run one RAMIEL trial (or a series with -m) and record it under results_dir.
    footer: |
      Examples:
        ramiel-lab run trial=calibration
        ramiel-lab run trial=calibration robot.instance.seed=3 results_dir=/data/runs
        ramiel-lab run -m trial=calibration robot.instance.seed='range(4)'
        ramiel-lab run -m trial=continuous_hop seed='range(16)' hydra.launcher.n_jobs=2
        ramiel-lab run -m trial=continuous_hop seed='range(16)' resume=true   # finish a stopped series
        ramiel-lab run -m hydra/launcher=slurm trial=continuous_hop seed='range(64)'
      A series (-m) runs its trials in parallel (hydra/launcher: joblib, submitit_local, slurm) into
      results_dir/series-<id>/ with series.json; resume=true|SERIES_DIR skips the trials already done.
      Hydra's own flags: ramiel-lab run --hydra-help
    template: |
      ${hydra.help.header}
      == Config groups (pick one option each: group=option; base_* are the schemas the options inherit, not choices) ==
      $APP_CONFIG_GROUPS
      == Config (override any key: key=value) ==
      $CONFIG
      ${hydra.help.footer}
