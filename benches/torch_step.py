"""PyTorch reference for waymark's training-step speed benchmark.

One step, on CPU in f32, batch 1024, input dim 58:

    opt.zero_grad(set_to_none=True)
    loss = MSE(model(x), y)        # x, y drawn once from a seeded generator
    loss.backward()
    opt.step()                     # torch.optim.Adam, lr 3e-4, default betas/eps, no weight decay
    loss.item()

timed with time.perf_counter around each step; the median over --steps steps (after --warmup
untimed ones) is reported. The two models and the step must match
learn/benches/learning_speed.rs, which measures the same thing for waymark:

    value:  Linear(58,512) GELU(tanh) LayerNorm(eps 1e-6), twice more Linear(512,512) GELU(tanh)
            LayerNorm, then Linear(512,1)
    policy: Linear(58,256) ReLU Linear(256,256) ReLU Linear(256,16)

Prints one JSON line: {"framework": "torch", "version", "threads", "value_ms", "policy_ms"}.
Used by scripts/bench-vs-torch.sh.
"""

import argparse
import json
import statistics
import time

import torch
from torch import nn

BATCH, IN_DIM = 1024, 58


def value_net():
    layers, width = [], IN_DIM
    for _ in range(3):
        layers += [nn.Linear(width, 512), nn.GELU(approximate="tanh"), nn.LayerNorm(512, eps=1e-6)]
        width = 512
    return nn.Sequential(*layers, nn.Linear(512, 1))


def policy_net():
    return nn.Sequential(
        nn.Linear(IN_DIM, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 16)
    )


def median_step_ms(model, out_dim, warmup, steps, seed=0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(BATCH, IN_DIM, generator=gen)
    y = torch.randn(BATCH, out_dim, generator=gen)
    opt = torch.optim.Adam(model.parameters(), lr=3e-4)
    loss_fn = nn.MSELoss()
    times = []
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(model(x), y)
        loss.backward()
        opt.step()
        loss.item()
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--only", choices=["value", "policy"])
    args = p.parse_args()

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    torch.manual_seed(0)
    models = {"value": (value_net, 1), "policy": (policy_net, 16)}

    out = {"framework": "torch", "version": torch.__version__, "threads": args.threads}
    for name, (make, out_dim) in models.items():
        if args.only in (None, name):
            out[f"{name}_ms"] = round(median_step_ms(make(), out_dim, args.warmup, args.steps), 4)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
