"""Averaging Q-learning with fixed 15 x 15 fuzzy features on the torch Pendulum-v1 twin, to separate causes.

theta_{i,u} <- theta_{i,u} + lr m_{i,u} / max(m_{i,u}, kappa) (ybar_{i,u} - theta_{i,u}), ybar the
w-weighted batch mean of y = 0.1 r + gamma max_u' Q_target(x', u') and m the batch weight (kappa = 0:
reduction=per_parameter). --state visited (replayed eps-greedy data) | uniform (fresh states of the
box); --backup taken (the replayed action; uniform states: a random one) | all (every action at the
same state through the model); --weights post: w(x, u) = phi(f(x, u)) with one theta per core (oracle
action-dependent weights). Appends a JSON line to /tmp/avg/results.jsonl (results/averaging/diagnosis.md).
    python scripts/diagnose_fuzzy_averaging.py --state visited --backup all
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rltorch.approximators import FuzzyGrid  # noqa: E402
from rltorch.envs.pendulum import TorchPendulumEnv  # noqa: E402

torch.set_num_threads(1)

p = argparse.ArgumentParser()
p.add_argument("--state", default="visited")
p.add_argument("--backup", default="taken")
p.add_argument("--points", type=int, default=15)
p.add_argument("--lr", type=float, default=0.3)
p.add_argument("--steps", type=int, default=20000)
p.add_argument("--gamma", type=float, default=0.98)
p.add_argument("--tau", type=float, default=0.05)
p.add_argument("--eps_end", type=float, default=0.05)
p.add_argument("--eps_steps", type=int, default=3000)
p.add_argument("--seed", type=int, default=0)
p.add_argument("--batch", type=int, default=256)
p.add_argument("--kappa", type=float, default=0.0)
p.add_argument("--weights", default="state")
p.add_argument("--name", default="")
a = p.parse_args()
torch.manual_seed(a.seed)
env = TorchPendulumEnv(batch_size=[16])
low, high = TorchPendulumEnv.state_bounds
phi = FuzzyGrid(low, high, a.points)
M = 5
acts = torch.linspace(-2, 2, M)
theta = torch.zeros(phi.num_features, M)
theta_t = theta.clone()
scale = 0.1


def model(x, u):
    s, r = env.dynamics(x, u.unsqueeze(-1))
    return s, r.squeeze(-1)


def q(x, th):
    if a.weights == "post":
        xn, _ = model(x.unsqueeze(-2).expand(*x.shape[:-1], M, 2), acts.expand(*x.shape[:-1], M))
        return (phi(xn) * th[:, 0]).sum(-1)
    return phi(x) @ th


def reset(n):
    return torch.stack([(torch.rand(n) * 2 - 1) * math.pi, torch.rand(n) * 2 - 1], -1)


g = torch.Generator().manual_seed(12345)
eval_x0 = torch.stack(
    [(torch.rand(10, generator=g) * 2 - 1) * math.pi, torch.rand(10, generator=g) * 2 - 1], -1
)


def evaluate():
    x, total = eval_x0.clone(), torch.zeros(10)
    for _ in range(200):
        u = acts[q(x, theta).argmax(-1)]
        x, r = model(x, u)
        total += r
    return float(total.mean())


buf_x, buf_a, buf_r, buf_x2 = [], [], [], []
x = reset(16)
hist = []
start = time.time()
for step in range(16, a.steps + 1, 16):
    eps = max(a.eps_end, 1 - (1 - a.eps_end) * step / a.eps_steps) if step > 1000 else 1.0
    greedy = q(x, theta).argmax(-1)
    ai = torch.where(torch.rand(16) < eps, torch.randint(M, (16,)), greedy)
    x2, r = model(x, acts[ai])
    buf_x.append(x)
    buf_a.append(ai)
    buf_r.append(r)
    buf_x2.append(x2)
    x = x2 if (step // 16) % 200 else reset(16)
    if step > 1000:
        X = torch.cat(buf_x)
        A = torch.cat(buf_a)
        R = torch.cat(buf_r)
        X2 = torch.cat(buf_x2)
        for _ in range(16):
            if a.state == "uniform":
                xs = torch.stack(
                    [(torch.rand(a.batch) * 2 - 1) * math.pi, (torch.rand(a.batch) * 2 - 1) * 8], -1
                )
                idx = None
            else:
                idx = torch.randint(len(X), (a.batch,))
                xs = X[idx]
            w = phi(xs)
            if a.weights == "post":
                au, rs, xs2 = A[idx], R[idx], X2[idx]
                w = phi(model(xs, acts[au])[0])
                y = scale * rs + a.gamma * q(xs2, theta_t).max(-1).values
                num = (w * y.unsqueeze(-1)).sum(0).unsqueeze(-1).expand(-1, M)
                mass = w.sum(0).unsqueeze(-1).expand(-1, M)
            elif a.backup == "all":
                xs2, rs = model(xs.unsqueeze(1).expand(-1, M, 2), acts.expand(a.batch, M))
                y = scale * rs + a.gamma * q(xs2, theta_t).max(-1).values  # [B, M]
                num = w.t() @ y
                mass = w.sum(0, keepdim=True).t().expand(-1, M)
            else:
                if idx is None:
                    au = torch.randint(M, (a.batch,))
                    xs2, rs = model(xs, acts[au])
                else:
                    au, rs, xs2 = A[idx], R[idx], X2[idx]
                y = scale * rs + a.gamma * q(xs2, theta_t).max(-1).values
                oh = torch.nn.functional.one_hot(au, M).float()
                num = w.t() @ (oh * y.unsqueeze(-1))
                mass = w.t() @ oh
            target = num / mass.clamp_min(1e-12)
            frac = a.lr * mass / torch.maximum(mass, torch.full_like(mass, max(a.kappa, 1e-12)))
            theta = torch.where(mass > 1e-9, theta + frac * (target - theta), theta)
            theta_t = (1 - a.tau) * theta_t + a.tau * theta
    if step % 1008 == 0 or step >= a.steps - 15:
        hist.append((step, round(evaluate(), 1)))
best = max(h[1] for h in hist)
rec = dict(
    name=a.name or f"H_{a.state}_{a.backup}",
    args=vars(a),
    best=best,
    final=hist[-1][1],
    reach=next((s for s, v in hist if v >= -200), None),
    wall=round(time.time() - start, 1),
    hist=hist,
)
print(json.dumps(rec))
os.makedirs("/tmp/avg", exist_ok=True)
with open("/tmp/avg/results.jsonl", "a") as f:
    f.write(json.dumps(rec) + "\n")
