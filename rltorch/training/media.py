"""Pictures of a run: the value / policy surfaces, an evaluation episode's trajectory, its video."""

from __future__ import annotations

import numpy as np
import torch
from omegaconf import open_dict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from rltorch.envs.build import build_env
from rltorch.envs.spec import VIDEO_SIZE


def surface_figure(parts, *, title: str | None = None, device: str = "cpu", points: int = 61):
    """The value (V, or max_u Q) and the policy's action over a 2-D physical state space (deck 000
    slide 55: the critic and actor surfaces).

    None when the env has no 2-D state box or the algorithm no continuous action to show.
    """
    from rltorch.plots import state_grid, value_policy_figure

    space = parts.info.state
    if space is None or space.to_observation is None or space.low.numel() != 2:
        return None
    axis0, axis1, states = state_grid(space.low, space.high, points)
    with torch.no_grad():
        observations = space.to_observation(states).to(device)
        surfaces = parts.algorithm.value_and_action(observations)
    if surfaces is None:
        return None
    value, action = surfaces
    return value_policy_figure(
        axis0,
        axis1,
        value.cpu(),
        action[..., 0].cpu(),
        names=space.names,
        title=title,
        labels=parts.algorithm.surface_labels,
    )


def trajectory_signals(info, result, states: torch.Tensor, length: int) -> dict[str, np.ndarray]:
    """The first evaluation episode's state, the env's own physical state where it holds more (the
    cascade's cart), and the action, by name (deck 000 slide 56)."""
    signals = {name: states[:, i].numpy() for i, name in enumerate(info.state.names)}
    if result.states is not None and result.states.shape[-1] != states.shape[-1]:
        physical = result.states[0, :length].cpu().reshape(length, -1)
        names = info.physical_state_names
        names = names if names and len(names) == physical.shape[-1] else None
        signals.update(
            {names[i] if names else f"state[{i}]": physical[:, i].numpy() for i in range(physical.shape[-1])}
        )
    action = result.actions[0, :length].cpu()
    if info.action_values is not None and not action.dtype.is_floating_point:
        action = info.action_values[action.reshape(length).long()]
    action = action.reshape(length, -1).float()
    signals.update(
        {"u" if action.shape[-1] == 1 else f"u[{j}]": action[:, j].numpy() for j in range(action.shape[-1])}
    )
    return signals


def trajectory_image(info, result, states: torch.Tensor, length: int, title: str) -> np.ndarray:
    """``eval/trajectory``: :func:`trajectory_signals` against time, as an HWC image."""
    from rltorch.plots import figure_to_array, trajectory_figure

    signals = trajectory_signals(info, result, states, length)
    return figure_to_array(trajectory_figure(signals, dt=info.dt, title=title))


def rendered_episode(cfg, parts) -> np.ndarray:
    """Frames [T, 3, H, W] of one deterministic episode on a 1-copy env that renders itself
    (MuJoCo: ``MUJOCO_GL=egl`` offscreen); raises where rendering fails."""
    cfg_env = cfg.env.copy()
    with open_dict(cfg_env):
        cfg_env.kwargs["render_size"] = VIDEO_SIZE
    frames = []
    env = build_env(
        cfg_env,
        num_envs=1,
        seed=int(cfg.eval.seed),
        discrete=parts.info.discrete,
        algorithm=cfg.algo.name,
        device=cfg.train.device,
    )
    try:
        start = env.reset()
        frames.append(env.base_env.render_frames()[0])
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            env.rollout(
                parts.info.max_steps,
                parts.algorithm.eval_policy,
                auto_reset=False,
                tensordict=start,
                callback=lambda env_, _: frames.append(env_.base_env.render_frames()[0]),
                trust_policy=isinstance(parts.algorithm.eval_policy, TensorDictModuleBase),
            )
    finally:
        env.close()
    return np.stack(frames).transpose(0, 3, 1, 2).copy()
