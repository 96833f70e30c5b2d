"""``eval.success``: an evaluation episode's success at its last step (``last``) or held in the
target set from step ``eval.success_from`` to its end (``held``, the DC-motor swing-up judge's
rule), and ``eval.max_steps``, the evaluation episodes' length."""

from __future__ import annotations

import pytest
import torch

from rltorch.errors import ConfigError
from rltorch.training import compose_config
from rltorch.training.app import check_config
from rltorch.training.evaluation import episode_success
from rltorch.training.parts import build_parts

# is_success per step (entry t: the state after t + 1 steps) of five 6-step episodes
EPISODES = torch.tensor(
    [
        [0, 0, 1, 1, 1, 1],  # inside from step 3 on
        [0, 1, 1, 0, 1, 1],  # inside at step 2, out at step 4, back in: left the set after entering
        [1, 1, 1, 1, 1, 0],  # inside until it leaves at the last step
        [0, 0, 0, 0, 1, 1],  # inside only from step 5
        [0, 1, 0, 0, 0, 0],  # ended after 2 steps (inside then); later entries belong to the next episode
    ],
    dtype=torch.bool,
)
LENGTHS = torch.tensor([6, 6, 6, 6, 2])


def test_last_reads_the_last_step_of_each_episode():
    assert episode_success(EPISODES, LENGTHS, "last").tolist() == [True, True, False, True, True]


def test_held_asks_every_step_from_success_from_to_the_end():
    assert episode_success(EPISODES, LENGTHS, "held", 3).tolist() == [True, False, False, False, True]
    assert episode_success(EPISODES, LENGTHS, "held", 5).tolist() == [True, True, False, True, True]
    # from the first step: only an episode inside all along (none here; the short one's step 1 is out)
    assert episode_success(EPISODES, LENGTHS, "held", 0).tolist() == [False] * 5
    assert episode_success(EPISODES, LENGTHS, "held", 1).tolist() == [False] * 5
    assert episode_success(EPISODES[:, :5], torch.tensor([5] * 5), "held", 1).tolist() == [
        False,
        False,
        True,
        False,
        False,
    ]


def test_bad_rules_are_config_errors_naming_the_key():
    with pytest.raises(ConfigError, match=r"eval.success='kept' is not one of \['last', 'held'\]"):
        episode_success(EPISODES, LENGTHS, "kept")
    with pytest.raises(ConfigError, match="eval.success_from must be an integer >= 0"):
        episode_success(EPISODES, LENGTHS, "held", -1)
    base = ["experiment=smoke", "logger=quiet"]
    with pytest.raises(ConfigError, match="eval.success"):
        check_config(compose_config([*base, "eval.success=kept"]))
    with pytest.raises(ConfigError, match="eval.success_from=600 applies to eval.success=held only"):
        check_config(compose_config([*base, "eval.success_from=600"]))
    with pytest.raises(
        ConfigError, match="eval.success_from=601 lies past the end of the eval.max_steps=600"
    ):
        check_config(
            compose_config([*base, "eval.success=held", "eval.success_from=601", "eval.max_steps=600"])
        )


def test_eval_max_steps_sets_the_evaluation_env_only():
    cfg = compose_config(["experiment=dc_motor_actor_critic", "logger=quiet", "eval.max_steps=1000"])
    parts = build_parts(cfg, env_seed=0)
    assert parts.eval_env.base_env.max_steps == 1000
    assert parts.env.base_env.max_steps == 600 and parts.info.max_steps == 600


def test_the_dc_motor_success_set_can_be_made_stricter():
    from rltorch.envs import DCMotorPendulumEnv

    states = torch.tensor([[0.07, 0.0], [0.03, 0.2], [0.03, 0.7], [-0.099, 0.99]])
    default = DCMotorPendulumEnv(4)._success(states)["is_success"].squeeze(-1)
    strict = DCMotorPendulumEnv(4, success_tolerance=[0.05, 0.5])._success(states)["is_success"].squeeze(-1)
    assert default.tolist() == [True, True, True, True]
    assert strict.tolist() == [False, True, False, False]
    with pytest.raises(ConfigError, match="success_tolerance must be two finite numbers > 0"):
        DCMotorPendulumEnv(success_tolerance=[0.0, 1.0])
