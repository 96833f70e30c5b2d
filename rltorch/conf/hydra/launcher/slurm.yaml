# SLURM through submitit (optional extra: pip install -e ".[slurm]"):
#   python scripts/train.py -m hydra/launcher=slurm hydra.launcher.partition=<p> seed=0,1,2,3
# Time limit and requeue (docs/reliability.md#preemption-and-time-limits): SLURM signals the job
# signal_delay_s before timeout_min runs out (USR2, submitit's; SUBMITIT_PREEMPT_SIGNAL=USR1 picks
# another); the run finishes its batch, writes its checkpoint and hands the signal to submitit,
# which requeues the job (at most max_num_timeout times after a time-out; preemptions do not count),
# and the requeued job continues the same run directory. signal_delay_s must cover one batch, the
# hooks due at its end and one checkpoint write.
defaults:
  - submitit_slurm

timeout_min: 60
signal_delay_s: 120
max_num_timeout: 20
cpus_per_task: 2
tasks_per_node: 1
mem_gb: 8
nodes: 1
gpus_per_node: null
partition: null
name: rltorch-${experiment}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
array_parallelism: 64
additional_parameters:
  requeue: true  # sbatch --requeue: SLURM may requeue it too (node failure, preemption)
setup: []
