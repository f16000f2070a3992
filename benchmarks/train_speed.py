"""Training speed: iterations per second at batch 100 and the share of an iteration spent outside the model.

"Outside the model" = everything but the model's encode/decode calls, the losses, backward and
the optimizer step: the environment, oracles (teacher, advisor, asking teacher), budgets and
feature lookup. Target: under 20% at batch 100 on CPU. Prints the ratio measured in this run.

It also times the same number of iterations on the reference path (pass 1 recording its autograd
graph, as before that work was cut; ``VNLAModel.pass1_no_graph = False``), alternating blocks of
the two on the same trainer, and prints both iteration times and their ratio.

    python benchmarks/train_speed.py [--data DIR] [--config cpu_default] [--iters 20] [--batch 100]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from vnla_tools.agent.config import load_config
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.trainer import Trainer
from vnla_tools.io.dataroot import resolve_data_root
from vnla_tools.threads import apply_thread_policy, limit_torch


class Clock:
    """Accumulates wall time of wrapped calls."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def wrap(self, fn):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start

        return timed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--config", default="cpu_default")
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    apply_thread_policy(args.threads)
    limit_torch(args.threads)
    config = load_config(args.config, {"batch_size": args.batch})
    data = AgentData(resolve_data_root(args.data), config)
    data.load_scans(["train"])
    trainer = Trainer(config, data, data.build_vocab(), torch.device(args.device))
    clock = Clock()
    model = trainer.model
    model.encode = clock.wrap(model.encode)
    model.decode = clock.wrap(model.decode)
    trainer.optimizer.step = clock.wrap(trainer.optimizer.step)
    backward = torch.Tensor.backward
    torch.Tensor.backward = clock.wrap(backward)
    import vnla_tools.agent.rollout as rollout_module

    rollout_module._masked_ce = clock.wrap(rollout_module._masked_ce)
    trainer.step()  # warm-up
    reference = total = inside = 0.0  # seconds: reference path; current path; current path inside the model
    cpu = {False: 0.0, True: 0.0}  # CPU seconds of each path (less sensitive to other jobs than wall time)
    for block in range(0, args.iters, 5):  # alternate blocks of 5 so machine load hits both alike
        n = min(5, args.iters - block)
        for no_graph in (False, True):
            model.pass1_no_graph = no_graph
            before, start, cpu_start = clock.seconds, time.perf_counter(), time.process_time()
            for _ in range(n):
                trainer.step()
            elapsed = time.perf_counter() - start
            cpu[no_graph] += time.process_time() - cpu_start
            if no_graph:
                total += elapsed
                inside += clock.seconds - before
            else:
                reference += elapsed
    clock.seconds = inside
    torch.Tensor.backward = backward
    outside = (total - clock.seconds) / total
    print(f"config {config['name']}, batch {args.batch}, {args.iters} iterations, device {args.device}, threads {args.threads}")
    print(f"iterations/s: {args.iters / total:.3f}  ({total / args.iters * 1000:.1f} ms per iteration)")
    print(f"model forward/backward/optimizer: {clock.seconds / args.iters * 1000:.1f} ms per iteration")
    print(f"fraction outside the model (env, oracles, features): {outside:.3f}  (target < 0.20: {'met' if outside < 0.2 else 'NOT met'})")
    print(f"reference path (pass 1 records its graph): {reference / args.iters * 1000:.1f} ms per iteration; "
          f"now {total / args.iters * 1000:.1f} ms: {reference / total:.2f}x faster (wall); CPU "
          f"{cpu[False] / args.iters * 1000:.1f} -> {cpu[True] / args.iters * 1000:.1f} ms: {cpu[False] / cpu[True]:.2f}x")


if __name__ == "__main__":
    main()
