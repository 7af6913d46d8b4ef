"""Shared helpers: peak RSS and a torch fp32 matmul peak measured in the same process."""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def matmul_gflops(n: int = 1024, device: str = "cpu") -> float:
    """fp32 (n x n) @ (n x n) GFLOP/s, the best of several timings (see best_seconds)."""
    import torch

    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)

    def product():
        a @ b
        if device == "cuda":
            torch.cuda.synchronize()

    return 2 * n**3 / best_seconds(product, calls=20, repeats=10) / 1e9


def best_seconds(fn, calls: int, repeats: int = 5) -> float:
    """Seconds per call of ``fn``: the best of ``repeats`` timings of ``calls`` calls.
    The machine is shared, so the best repeat is the figure least disturbed by neighbours."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - started) / calls)
    return best


def report(name: str, **figures) -> None:
    parts = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in figures.items()]
    print(f"[{name}] " + " ".join(parts) + f" peak_rss_mb={peak_rss_mb():.0f}")
