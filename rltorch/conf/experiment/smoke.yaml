# @package _global_
# A few seconds: the plumbing end to end (tests, CI, a first try on a new machine), for any algo=.
experiment: smoke
train:
  total_steps: 2048
env:
  num_envs: 8
algo:
  frames_per_batch: 64
  learning_starts: 256
eval:
  every: 1024
  episodes: 4
checkpoint:
  every: 512
logger:
  histograms_every: 1024
  surfaces_every: 1024
