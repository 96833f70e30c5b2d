"""Closed-loop responses of the cascade cart-pole (deck 000 slides 53-56) and step-response metrics."""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from rltorch.envs import make_env

STEP = 0.5  # m, the position reference step of the step response


def trace(rollout, tau: float) -> dict[str, np.ndarray]:
    """The plotted signals of a [T] rollout; t[k] is the time of the state after step k."""
    nxt = rollout["next"]
    steps = nxt["step_count"][..., 0].numpy()
    return {
        "t": steps * tau,
        "x": nxt["state"][..., 0].numpy(),
        "x_ref": nxt["x_ref"][..., 0].numpy(),
        "theta": nxt["state"][..., 2].numpy(),
        "theta_ref": nxt["theta_ref"][..., 0].numpy(),
        "force": rollout["action"][..., 0].clamp(-1e9, 1e9).numpy(),
        "reward": nxt["reward"][..., 0].numpy(),
        "terminated": bool(nxt["terminated"].any()),
    }


@torch.no_grad()
def step_response(cfg, policy, step: float = STEP) -> dict[str, np.ndarray]:
    """The env of ``cfg`` (``env=cartpole_cascade``) from rest at x = 0, pole upright, under a
    constant position reference of ``step`` m from t = 0, with ``policy``'s mean action."""
    kwargs = dict(cfg.env.kwargs or {})
    kwargs["reference_period"] = None
    if cfg.env.max_steps is not None:
        kwargs["max_steps"] = int(cfg.env.max_steps)
    env = make_env("cartpole_cascade", batch_size=1, seed=0, **kwargs)
    start = TensorDict(
        {"state": torch.zeros(1, 4), "x_ref": torch.full((1, 1), float(step))},
        batch_size=[1],
    )
    td = env.reset(start, set_state=True)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(
            env.max_steps,
            policy,
            tensordict=td,
            auto_reset=False,
            break_when_any_done=True,
            trust_policy=isinstance(policy, TensorDictModuleBase),
        )
    out = trace(rollout[0], env.tau)
    # prepend the start (t = 0) so the response starts at x = 0
    out["t"] = np.concatenate([[0.0], out["t"]])
    for key, first in (
        ("x", 0.0),
        ("x_ref", float(step)),
        ("theta", 0.0),
        ("theta_ref", float(td["theta_ref"][0, 0])),
    ):
        out[key] = np.concatenate([[first], out[key]])
    out["force"] = np.concatenate([out["force"], [np.nan]])
    return out


def step_metrics(t: np.ndarray, x: np.ndarray, theta: np.ndarray, final: float = STEP) -> dict:
    """Rise time (10 % -> 90 % of the step), overshoot (%), 2 % settling time, undershoot, max |theta|."""

    def first_time(mask):
        index = np.flatnonzero(mask)
        return float(t[index[0]]) if index.size else math.nan

    rise = first_time(x >= 0.9 * final) - first_time(x >= 0.1 * final)

    def settling(band):
        """The time after which x stays within band * |final| of final (nan: not by the end)."""
        outside = np.flatnonzero(np.abs(x - final) > band * abs(final))
        if outside.size == 0:
            return 0.0
        return math.nan if outside[-1] == len(t) - 1 else float(t[outside[-1] + 1])

    return {
        "rise_time_s": rise,
        "overshoot_pct": max(0.0, (float(x.max()) - final) / final * 100.0),
        "undershoot_m": max(0.0, -float(x.min())),
        "settling_time_2pct_s": settling(0.02),
        "settling_time_5pct_s": settling(0.05),
        "max_abs_theta_rad": float(np.abs(theta).max()),
        "final_x_m": float(x[-1]),
        "duration_s": float(t[-1]),
    }
