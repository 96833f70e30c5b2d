"""``rltorch.deferred_compiler``: an eager run loads neither ``torch._dynamo`` nor SymPy, and what
compiles afterwards behaves as it would without the deferral. The process-level checks run in
processes of their own forked from the warm script server (:mod:`script_server`, which has
imported the app and, each check asserts first, left the compiler deferred: the state under test
is what ``import rltorch`` leaves); the opt-out, decided at import, runs in a fresh interpreter."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
import script_server
import torch

from rltorch.deferred_compiler import broadcast_ints

SHAPES = [
    [(2, 3), (3,)],
    [(4, 1, 5), (3, 1), (1,)],
    [(), (7,)],
    [5, (2, 1)],
    [None, (2, 2)],
    [(0, 3), (1, 3)],
    [(2, 3), (4, 3)],  # mismatch
    [(1,), (0,)],
    [torch.Size([2, 1, 4]), [3, 1]],
    [],
]


@pytest.mark.parametrize("shapes", SHAPES, ids=str)
def test_broadcast_ints_is_torchs_rule(shapes):
    try:
        expected = torch._refs._broadcast_shapes(*shapes)
    except RuntimeError:
        expected = "error"
    got = broadcast_ints(shapes)
    assert (got if got is not None else "error") == (
        list(expected) if expected not in (None, "error") else expected or []
    )


def test_broadcast_ints_leaves_what_it_does_not_know_to_torch():
    assert broadcast_ints([(2, -1)]) is None
    assert broadcast_ints([(2, 3.0)]) is None
    assert broadcast_ints([torch.tensor([2, 3])]) is None


def test_random_shapes_agree_with_torch():
    generator = torch.Generator().manual_seed(0)
    for _ in range(500):
        shapes = [
            tuple(
                int(s)
                for s in torch.randint(
                    0, 4, (int(torch.randint(0, 4, (1,), generator=generator)),), generator=generator
                )
            )
            for _ in range(int(torch.randint(1, 4, (1,), generator=generator)))
        ]
        try:
            expected = list(torch._refs._broadcast_shapes(*shapes) or [])
        except RuntimeError:
            expected = None
        assert broadcast_ints(shapes) == expected, shapes


def _python(code: str, **env) -> str:
    """``code`` in a fresh interpreter."""
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "RLTORCH_EAGER_DYNAMO": "0", **env},
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def _forked(code: str, tmp_path) -> str:
    """``code`` as a script in a process forked from the warm script server."""
    script = tmp_path / f"check_{len(list(tmp_path.glob('check_*.py')))}.py"
    script.write_text(textwrap.dedent(code))
    result = script_server.run(script, cwd=tmp_path, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.mark.slow
@pytest.mark.subprocess
def test_an_eager_run_loads_no_compiler_and_compiling_afterwards_works(tmp_path):
    out = _forked(
        f"""
        import sys
        import rltorch
        from rltorch import deferred_compiler as dc
        assert not dc.loaded(), "the server loaded torch._dynamo"
        from rltorch.training import compose_config, train
        cfg = compose_config(["experiment=gym_pendulum_mlp", "train.total_steps=1300", "logger=quiet",
                              "eval.episodes=2", "train.num_threads=1"])
        summary = train(cfg, {str(tmp_path / "run")!r})
        assert summary["env_steps"] >= 1300 and summary["updates"] > 0, summary
        assert not dc.loaded(), "an eager run executed torch._dynamo"
        assert "sympy" not in sys.modules, "an eager run imported SymPy"
        assert summary["startup_s"] > 0
        import torch
        assert torch.broadcast_shapes is dc.broadcast_shapes
        allowed = list(dc._allowed)
        disabled = list(dc._disabled)
        assert allowed and disabled, (len(allowed), len(disabled))

        from tensordict import TensorDict
        net = torch.nn.Linear(3, 2)
        opt = torch.optim.Adam(net.parameters(), lr=0.1)
        def step(td):
            loss = (net(td["x"]) - td["y"]).pow(2).mean()
            return loss * 2 + td["x"].sum()
        td = TensorDict({{"x": torch.ones(4, 3), "y": torch.zeros(4, 2)}}, batch_size=[4])
        eager = step(td)
        compiled = torch.compile(step, backend="eager")(td)
        assert torch.allclose(eager, compiled), (eager, compiled)
        assert dc.loaded()
        import torch._dynamo.config as config
        assert config is torch._dynamo.config is sys.modules["torch._dynamo.config"]
        assert torch.broadcast_shapes is not dc.broadcast_shapes, "torch's own is back"
        from torch._dynamo import trace_rules
        assert all(id(fn) in trace_rules._allowed_callable_ids for fn in allowed)
        assert all(wrapper.real is not None for wrapper in disabled)
        opt.zero_grad(); step(td).backward(); opt.step()
        print("ok")
        """,
        tmp_path,
    )
    assert out.strip().endswith("ok")


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_submodule_import_or_four_threads_load_one_dynamo_and_the_opt_out_loads_it_at_once(tmp_path):
    out = _forked(
        """
        import sys
        import rltorch, tensordict, torchrl.envs
        from rltorch import deferred_compiler as dc
        assert not dc.loaded()
        import torch._dynamo.config as config
        import torch
        assert dc.loaded() and config is torch._dynamo.config is sys.modules["torch._dynamo.config"]
        assert config.__spec__.name == "torch._dynamo.config"
        print("ok")
        """,
        tmp_path,
    )
    assert out.strip() == "ok"
    out = _forked(
        """
        import sys, threading
        import rltorch, tensordict, torch
        from rltorch import deferred_compiler as dc
        assert not dc.loaded()
        seen, errors, go = [], [], threading.Barrier(4)
        def config():
            go.wait()
            try:
                seen.append(torch._dynamo.config)
            except Exception as error:
                errors.append(repr(error))
        threads = [threading.Thread(target=config) for _ in range(4)]
        [thread.start() for thread in threads]
        [thread.join() for thread in threads]
        assert not errors and len(seen) == 4, errors
        assert all(c is sys.modules["torch._dynamo.config"] for c in seen) and dc.loaded()
        print("ok")
        """,
        tmp_path,
    )
    assert out.strip() == "ok"
    out = _python(
        """
        import rltorch, tensordict
        from rltorch import deferred_compiler as dc
        import torch
        assert dc.loaded() and torch.broadcast_shapes is not dc.broadcast_shapes
        print("ok")
        """,
        RLTORCH_EAGER_DYNAMO="1",
    )
    assert out.strip() == "ok"


@pytest.mark.slow
@pytest.mark.subprocess
def test_mujoco_and_ray_run_only_when_used_and_then_as_one_module(tmp_path):
    out = _forked(
        f"""
        import importlib.util, sys
        import rltorch
        from rltorch import deferred_compiler as dc
        assert dc.deferred("mujoco") and dc.deferred("ray"), "the server ran mujoco or ray"
        from rltorch.training import compose_config, train
        cfg = compose_config(["experiment=pendulum_actor_critic_replay", "train.total_steps=64",
                              "logger=quiet", "eval.episodes=2", "algo.learning_starts=32"])
        train(cfg, {str(tmp_path / "run")!r})
        assert dc.deferred("mujoco") and dc.deferred("ray"), "a Pendulum-v1 run ran mujoco or ray"
        assert "glfw" not in sys.modules
        mujoco = sys.modules["mujoco"]
        assert mujoco.__file__.endswith("__init__.py") and mujoco.__spec__.name == "mujoco"
        assert importlib.util.find_spec("mujoco.renderer") is not None and dc.deferred("mujoco"), "a lookup ran it"
        from rltorch.envs import make_env
        env = make_env("fetch_reach", batch_size=2)
        assert not dc.deferred("mujoco") and sys.modules["mujoco"] is mujoco
        assert env.reset()["observation"].shape == (2, 10)
        assert mujoco.MjModel is sys.modules["mujoco._structs"].MjModel
        import mujoco.renderer as renderer
        assert renderer is sys.modules["mujoco.renderer"] is mujoco.renderer
        ray = sys.modules["ray"]
        import ray.util as util
        assert not dc.deferred("ray") and sys.modules["ray"] is ray and util is ray.util
        assert isinstance(ray.__version__, str) and callable(ray.init)
        print("ok")
        """,
        tmp_path,
    )
    assert out.strip().endswith("ok")
    out = _python(
        """
        import sys
        import rltorch, torchrl.envs
        from rltorch import deferred_compiler as dc
        assert not dc.deferred("mujoco") and type(sys.modules["mujoco"]).__name__ == "module"
        print("ok")
        """,
        RLTORCH_EAGER_IMPORTS="1",
    )
    assert out.strip() == "ok"
