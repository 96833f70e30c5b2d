# SLURM through submitit (optional extra: pip install -e ".[slurm]"):
#   python scripts/train.py -m hydra/launcher=slurm hydra.launcher.partition=<p> seed=0,1,2,3
defaults:
  - submitit_slurm

timeout_min: 60
cpus_per_task: 2
tasks_per_node: 1
mem_gb: 8
nodes: 1
gpus_per_node: null
partition: null
name: rltorch-${experiment}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
array_parallelism: 64
setup: []
