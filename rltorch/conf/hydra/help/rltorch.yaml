app_name: rltorch train

header: |
  ${hydra.help.app_name}: approximate Q-learning, averaging networks and the Gaussian-exploration
  actor-critic (online: algo=actor_critic | cacla | cacla_var; with replay: algo=actor_critic_replay)
  on the rltorch envs, Fetch (gymnasium-robotics) with hindsight replay included, and fuzzy
  Q-iteration planning with the env's model (algo=fuzzy_q_iteration). `approximator` is the value function (Q, or the critic), `actor` the policy.
  A run writes <run_dir>/{config.yaml, tensorboard/, checkpoints/, summary.json}; the last line
  printed names the run directory.

footer: |
  Examples:
    rltorch-train                                   # main job: MLP on the torch pendulum
    rltorch-train env=gym_pendulum approximator=rbf algo.lr=0.05
    rltorch-train experiment=pendulum_rbf           # a preset from rltorch/conf/experiment/
    rltorch-train algo=cacla actor=rbf approximator=rbf    # online CACLA, RBF actor and critic
    rltorch-train algo=actor_critic_replay algo.loss=ddpg  # the replay form (DDPG / TD3)
    rltorch-train experiment=fetch_reach            # DDPG + HER on FetchReach-v4
    rltorch-train experiment=fetch_push collector.backend=async   # collection beside learning
    rltorch-train experiment=dc_motor_fuzzy_q_iteration    # plan the DC-motor swing-up (41 x 41 fuzzy cores)
    rltorch-train resume=runs/2026-01-01/12-00-00-000000   # continue a killed run in place
    rltorch-train resume=<run_dir> train.total_steps=60000  # ... and train it longer
    rltorch-train -m seed=0,1,2                     # parallel seeds (joblib launcher)
    rltorch-train -m hydra/launcher=slurm seed=0,1,2   # SLURM via submitit
    rltorch-train --cfg job                         # print the composed config
  Keys are documented in rltorch/algorithms/schemas.py (algo) and rltorch/training/config.py.
  From a checkout, python scripts/train.py is the same command.
  Powered by Hydra (https://hydra.cc); use --hydra-help for Hydra's own options.

template: |
  ${hydra.help.header}
  == Configuration groups ==
  Compose your configuration from those groups (group=option)

  $APP_CONFIG_GROUPS

  == Config ==
  Override anything in the config (foo.bar=value)

  $CONFIG

  ${hydra.help.footer}
