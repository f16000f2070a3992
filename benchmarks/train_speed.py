"""Training speed: iterations per second, the share of an iteration outside the model, memory, 100k projection.

"Outside the model" = everything but the model's encode/decode calls, the losses, backward and
the optimizer step: the environment, oracles (teacher, advisor, asking teacher), budgets and
feature lookup. On CUDA every timed model call ends with a device synchronisation, so kernels
are charged to the model and not to the next host-side wait. Target: under 20% at batch 100.

Prints iterations/s (and process CPU time per iteration, the figure to read on a busy machine),
that share, peak host RSS, peak GPU memory (CUDA) and the projected time of 100,000 training
iterations (validation not included).

It also times the same number of iterations on the reference path (pass 1 recording its autograd
graph, as before that work was cut; ``VNLAModel.pass1_no_graph = False``), alternating blocks of
the two on the same trainer, and prints both iteration times and their ratio (``--no-reference``
skips it).

Full size on a GPU, after ``python benchmarks/scale_root.py --out /tmp/scale/root`` (or all of it
with ``bash benchmarks/gpu_full_size.sh``):

    python benchmarks/train_speed.py --data /tmp/scale/root --device cuda --config verbal_hard [--precision bf16] [--compile]
    python benchmarks/train_speed.py [--data DIR] [--config cpu_default] [--iters 20] [--batch 100] [--threads 1]
"""

from __future__ import annotations

import argparse
import resource
import time
from dataclasses import replace
from pathlib import Path

import torch

from vnla_tools.agent.accel import PRECISIONS, AccelOptions
from vnla_tools.agent.config import load_config
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.trainer import Trainer
from vnla_tools.dataroot import resolve_data_root
from vnla_tools.threads import apply_thread_policy, limit_torch

FULL_RUN = 100_000


class Clock:
    """Accumulates wall time of wrapped calls (synchronising the device at the end of each on CUDA)."""

    def __init__(self, device: torch.device) -> None:
        self.seconds = 0.0
        self.sync = device.type == "cuda"

    def wrap(self, fn):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                if self.sync:
                    torch.cuda.synchronize()
                self.seconds += time.perf_counter() - start

        return timed


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--config", default="cpu_default")
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--precision", choices=PRECISIONS, default="fp32")
    parser.add_argument("--compile", action="store_true", help="torch.compile the decoder step")
    parser.add_argument("--features-dtype", choices=["float32", "float16"], default="float32")
    parser.add_argument("--features-cache", type=Path, default=None)
    parser.add_argument("--no-reference", action="store_true", help="do not time the reference path")
    args = parser.parse_args()
    apply_thread_policy(args.threads)
    limit_torch(args.threads)
    device = torch.device("cuda", torch.cuda.current_device()) if args.device == "cuda" else torch.device("cpu")
    config = load_config(args.config, {"batch_size": args.batch})
    root = replace(resolve_data_root(args.data), features_cache=args.features_cache, features_dtype=args.features_dtype)
    data = AgentData(root, config)
    data.load_scans(["train"])
    start = time.perf_counter()
    trainer = Trainer(
        config, data, data.build_vocab(), device, accel=AccelOptions(precision=args.precision, compile=args.compile)
    )
    setup = time.perf_counter() - start
    clock = Clock(device)
    model = trainer.model
    model.encode = clock.wrap(model.encode)
    model.decode = clock.wrap(model.decode)
    trainer.optimizer.step = clock.wrap(trainer.optimizer.step)
    backward = torch.Tensor.backward
    torch.Tensor.backward = clock.wrap(backward)
    import vnla_tools.agent.rollout as rollout_module

    rollout_module._masked_ce = clock.wrap(rollout_module._masked_ce)
    warm = time.perf_counter()
    trainer.step()  # warm-up (and compilation with --compile)
    _sync(device)
    warm = time.perf_counter() - warm
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    reference = total = inside = 0.0  # seconds: reference path; current path; current path inside the model
    cpu = {False: 0.0, True: 0.0}  # CPU seconds of each path (less sensitive to other jobs than wall time)
    paths = (True,) if args.no_reference else (False, True)
    for block in range(0, args.iters, 5):  # alternate blocks of 5 so machine load hits both alike
        n = min(5, args.iters - block)
        for no_graph in paths:
            model.pass1_no_graph = no_graph
            before, start, cpu_start = clock.seconds, time.perf_counter(), time.process_time()
            for _ in range(n):
                trainer.step()
            _sync(device)
            elapsed = time.perf_counter() - start
            cpu[no_graph] += time.process_time() - cpu_start
            if no_graph:
                total += elapsed
                inside += clock.seconds - before
            else:
                reference += elapsed
    torch.Tensor.backward = backward
    outside = (total - inside) / total
    per_iter = total / args.iters
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    store = type(getattr(trainer.features, "store", trainer.features)).__name__
    print(
        f"config {config.name} (hidden {config.model.hidden_size}, features {config.model.img_feature_size}), batch "
        f"{args.batch}, {args.iters} iterations, device {name}, precision {args.precision}, compile {args.compile}, "
        f"threads {args.threads}"
    )
    print(
        f"features: {type(trainer.features).__name__} over {store} ({args.features_dtype}); set-up {setup:.1f} s, "
        f"first iteration {warm:.1f} s"
    )
    print(
        f"iterations/s: {args.iters / total:.3f}  ({per_iter * 1000:.1f} ms per iteration; process CPU time "
        f"{cpu[True] / args.iters * 1000:.1f} ms per iteration)"
    )
    print(f"model forward/backward/optimizer: {inside / args.iters * 1000:.1f} ms per iteration")
    print(
        f"fraction outside the model (env, oracles, features): {outside:.3f}  (target < 0.20: {'met' if outside < 0.2 else 'NOT met'})"
    )
    print(
        f"projected {FULL_RUN:,} iterations: {per_iter * FULL_RUN / 3600:.2f} h (target < 8 h on one H100; "
        f"validation not included)"
    )
    if not args.no_reference:
        print(
            f"reference path (pass 1 records its graph): {reference / args.iters * 1000:.1f} ms per iteration; "
            f"now {total / args.iters * 1000:.1f} ms: {reference / total:.2f}x faster (wall); CPU "
            f"{cpu[False] / args.iters * 1000:.1f} -> {cpu[True] / args.iters * 1000:.1f} ms: {cpu[False] / cpu[True]:.2f}x"
        )
    status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    parts = ", ".join(f"{k} {int(status[k].split()[0]) / 2**20:.2f} GiB" for k in ("RssAnon", "RssFile") if k in status)
    print(
        f"peak host RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB (now: {parts}; "
        f"file-backed pages are the shared memory-mapped store)"
    )
    if device.type == "cuda":
        print(
            f"peak GPU memory allocated: {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB "
            f"(reserved {torch.cuda.max_memory_reserved() / 2**30:.2f} GiB)"
        )


if __name__ == "__main__":
    main()
