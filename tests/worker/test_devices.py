"""``serve --device``: the group size and CPU threads chosen for the device served from."""

from __future__ import annotations

import pytest

from tests.worker.helpers import run_cli
from worker.devices import CPU_GROUP, GPU_GROUP, GPU_THREADS, DeviceError, plan_serving


def test_a_gpu_worker_claims_large_groups_with_few_cpu_threads():
    plan = plan_serving("cuda", cuda_available=True, cpus=32)
    assert (plan.device, plan.group, plan.threads) == ("cuda", GPU_GROUP, GPU_THREADS)
    # fewer CPUs than the GPU cap, shared out by --concurrency
    assert plan_serving("cuda", cuda_available=True, cpus=6, concurrency=3).threads == 2
    assert plan_serving("cuda", cuda_available=True, cpus=2).threads == 2


def test_a_cpu_worker_uses_its_cpus_shared_out_and_small_groups():
    plan = plan_serving("cpu", cuda_available=True, cpus=16, concurrency=4)  # a GPU there, but not served from
    assert (plan.device, plan.group, plan.threads) == ("cpu", CPU_GROUP, 4)
    assert plan_serving("cpu", cuda_available=False, cpus=3, concurrency=8).threads == 1


@pytest.mark.parametrize("device", [None, "auto"])
def test_no_device_named_follows_a_visible_gpu(device):
    assert plan_serving(device, cuda_available=True, cpus=8).device == "cuda"
    assert plan_serving(device, cuda_available=False, cpus=8) == plan_serving("cpu", cuda_available=False, cpus=8)


def test_options_given_win_over_the_device_defaults():
    plan = plan_serving("cuda", cuda_available=True, cpus=64, group=8, threads=12)
    assert (plan.group, plan.threads) == (8, 12)


def test_cuda_without_a_gpu_and_unknown_devices_are_refused():
    with pytest.raises(DeviceError, match="--device cuda: no CUDA device"):
        plan_serving("cuda", cuda_available=False, cpus=2)
    with pytest.raises(DeviceError, match="--device must be cpu or cuda, got 'tpu'"):
        plan_serving("tpu", cuda_available=False, cpus=2)


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_serve_says_in_one_line_when_no_gpu_is_there():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU: --device cuda is served from it")
    res = run_cli("serve", "--device", "cuda", "--api", "http://127.0.0.1:9", "--token", "t", "--once")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--device cuda: no CUDA device" in res.stderr
