"""Training speed of the reference model, in one process, on synthetic batches.

1. CPU: steps/s of the tiny preset (batch 4, reference cube 2 x 8 x 200 x 128, 0.5 m
   grid), with one step of the default preset as the in-process reference.
2. CUDA (when available): the default preset at batch 4 and 16, float32 and with AMP
   (bf16 autocast; fp16 autocast + GradScaler), steps/s and frames/s, each as a ratio
   to float32 at batch 4; peak GPU memory per setting.

Each setting: ``--warmup`` untimed steps, then ``--steps`` timed steps (synchronised on
CUDA).  Input tensors are made once and reused, so this measures the model, loss and
optimizer, not the loader (see ``bench_loader.py``).

Run: ``python benchmarks/bench_train.py [--steps 10] [--threads 2] [--no-cuda]``.
"""

from __future__ import annotations

import argparse
import time

import torch

from rdbev_data.model import build_model, count_parameters, masked_focal_loss, model_config


def _batch(batch: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(batch, 2, 16, 200, 128, generator=g) * 200
    target = (torch.rand(batch, 120, 152, generator=g) < 0.05).float()
    sup = torch.rand(batch, 120, 152, generator=g) < 0.6
    return x.to(device), target.to(device), sup.to(device)


def steps_per_s(
    preset: str, batch: int, device: torch.device, amp: str, warmup: int, steps: int
) -> tuple[float, float]:
    """(steps/s, peak GPU memory in GiB or 0) of AdamW steps with the masked focal loss."""
    torch.manual_seed(0)
    model = build_model(model_config(preset)).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(amp)
    scaler = torch.amp.GradScaler(device.type) if amp == "fp16" else None
    x, target, sup = _batch(batch, device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)

    def step() -> None:
        with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
            logits = model(x)
        loss = masked_focal_loss(logits.float(), target, sup)
        opt.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
        else:
            loss.backward()
            opt.step()

    for _ in range(warmup):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    rate = steps / (time.perf_counter() - t0)
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else 0.0
    return rate, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2, help="CPU threads (torch)")
    parser.add_argument("--no-cuda", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cpu = torch.device("cpu")
    for preset in ("tiny", "default"):
        n = count_parameters(build_model(model_config(preset)))
        print(f"{preset}: {n:,} trainable parameters")

    print(f"\nCPU ({args.threads} threads), batch 4, float32")
    tiny, _ = steps_per_s("tiny", 4, cpu, "none", args.warmup, args.steps)
    ref, _ = steps_per_s("default", 4, cpu, "none", 1, 1)
    print(f"  tiny     {tiny:7.2f} steps/s  {4 * tiny:7.1f} frames/s")
    print(f"  default  {ref:7.2f} steps/s  {4 * ref:7.1f} frames/s  (1 step)")
    print(f"  tiny / default: {tiny / ref:.1f}x")

    if args.no_cuda or not torch.cuda.is_available():
        print("\nCUDA: not available, skipped")
        return
    gpu = torch.device("cuda")
    print(f"\nCUDA ({torch.cuda.get_device_name(gpu)}), default preset")
    base = None
    for batch in (4, 16):
        for amp in ("none", "bf16", "fp16"):
            rate, peak = steps_per_s("default", batch, gpu, amp, args.warmup + 3, args.steps * 3)
            base = base or rate * 4
            print(
                f"  batch {batch:2d} amp {amp:4s} {rate:7.2f} steps/s {batch * rate:8.1f} frames/s"
                f"  x{batch * rate / base:4.2f} frames/s vs fp32 batch 4  peak {peak:5.2f} GiB"
            )


if __name__ == "__main__":
    main()
