# Shard jobs on this machine, one fresh process each:
#   python -m lpjax.sweep -m mc.shard=0/2,1/2 hydra/launcher=lpjax_local
# loky starts new interpreters (never fork a process that has started JAX: it can deadlock).
defaults:
  - joblib
n_jobs: 2
backend: loky
