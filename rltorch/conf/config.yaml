# rltorch training app. `python scripts/train.py` is the main job: approximate Q-learning with
# experience replay and an MLP on the batched torch pendulum (swing-up), about a minute on 2 CPU cores.
# Keys are declared and documented in rltorch/algorithms/schemas.py (algo) and rltorch/training/config.py.
defaults:
  - base_config
  - env: pendulum
  - actor: null
  - model: null
  - algo: approx_q
  - approximator: mlp
  - logger: tensorboard
  - _self_
  - experiment: null
  - override hydra/launcher: joblib
  - override hydra/help: rltorch

hydra:
  run:
    dir: ${rltorch_run_dir:${resume},runs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  output_subdir: ${rltorch_hydra_subdir:${resume}}
  job:
    name: train  # the job log is <run_dir>/train.log, whichever command started the run
    chdir: false
  callbacks:
    fresh_sweep_directory:  # a second multirun into the same hydra.sweep.dir is refused
      _target_: rltorch.training.sweep.FreshSweepDirectory
