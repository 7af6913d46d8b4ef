"""What ``beacon-worker serve`` runs with on the device it serves from: the group size (how
many jobs of one sweep it claims and trains as one model) and the CPU threads per job.

On a CPU the threads are the matmuls' own: the CPUs available, shared out by
``--concurrency``, and a few jobs per group (two cores are busy with one run already). On a
GPU the arithmetic is the GPU's; the CPU threads only launch kernels and move a batch's
numbers, where more than a few contend rather than help, so a GPU worker takes at most
``GPU_THREADS`` per job, and groups of ``GPU_GROUP`` (one small run leaves a GPU mostly idle;
a group of 32 stacks their matmuls into one). Options given on the command line win."""

from __future__ import annotations

from dataclasses import dataclass

CPU_GROUP, GPU_GROUP = 4, 32
GPU_THREADS = 4


class DeviceError(ValueError):
    """A device this process cannot use; the message names the option."""


@dataclass(frozen=True)
class ServePlan:
    device: str  # "cpu" or "cuda": what the group size and threads were chosen for
    group: int
    threads: int


def plan_serving(device: str | None, *, cuda_available: bool, cpus: int, concurrency: int = 1,
                 group: int | None = None, threads: int | None = None) -> ServePlan:
    """The group size and threads per job for ``device`` (None or "auto": a GPU when one is
    visible, else the CPU). ``--device cuda`` without a visible GPU is refused."""
    if device not in (None, "auto", "cpu", "cuda"):
        raise DeviceError(f"--device must be cpu or cuda, got {device!r}")
    if device == "cuda" and not cuda_available:
        raise DeviceError("--device cuda: no CUDA device is visible to this process (check CUDA_VISIBLE_DEVICES "
                          "and the driver, or serve with --device cpu)")
    chosen = "cuda" if device == "cuda" or (device in (None, "auto") and cuda_available) else "cpu"
    share = max(1, cpus // max(1, concurrency))
    if chosen == "cuda":
        return ServePlan("cuda", group or GPU_GROUP, threads or min(GPU_THREADS, share))
    return ServePlan("cpu", group or CPU_GROUP, threads or share)
