# A series on a SLURM cluster: `ramiel-lab run -m hydra/launcher=slurm trial=... seed='range(16)'`.
# One SLURM job per trial (a job array), through hydra-submitit-launcher; the CLI stays in
# the foreground, shows the progress and writes series.json when the last job is done.
# results_dir must be on a filesystem the compute nodes share with the login node.
# Every submitit_slurm option can be set here or on the command line
# (hydra.launcher.partition=gpu, hydra.launcher.timeout_min=30, ...):
# https://hydra.cc/docs/plugins/submitit_launcher/
defaults:
  - submitit_slurm
  - _self_

partition: null       # the cluster's partition (`sinfo` lists them); null: the cluster's default
timeout_min: 20       # wall-clock limit of one trial's job, minutes (a continuous_hop trial takes
                      # seconds; the limit covers start-up, the automatic calibration and queueing)
cpus_per_task: 1      # the simulation is single-threaded: one core per trial
mem_gb: 2             # memory per job, GB (a trial needs a few hundred MB)
array_parallelism: 64 # at most this many trials at once
# where submitit keeps each job's pickled call, stdout and stderr (inside the series folder)
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
