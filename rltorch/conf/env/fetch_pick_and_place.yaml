# gymnasium-robotics FetchPickAndPlace-v4 (MuJoCo): goal-conditioned observation / achieved_goal / desired_goal,
# is_success, 50-step episodes (truncation only). kwargs: reward_type sparse | dense, vectorization
# sync (one process) | async (a worker process per copy).
defaults:
  - /schema/env/env@_here_
name: fetch_pick_and_place
num_envs: 2
num_actions: 3
kwargs:
  reward_type: sparse
  vectorization: sync
