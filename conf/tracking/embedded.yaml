# MLflow tracking. uri null: the embedded store, one sqlite file at mlruns/mlflow.db under
# the repo root (artifacts beside it), whatever directory a job runs in.
# Point at a server with tracking.uri=http://host:5000.
uri: null
experiment: ${env.name}    # one MLflow experiment per task by default
flush_every_s: 10          # metrics are buffered and sent in batches at most this often
progress_every_s: 30       # a job's step, rate and ETA (tags last_step, steps_per_s, eta_s) are updated this often
log_checkpoints: false     # true: each checkpoint is also an artifact (the latest kept; large)
system_metrics_every_s: 10 # CPU, memory (and GPU) sampled this often into system/* metrics; 0: off
multirun_key: null         # set by the preflight for each job of a multirun: its parent run's tag (do not set)
