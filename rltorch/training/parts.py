"""What a run is made of, built from config: the env, its evaluation copy, their description and
the algorithm (looked up in the registry)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl.envs import TransformedEnv

from rltorch.algorithms import algorithm_class
from rltorch.algorithms.base import Algorithm
from rltorch.envs.build import build_env, env_info
from rltorch.envs.spec import EnvInfo


@dataclass
class Parts:
    env: TransformedEnv
    eval_env: TransformedEnv
    info: EnvInfo
    algorithm: Algorithm
    env_seed: int = 0

    def close(self) -> None:
        """Close both envs (their worker processes and renderers: a MuJoCo renderer left to the
        interpreter's exit can outlive its EGL display); closing twice is a no-op."""
        for env in (self.env, self.eval_env):
            env.close(raise_if_closed=False)


def build_parts(cfg, *, env_seed: int) -> Parts:
    device = cfg.train.device
    cls = algorithm_class(cfg.algo.name)
    kind = {"discrete": cls.discrete_actions, "algorithm": cfg.algo.name, "device": device}
    env = build_env(cfg.env, seed=env_seed, **kind)
    info = env_info(cfg.env, env)
    eval_env = build_env(
        cfg.env,
        num_envs=cfg.eval.episodes,
        seed=cfg.eval.seed,
        kwargs_override=dict(cfg.eval.get("env_kwargs") or {}),
        max_steps=cfg.eval.get("max_steps"),
        **kind,
    )
    algorithm = cls(cfg, info)
    algorithm.attach_model(cfg.get("model"), cfg.algo.name)
    algorithm = algorithm.to(device)
    return Parts(env=env, eval_env=eval_env, info=info, algorithm=algorithm, env_seed=int(env_seed))
