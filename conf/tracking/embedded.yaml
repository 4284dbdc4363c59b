# MLflow tracking. uri null: the embedded store, one sqlite file at mlruns/mlflow.db under
# the repo root (artifacts beside it), whatever directory a job runs in.
# Point at a server with tracking.uri=http://host:5000.
uri: null
experiment: ${env.name}    # one MLflow experiment per task by default
flush_every_s: 10          # metrics are buffered and sent in batches at most this often
