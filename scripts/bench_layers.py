#!/usr/bin/env python
"""Benchmark the rotation layers: forward and forward+backward time to a rotation matrix.

Layers: quat (normalise + unitquat_to_rotmat), 6D (Gram-Schmidt), svd9 (special Procrustes),
A (eigh), A (fast) and, if importable, roma's ``symmatrixvec_to_unitquat``. Every layer maps a
random ``(B, n_params)`` float32 input to ``(B, 3, 3)``; the backward is that of ``(R * G).sum()``
for a fixed random ``G``. Each repeat times every layer once, in turn (side by side in one process,
so that load from other processes affects all alike); the table gives the median over repeats.

Also reports the fast solver's fallback count and its max error against float64 ``eigh``.

    python scripts/bench_layers.py --batch-sizes 100 1000 10000 100000 --repeats 20 --out bench.md
"""
from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import time

import torch

from rotlearn.representations import build_representation
from rotlearn.so3 import sixd_to_rotmat, special_procrustes, unitquat_to_rotmat
from rotlearn.so3 import fast_eig
from rotlearn.so3.qcqp import theta_to_symmat, theta_to_unitquat


def make_layers():
    quat = build_representation("quat")
    layers = {
        "quat": (4, quat.to_rotmat),
        "6D": (6, sixd_to_rotmat),
        "svd9": (9, lambda x: special_procrustes(x.unflatten(-1, (3, 3)))),
        "A (eigh)": (10, lambda x: unitquat_to_rotmat(theta_to_unitquat(x, solver="eigh"))),
        "A (fast)": (10, lambda x: unitquat_to_rotmat(theta_to_unitquat(x, solver="fast"))),
    }
    try:
        import roma

        layers["A (roma)"] = (10, lambda x: unitquat_to_rotmat(roma.symmatrixvec_to_unitquat(x)))
    except ImportError:
        pass
    return layers


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def time_call(fn, sync) -> float:
    sync()
    t0 = time.perf_counter()
    fn()
    sync()
    return (time.perf_counter() - t0) * 1e3


def max_error(B: int, dtype: torch.dtype, device: str, gen: torch.Generator) -> tuple[float, float, int]:
    """Fast path vs float64 eigh on random inputs: max quaternion error (up to sign), max relative
    gradient error where the eigenvector is well conditioned, and the fallback count."""
    theta = torch.randn(B, 10, generator=gen, dtype=torch.float64).to(dtype)
    A = theta_to_symmat(theta).to(device).requires_grad_()
    gq = torch.randn(B, 4, generator=gen, dtype=torch.float64)
    q, _ = fast_eig.symmat_min_eig_fast(A, min_batch=0)
    nfb = fast_eig.last_fallback_count()
    (g,) = torch.autograd.grad((q * gq.to(dtype).to(device)).sum(), A)
    A64 = A.detach().double().cpu()
    evals, evecs = torch.linalg.eigh(A64)
    q0 = evecs[..., 0]
    q = q.detach().double().cpu()
    err = torch.minimum((q - q0).norm(dim=-1), (q + q0).norm(dim=-1)).max().item()
    # reference gradient -sym((A - l1)^+ g q^T), q0 sign-matched to q
    q0 = q0 * torch.where((q0 * q).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    others = evecs[..., 1:]
    coeff = (others.mT @ gq[..., None]).squeeze(-1) / (evals[..., 1:] - evals[..., :1])
    u = (others @ coeff[..., None]).squeeze(-1)
    G0 = -u[..., :, None] * q0[..., None, :]
    G0 = 0.5 * (G0 + G0.mT)
    gap = (evals[:, 1] - evals[:, 0]) / evals.abs().amax(-1)
    ok = gap > 1e-2
    rel = ((g.double().cpu() - G0).norm(dim=(-2, -1)) / G0.norm(dim=(-2, -1)))[ok]
    return err, rel.max().item(), nfb


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=str, default=None, help="write the markdown report here")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    device = args.device
    if device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: CUDA is not available")
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    gen = torch.Generator().manual_seed(args.seed)
    layers = make_layers()

    results = {}  # (B, name) -> (fwd ms, fwd+bwd ms)
    fallbacks = {}
    for B in args.batch_sizes:
        inputs = {}
        for name, (n, _) in layers.items():
            x = torch.randn(B, n, generator=gen).to(device)
            G = torch.randn(B, 3, 3, generator=gen).to(device)
            inputs[name] = (x, G)
        times = {name: ([], []) for name in layers}
        fast_eig.reset_fallback_stats()
        for rep in range(args.warmup + args.repeats):
            for name, (_, fn) in layers.items():
                x, G = inputs[name]

                def fwd():
                    with torch.no_grad():
                        fn(x)

                def fwd_bwd():
                    xg = x.detach().requires_grad_()
                    (fn(xg) * G).sum().backward()

                tf = time_call(fwd, sync)
                tb = time_call(fwd_bwd, sync)
                if rep >= args.warmup:
                    times[name][0].append(tf)
                    times[name][1].append(tb)
        st = fast_eig.fallback_stats()
        fallbacks[B] = (st["fallbacks"], st["samples"], st["small_batch_calls"], st["calls"])
        for name in layers:
            results[B, name] = (statistics.median(times[name][0]), statistics.median(times[name][1]))

    acc_B = max(args.batch_sizes)
    acc = {dt: max_error(acc_B, dt, device, gen) for dt in (torch.float32, torch.float64)}

    lines = []
    lines.append(f"# Rotation layer benchmark ({datetime.date.today().isoformat()})")
    lines.append("")
    lines.append(f"- machine: {cpu_name()}, {torch.get_num_threads()} torch threads, device {device}"
                 + (f" ({torch.cuda.get_device_name()})" if device == "cuda" else ""))
    lines.append(f"- torch {torch.__version__}, float32, median of {args.repeats} repeats (after {args.warmup} warm-up), ms")
    lines.append("- fwd: forward under no_grad; f+b: forward + backward of (R * G).sum(); ratios are to 6D")
    lines.append(f"- A (fast): batches below {fast_eig.SMALL_BATCH} take the eigh route on CPU (see rotlearn.so3.fast_eig)")
    lines.append("")
    lines.append("| B | layer | fwd ms | f+b ms | fwd / 6D | f+b / 6D |")
    lines.append("|---:|:---|---:|---:|---:|---:|")
    for B in args.batch_sizes:
        ref_f, ref_b = results[B, "6D"]
        for name in layers:
            tf, tb = results[B, name]
            lines.append(f"| {B} | {name} | {tf:.3f} | {tb:.3f} | {tf / ref_f:.2f} | {tb / ref_b:.2f} |")
    lines.append("")
    lines.append("Fallbacks of A (fast) during the timing runs (random Gaussian theta):")
    lines.append("")
    for B, (nfb, ns, nsmall, ncalls) in fallbacks.items():
        note = f", {nsmall}/{ncalls} calls took the small-batch eigh route" if nsmall else ""
        lines.append(f"- B = {B}: {nfb} of {ns} samples ({100.0 * nfb / max(ns, 1):.3f} %){note}")
    lines.append("")
    lines.append(f"Fast path vs float64 eigh, B = {acc_B} random inputs (forced fast route):")
    lines.append("")
    for dt, (err, gerr, nfb) in acc.items():
        lines.append(f"- {str(dt).replace('torch.', '')}: max quaternion error {err:.2e}, max relative gradient "
                     f"error {gerr:.2e} (relative gap > 1e-2), fallbacks {nfb}")
    report = "\n".join(lines) + "\n"
    print(report)
    if args.out:
        with open(args.out, "w") as f:
            f.write(report)


if __name__ == "__main__":
    main()
