"""K compatible runs trained as one model: a sweep's cost is then closer to one run's.

Each member is an ordinary :class:`~beaconlib.nbp.training.Trainer` (its own seed,
generator, placement layer and optimisers, schedule, history, checkpoints) and keeps its
numbers: the group only changes where the localizer's arithmetic happens. Between a member's
``prepare_step`` (its schedule, its placement, its own simulated batch from its own
generator) and ``finish_step``, the K localizers run as one: their parameters and batch-norm
statistics are stacked along a leading group dimension and the localizer's layers run on
them in batched form (``torch.baddbmm`` for the matmuls, one native batch norm over the
members' features side by side, so every elementwise op runs once for the group), and the
SGD update runs on the stacked tensors. The members' parameters, BN buffers and momentum
buffers are views into that stacked storage, so checkpoints, snapshots, the BN recalibration
and the evaluation use each member's own module unchanged.

The invariant the tests check: a member's history, metrics, placement and error map are
those of the same spec trained alone, to float round-off (on the CPU builds tested, bit for
bit). What makes that hold: the batched matmul and the side-by-side batch norm compute each
member's numbers with the same kernels as one member alone (``torch.func.vmap`` does not:
its batch-norm backward rounds differently, and the Adam-trained placement amplifies that
into different layouts), each loss is a member's own mean, the group's loss is their sum (each
member's gradient is its own), and the update is the elementwise arithmetic of
``torch.optim.SGD`` (momentum, no dampening or weight decay). A member stopped by its
callback (a cancel, a lost lease, a drain) leaves the group; the others go on."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence

import torch
from torch import nn
from torch.nn import functional as F

from beaconlib import interrupt
from beaconlib.nbp.localizer import SQRT2, Localizer, Shift
from beaconlib.nbp.training import Callback, Trainer


class NotExact(ValueError):
    """The batched localizer would not give these members their numbers alone, bit for bit."""


def _signature(trainer: Trainer) -> tuple:
    """What must agree for trainers to share one stacked localizer."""
    shapes = tuple((name, tuple(p.shape)) for name, p in trainer.localizer.state_dict().items())
    t = trainer.config.training
    return (shapes, trainer.localizer.layer_style, trainer.localizer.input_transform, t.batch_size,
            t.iterations, str(trainer.device))


def _same(values: list[float]) -> bool:
    return all(v == values[0] for v in values)


class GroupTrainer:
    """Train ``members`` (at least one) as one batched model; see the module docstring."""

    def __init__(self, members: Sequence[Trainer]):
        members = list(members)
        if not members:
            raise ValueError("a group needs at least one member")
        first = _signature(members[0])
        for m in members[1:]:
            if _signature(m) != first:
                raise ValueError("group members must share the localizer architecture, batch size, "
                                 "iteration count and device")
        if len({m.iteration for m in members}) != 1:
            raise ValueError("group members must start at the same iteration")
        if any(m.config.training.compile for m in members):
            raise ValueError("group members train eagerly: a compiled member (training.compile) would not get "
                             "its numbers alone")
        self.members = members
        self.active = list(range(len(members)))
        self._structure = copy.deepcopy(members[0].localizer).to("meta")  # the layers, no data
        self._stack()
        self._check_exact()

    # -- the batched localizer ------------------------------------------------------------
    def _forward(self, powers: torch.Tensor) -> torch.Tensor:
        """``Localizer.forward`` (training mode) of every member at once: (K, N, C) -> (K, N, 2)."""
        net = self._structure
        x = Localizer.transform(net, powers)
        for b, block in enumerate(net.blocks):
            for i, layer in enumerate(block.layers):
                x = self._layer(f"blocks.{b}.layers.{i}", layer, x)
            x = torch.relu(x.reshape(*x.shape[:2], -1, block.group).max(-1).values)
        head = net.head if isinstance(net.head, nn.Sequential) else [net.head]
        prefix = "head." if isinstance(net.head, nn.Sequential) else "head"
        for i, layer in enumerate(head):
            x = self._layer(f"{prefix}{i}" if prefix == "head." else prefix, layer, x)
        return x

    def _layer(self, name: str, layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
        if isinstance(layer, nn.Linear):
            weight = self.params[f"{name}.weight"].transpose(1, 2)
            bias = self.params.get(f"{name}.bias")
            return torch.bmm(x, weight) if bias is None else torch.baddbmm(bias.unsqueeze(1), x, weight)
        if isinstance(layer, nn.BatchNorm1d) and not layer.affine:
            return self._batch_norm(name, layer, x)
        if isinstance(layer, Shift):
            return x + (SQRT2 * self.params[f"{name}.bias"]).unsqueeze(1)
        if isinstance(layer, nn.ReLU):
            return torch.relu(x)
        raise TypeError(f"GroupTrainer cannot batch a {type(layer).__name__} layer ({name})")

    def _batch_norm(self, name: str, layer: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
        """Training-mode BN of each member over its own batch: the members' features side by
        side, (N, K * W), in one native call (running statistics updated in place)."""
        k, n, w = x.shape
        tracked = self.buffers[f"{name}.num_batches_tracked"]
        tracked.add_(1)
        momentum = layer.momentum if layer.momentum is not None else 1.0 / float(tracked[0])
        flat = F.batch_norm(x.transpose(0, 1).reshape(n, k * w), self.buffers[f"{name}.running_mean"].view(-1),
                            self.buffers[f"{name}.running_var"].view(-1), None, None, True, momentum, layer.eps)
        return flat.view(n, k, w).transpose(0, 1)

    def _check_exact(self) -> None:
        """One forward and backward of the batched localizer against each member's own module,
        on copies and a throwaway batch: ``NotExact`` unless every output, gradient and BN
        statistic is bit-equal. Kernels are chosen by shape (some small or degenerate matmuls,
        e.g. one input channel, take paths whose batched form rounds differently), and the
        shapes are fixed for the run, so one batch decides for all of it."""
        saved = self.params, self.buffers
        self.params = {n: p.detach().clone().requires_grad_() for n, p in saved[0].items()}
        self.buffers = {n: b.clone() for n, b in saved[1].items()}
        group = [self.members[i] for i in self.active]
        first = group[0]
        gen = torch.Generator(device=first.device).manual_seed(0)
        shape = (len(group), first.config.training.batch_size, first.localizer.blocks[0].layers[0].in_features)
        powers = torch.rand(shape, generator=gen, device=first.device).requires_grad_()
        try:
            out = self._forward(powers)
            grad = torch.rand(out.shape, generator=gen, device=first.device)
            out.backward(grad)
            for k, member in enumerate(group):
                alone = copy.deepcopy(member.localizer).train()
                x = powers[k].detach().clone().requires_grad_()
                y = alone(x)
                y.backward(grad[k])
                same = torch.equal(y, out[k]) and torch.equal(x.grad, powers.grad[k])
                same = same and all(torch.equal(p.grad, self.params[n].grad[k]) for n, p in alone.named_parameters())
                same = same and all(torch.equal(b, self.buffers[n][k]) for n, b in alone.named_buffers())
                if not same:
                    raise NotExact("the batched localizer does not compute these members' numbers bit for bit "
                                   "(small or degenerate shapes): train them alone")
        finally:
            self.params, self.buffers = saved

    # -- the stacked state --------------------------------------------------------------
    def _stack(self) -> None:
        """Stack the active members' localizer state and point their tensors at it."""
        group = [self.members[i] for i in self.active]
        named = [dict(m.localizer.named_parameters()) for m in group]
        self.params = {n: torch.stack([p[n].detach() for p in named]).requires_grad_() for n in named[0]}
        buffers = [dict(m.localizer.named_buffers()) for m in group]
        self.buffers = {n: torch.stack([b[n] for b in buffers]) for n in buffers[0]}
        momenta = [[m.optimizer.state.get(p, {}).get("momentum_buffer") for p in m.localizer.parameters()]
                   for m in group]
        started = {buf is not None for bufs in momenta for buf in bufs}
        if len(started) > 1:
            raise ValueError("group members must all have, or all lack, momentum buffers")
        self.momentum = None
        if started == {True}:
            self.momentum = {n: torch.stack([bufs[j] for bufs in momenta]) for j, n in enumerate(named[0])}
        for k, m in enumerate(group):
            self._point_member(k, m)

    def _point_member(self, k: int, member: Trainer) -> None:
        for name, param in member.localizer.named_parameters():
            param.data = self.params[name].detach()[k]
            if self.momentum is not None:
                member.optimizer.state[param]["momentum_buffer"] = self.momentum[name][k]
        for name in self.buffers:
            owner, _, leaf = name.rpartition(".")
            member.localizer.get_submodule(owner)._buffers[leaf] = self.buffers[name][k]

    # -- one step -------------------------------------------------------------------------
    def step(self) -> tuple[dict[int, dict[str, float]], dict[int, Exception]]:
        """One step of every active member: their step numbers by member index, and the
        members whose own part of the step (their placement, their simulated batch) raised,
        which take no part in it."""
        batches, failed = {}, {}
        for i in self.active:
            try:
                batches[i] = self.members[i].prepare_step()
            except Exception as exc:
                failed[i] = exc
        if failed:
            for i in failed:
                _own(self.members[i])
            self.active = [i for i in self.active if i not in failed]
            if not self.active:
                return {}, failed
            self._stack()
        group = [self.members[i] for i in self.active]
        steps = [batches[i] for i in self.active]
        predicted = self._forward(torch.stack([b.powers for b in steps]))
        mses = [((predicted[k] - b.points) ** 2).sum(-1).mean() for k, b in enumerate(steps)]
        for p in self.params.values():
            p.grad = None
        for m in group:
            m.zero_grad()
        sum(mse + b.reg for mse, b in zip(mses, steps, strict=True)).backward()
        self._clip(group)
        self._sgd(group)
        infos = {i: m.finish_step(b, mse) for i, m, b, mse in zip(self.active, group, steps, mses, strict=True)}
        return infos, failed

    def _clip(self, group: list[Trainer]) -> None:
        """``nn.utils.clip_grad_value_`` per member: an elementwise clamp."""
        clips = [m.config.training.clip for m in group]
        for p in self.params.values():
            if _same(clips):
                p.grad.clamp_(-clips[0], clips[0])
            else:
                for k, clip in enumerate(clips):
                    p.grad[k].clamp_(-clip, clip)
        for m, clip in zip(group, clips, strict=True):
            if m.layer is not None:
                nn.utils.clip_grad_value_(list(m.layer.parameters()), clip)

    @torch.no_grad()
    def _sgd(self, group: list[Trainer]) -> None:
        """``torch.optim.SGD``'s update (momentum, dampening 0, no weight decay) on the
        stacked tensors, each member at its own learning rate and momentum."""
        lrs = [m.optimizer.param_groups[0]["lr"] for m in group]
        moms = [m.optimizer.param_groups[0]["momentum"] for m in group]
        first = self.momentum is None
        if first:
            self.momentum = {n: p.grad.detach().clone() for n, p in self.params.items()}
        for name, p in self.params.items():
            buf, grad = self.momentum[name], p.grad
            if not first:
                if _same(moms):
                    buf.mul_(moms[0]).add_(grad)
                else:
                    for k, mom in enumerate(moms):
                        buf[k].mul_(mom).add_(grad[k])
            if _same(lrs):
                p.add_(buf, alpha=-lrs[0])
            else:
                for k, lr in enumerate(lrs):
                    p[k].add_(buf[k], alpha=-lr)
        if first:
            for k, m in enumerate(group):
                self._point_member(k, m)

    # -- the loop ---------------------------------------------------------------------------
    def run(self, callbacks: Sequence[Callback | None], on_leave: Leave | None = None) -> list[bool | Exception]:
        """Train every member to the end; per member, True when it finished, False when its
        callback (or a ``beaconlib.interrupt.stop_when`` predicate, for all) stopped it — its
        state then the one after its last whole step — or the exception its own code raised
        (its simulation, its callback), which ends that member alone. ``on_leave(i,
        outcome)`` hears of each member that leaves before the end, as it leaves. Each
        member's ``train_seconds`` grows by its share of the group's step time."""
        if len(callbacks) != len(self.members):
            raise ValueError("one callback per member")
        outcome: list[bool | Exception] = [False] * len(self.members)
        for m in self.members:
            m.begin_run()
        while self.active:
            if interrupt.stop_requested():
                break
            started = time.perf_counter()
            infos, failed = self.step()
            share = (time.perf_counter() - started) / max(len(infos), 1)
            leaving = dict(failed)
            for i, info in infos.items():
                member = self.members[i]
                member.train_seconds += share
                try:
                    stop = member.after_step(info, callbacks[i])
                except Exception as exc:  # this member's callback: its failure alone
                    leaving[i] = exc
                    continue
                if stop:
                    leaving[i] = False
                elif member.done():
                    leaving[i] = True
            if leaving:
                self._leave(leaving, outcome, on_leave)
        return outcome

    def _leave(self, leaving: dict[int, bool | Exception], outcome: list, on_leave: Leave | None) -> None:
        """Members leave: their tensors become their own (not views that would keep the whole
        stack alive), the others are restacked, and ``on_leave`` hears of the early ones."""
        for i, result in leaving.items():
            outcome[i] = result
            _own(self.members[i])
        self.active = [i for i in self.active if i not in leaving]
        if self.active:
            self._stack()
        if on_leave is not None:
            for i, result in leaving.items():
                if result is not True:
                    on_leave(i, result)


Leave = Callable[[int, "bool | Exception"], None]


def _own(member: Trainer) -> None:
    """Give a member copies of its parameters, BN buffers and momentum buffers."""
    with torch.no_grad():
        for param in member.localizer.parameters():
            state = member.optimizer.state.get(param, {})
            if state.get("momentum_buffer") is not None:
                state["momentum_buffer"] = state["momentum_buffer"].clone()
            param.data = param.data.clone()
        for module in member.localizer.modules():
            for name, buffer in list(module._buffers.items()):
                if buffer is not None:
                    module._buffers[name] = buffer.clone()
