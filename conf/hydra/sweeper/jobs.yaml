# Every sweep's (conf/config.yaml): Hydra's basic sweeper with the preflight's plan (platform/job_sweeper.py):
# jobs that already finished are not launched, a failed job does not stop the others, and the jobs'
# table (state, step, return, ETA, run) is shown while they run and at the end.
_target_: platform.job_sweeper.JobSweeper
max_batch_size: null       # jobs per launch: set from the launcher by conf/config.yaml
params: null               # an experiment's matrix (conf/experiment/)
progress_every_s: 10       # the table is read from the tracking store this often
