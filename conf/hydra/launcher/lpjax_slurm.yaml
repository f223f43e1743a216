# Shard jobs on a Slurm cluster (one job per shard), e.g.
#   python -m lpjax.sweep -m mc.shard=0/4,1/4,2/4,3/4 hydra/launcher=lpjax_slurm hydra.launcher.partition=...
# then: python -m lpjax.merge <sweep dir>/[0-3] --out merged   (README: "Shards and clusters")
# Set partition/account for your cluster on the command line or in a copy of this file.
defaults:
  - submitit_slurm
timeout_min: 120
nodes: 1
tasks_per_node: 1
cpus_per_task: 8
mem_gb: 16
partition: null
account: null
# each job runs `python -m lpjax.sweep`'s job function in a fresh Python on the node
setup: []
