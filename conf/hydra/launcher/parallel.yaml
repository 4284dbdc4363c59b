# Jobs as separate processes on this machine (submitit's local executor), launch.max_parallel at a
# time (default: cores // torch_threads; torch_threads defaults to 1 here), each with its own log
# under <sweep dir>/.submitit/.
defaults:
  - submitit_local
timeout_min: 10080         # a week: local jobs are not time-limited in practice
