"""Experience replay from config: uniform (deck 000 slide 44) or hindsight (HER) replay buffers."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import HERReplayBuffer, LazyTensorStorage, RandomSampler, ReplayBuffer

from rltorch.choices import HER_STRATEGIES, SAMPLERS
from rltorch.envs import FETCH_TASKS
from rltorch.envs.spec import ACHIEVED_GOAL, DESIRED_GOAL, EnvInfo
from rltorch.errors import ConfigError, check_choice


class HindsightReplayBuffer(HERReplayBuffer):
    """TorchRL's ``HERReplayBuffer`` with an episode-cache key that survives a full storage, and a
    relabelling that reads only the achieved goals it needs.

    TorchRL 0.14 keys its cache of episode ends on (length, last write cursor, full) and compares
    keys with ``!=``; once the length stops changing (the buffer is full) the comparison reaches
    the cursor, an index tensor, and raises "Boolean value of Tensor ... is ambiguous" at the first
    sample after the second write past capacity (a FetchPush run at 1M env steps). The cursor is
    compared as a tuple of indices here.

    Its ``_sample`` gathers every stored key of the rows the relabelled goals come from, then reads
    one of them; here only ``achieved_goal_key`` is gathered (same random draws, same minibatch:
    ``test_her_relabelling_reads_only_the_achieved_goals_and_samples_what_torchrl_samples``).
    """

    def _storage_cache_key(self, storage) -> tuple:
        length, cursor, full = super()._storage_cache_key(storage)
        if isinstance(cursor, torch.Tensor):
            cursor = tuple(cursor.reshape(-1).tolist())
        return length, cursor, full

    def _achieved_goals(self, index: torch.Tensor) -> torch.Tensor:
        stored = getattr(self._storage, "_storage", None)
        if isinstance(stored, TensorDictBase):
            return stored.get(self.achieved_goal_key)[index]
        return self._storage.get(index).get(self.achieved_goal_key)

    def _sample(self, batch_size: int):
        """HER's ``future`` / ``final`` / ``episode`` / ``random`` relabelling of TorchRL 0.14 (the
        first ``her_ratio`` share of the minibatch gets achieved goals of its own episode)."""
        self._validate_storage_keys()
        data, info = ReplayBuffer._sample(self, batch_size)
        episode_ends = self._get_episode_ends(self._storage)
        index = info["index"]
        index = torch.as_tensor(index[0] if isinstance(index, tuple) else index)
        relabelled = int(index.shape[0] * self.her_ratio)
        if len(episode_ends) == 0 or relabelled == 0:
            return data, info
        rows = index[:relabelled]
        starts, ends = self._get_episode_range(rows, episode_ends)
        goals = self._achieved_goals(self._sample_goal_indices(rows, starts, ends, len(self._storage)))
        head = data[:relabelled]
        with data.unlock_():
            head.set_(self.goal_key, goals)
            next_goal_key = self._next_key(self.goal_key)
            if head.get(next_goal_key, None) is not None:
                head.set_(next_goal_key, goals)
            head.set_(self.reward_key, self.reward_fn(head))
        return data, info


def build_replay_buffer(
    cfg_algo, device: str = "cpu", info: EnvInfo | None = None, steps_per_env: int | None = None
) -> ReplayBuffer:
    """Uniform experience replay (deck 000 slide 44): ``buffer_size`` transitions, ``batch_size`` per sample.

    With ``algo.her.enabled``: TorchRL's ``HERReplayBuffer`` (Andrychowicz et al. 2017). A share
    ``her.ratio`` of each minibatch gets the goal g' = achieved_goal of a later step of the same
    episode (``future``: x'_{t'} with t' in t..T-1, i.e. achieved goals of steps t+1..T, as in
    the HER baselines), its reward recomputed as r(achieved', g') by the env's own reward
    function. Episodes are found from ``("next", "done")`` in the 1-D storage, so every collector
    batch must hold whole episodes per env copy (``steps_per_env`` a multiple of the episode
    length) and the capacity must be a multiple of it (no episode split at the wrap).
    """
    sampler = cfg_algo.get("sampler", "uniform")
    check_choice(sampler, "algo.sampler", SAMPLERS)
    if sampler == "prioritized":
        raise ConfigError(
            "algo.sampler='prioritized' is unavailable: TorchRL's PrioritizedSampler needs its compiled "
            "extension, which does not load on this torch build; use algo.sampler=uniform"
        )
    if int(cfg_algo.buffer_size) < int(cfg_algo.batch_size) or int(cfg_algo.batch_size) < 1:
        raise ConfigError(
            f"algo.buffer_size ({cfg_algo.buffer_size}) must be >= algo.batch_size ({cfg_algo.batch_size}) >= 1"
        )
    storage = LazyTensorStorage(int(cfg_algo.buffer_size), device=device)
    her = cfg_algo.get("her")
    if her is None or not her.enabled:
        return ReplayBuffer(storage=storage, sampler=RandomSampler(), batch_size=int(cfg_algo.batch_size))
    if info is None or not info.goal_dim or info.goal_reward is None:
        name = "this env" if info is None else f"env {info.name!r}"
        raise ConfigError(
            f"algo.her.enabled=true needs a goal-conditioned env (desired_goal, achieved_goal and a reward "
            f"function of them); {name} has none: use a Fetch env ({sorted(FETCH_TASKS)}) or algo.her.enabled=false"
        )
    check_choice(her.strategy, "algo.her.strategy", HER_STRATEGIES)
    episode = int(info.max_steps)
    if steps_per_env is not None and steps_per_env % episode:
        raise ConfigError(
            f"algo.her.enabled=true needs whole episodes in every collector batch: algo.frames_per_batch / "
            f"env.num_envs = {steps_per_env} must be a multiple of the episode length {episode}"
        )
    if int(cfg_algo.buffer_size) % episode:
        raise ConfigError(
            f"algo.buffer_size ({cfg_algo.buffer_size}) must be a multiple of the episode length {episode} "
            "with algo.her.enabled=true (an episode must not wrap around the buffer's end)"
        )
    reward, scale = info.goal_reward, float(cfg_algo.reward_scale)

    def relabelled_reward(data: TensorDictBase) -> torch.Tensor:
        return reward(data.get(("next", ACHIEVED_GOAL)), data.get(DESIRED_GOAL)) * scale

    return HindsightReplayBuffer(
        relabelled_reward,
        her_ratio=float(her.ratio),
        strategy=her.strategy,
        goal_key=DESIRED_GOAL,
        achieved_goal_key=("next", ACHIEVED_GOAL),
        storage=storage,
        batch_size=int(cfg_algo.batch_size),
    )
