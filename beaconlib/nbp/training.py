"""One training loop for learned placement + learned localizer and for a fixed placement
with a learned localizer.

Callbacks: ``callback(kind, iteration, payload)`` with kind ``"metrics"`` (every
``log_every``), ``"snapshot"`` (placement, every ``snapshot_every``) or ``"checkpoint"``
(state dict, every ``checkpoint_every``); returning True cancels the run. The state dict
holds models, optimisers, the random generator and the history, so a resumed run is
bit-identical to an uninterrupted one with the same seed."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from beaconlib import interrupt
from beaconlib.nbp.beacon_layer import BeaconLayer, expected_beacon_fraction
from beaconlib.nbp.localizer import Localizer
from beaconlib.nbp.schedules import Schedule
from beaconlib.sim.geometry import count_crossings, crossing_eps, crossing_lattice
from beaconlib.sim.layouts import Placement
from beaconlib.sim.maps import FloorPlan
from beaconlib.sim.propagation import RFModel
from beaconlib.specs import ExperimentSpec, TrainingSpec

Callback = Callable[[str, int, dict], bool | None]


@dataclass(frozen=True)
class TrainConfig:
    """The training loop's settings: the spec's ``training`` section itself (every field of
    it, nowhere copied) and the schedule the spec derives (``from_spec``)."""

    training: TrainingSpec
    schedule: Schedule

    @classmethod
    def from_spec(cls, spec: ExperimentSpec) -> TrainConfig:
        return cls(training=spec.training, schedule=Schedule.from_spec(spec))

    def as_dict(self) -> dict:
        """Plain values (a checkpoint keeps the config that built the run)."""
        return {**self.training.model_dump(mode="json"), "schedule": asdict(self.schedule)}


@dataclass(frozen=True)
class StepBatch:
    """What one step trains on: the schedule's values, the regulariser and a simulated batch."""

    alpha: float
    hard: bool
    lam: float
    reg: torch.Tensor
    points: torch.Tensor
    powers: torch.Tensor


LOCATION_SEED_OFFSET = 2_000_003  # the fixed location set never reuses the training stream


def training_locations(plan: FloorPlan, config: TrainConfig, sites, lattice_sites, seed: int):
    """The receivers training draws its batches from, and their wall crossings to ``sites``:
    the lattice ``lattice_step`` apart (cached on the plan), or, with ``locations="uniform"``,
    ``location_count`` points drawn once, uniformly on the map, from the run's seed (the
    reference code's fixed set; its crossings are counted directly, once)."""
    if config.training.locations == "lattice":
        lattice = crossing_lattice(plan, config.training.lattice_step, sites=lattice_sites)
        return lattice.points, lattice.counts
    gen = torch.Generator().manual_seed(seed + LOCATION_SEED_OFFSET)
    points = torch.rand((config.training.location_count, 2), generator=gen, dtype=torch.float64)
    points *= torch.tensor([plan.width, plan.height], dtype=torch.float64)
    counts = count_crossings(points, sites, plan.walls, crossing_eps(plan))
    return points.float(), counts


def resolve_device(requested: str | None) -> torch.device:
    if requested in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if requested == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but no CUDA device is available")
    return torch.device(requested)


def _compiled(module: nn.Module):
    """``torch.compile`` with a fall-back to eager execution wherever compilation fails
    (e.g. no C++ compiler on the machine): a slower run, never a failed one."""
    import torch._dynamo

    torch._dynamo.config.suppress_errors = True
    return torch.compile(module, dynamic=False)


def _copied(value):
    """``value`` with every tensor in it cloned (dicts and lists rebuilt, the rest as is)."""
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, dict):
        return {k: _copied(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_copied(v) for v in value)
    return value


class Trainer:
    def __init__(
        self,
        plan: FloorPlan,
        rf: RFModel,
        localizer: Localizer,
        config: TrainConfig,
        *,
        beacon_layer: BeaconLayer | None = None,
        fixed: Placement | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
        floors: np.ndarray | None = None,
        vertical: np.ndarray | None = None,
    ):
        """``floors`` / ``vertical`` (L,): floors crossed and heights between the training
        receivers (all on one floor) and each site, for a building of several floors
        (``RFModel.amplitudes_from``); None: the one-floor model."""
        if (beacon_layer is None) == (fixed is None):
            raise ValueError("give exactly one of beacon_layer (learned) or fixed (placement)")
        self.plan, self.rf, self.config = plan, rf, config
        self.device = torch.device(device)
        self.localizer = localizer.to(self.device)
        self.layer = beacon_layer.to(self.device) if beacon_layer is not None else None
        self.fixed = fixed
        sites = plan.sites if fixed is None else fixed.positions
        points, counts = training_locations(plan, config, sites, None if fixed is None else sites, seed)
        self.lattice_points = points.to(self.device)
        self.sites = torch.as_tensor(np.array(sites), dtype=torch.float32, device=self.device)
        self.floors, self.vertical = (None if x is None else torch.as_tensor(np.asarray(x), dtype=torch.float32)
                                      for x in (floors, vertical))
        self.lattice_amplitudes = self._amplitude_table(counts)
        self.fixed_assignment = None if fixed is None else fixed.assignment().to(self.device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        t = config.training
        self.optimizer = torch.optim.SGD(localizer.parameters(), lr=t.lr, momentum=t.momentum)
        self.placement_optimizer = None
        if self.layer is not None:
            if t.placement_optimizer == "adam":
                self.placement_optimizer = torch.optim.Adam(self.layer.parameters(), lr=t.placement_lr)
            else:
                self.placement_optimizer = torch.optim.SGD(self.layer.parameters(), lr=t.placement_lr,
                                                           momentum=t.momentum)
        # the training forward may be compiled (fused BN / ReLU / max-out); evaluation and
        # checkpoints use the module itself, which shares the parameters
        self._train_forward = _compiled(self.localizer) if t.compile else self.localizer
        self.iteration = 0
        self.history: dict[str, list[float]] = {}
        self.train_seconds = 0.0

    def _amplitude_table(self, counts: torch.Tensor) -> torch.Tensor:
        """sqrt(P_l) for every (lattice point, site), computed once: a batch is then a row
        gather instead of distances, logs and exps (float32, 4x the int8 crossing cache:
        104 MB on each built-in map)."""
        return self.rf.amplitude_table(self.lattice_points, self.sites, counts, device=self.device,
                                       floors=self.floors, vertical=self.vertical)

    # -- one step -----------------------------------------------------------------------
    def _simulate(self, assignment: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A fresh batch: (positions, channel powers under ``assignment``)."""
        n = self.config.training.batch_size
        idx = torch.randint(len(self.lattice_points), (n,), generator=self.generator, device=self.device)
        # index_select: a row gather, faster than advanced indexing on the CPU
        amps = self.lattice_amplitudes.index_select(0, idx)
        points = self.lattice_points.index_select(0, idx)
        t = self.config.training
        return points, self.rf.powers(amps, assignment, self.generator, t.phases, t.phase_draws)

    def step(self) -> dict[str, float]:
        batch = self.prepare_step()
        mse = ((self._train_forward(batch.powers) - batch.points) ** 2).sum(-1).mean()
        self.zero_grad()
        (mse + batch.reg).backward()
        nn.utils.clip_grad_value_(self.trained_parameters(), self.config.training.clip)
        self.optimizer.step()
        return self.finish_step(batch, mse)

    # the phases of a step, shared with ``beaconlib.nbp.group.GroupTrainer`` (which runs the
    # localizer of K trainers as one batched model between ``prepare_step`` and ``finish_step``)
    def prepare_step(self) -> StepBatch:
        """The schedule's values at this iteration, the learning rate set from them, the
        placement's assignment and regulariser, and a fresh simulated batch."""
        t, sched = self.iteration, self.config.schedule
        alpha, hard, lam = sched.alpha(t), sched.hard(t), sched.lam(t)
        for group in self.optimizer.param_groups:
            group["lr"] = self.config.training.lr * sched.lr_factor(t)
        self.localizer.train()
        if self.layer is not None:
            assignment, probs = self.layer(alpha, hard, self.generator)
            reg = lam * expected_beacon_fraction(probs)
        else:
            assignment, reg = self.fixed_assignment, torch.zeros((), device=self.device)
        points, powers = self._simulate(assignment)
        return StepBatch(alpha, hard, lam, reg, points, powers)

    def zero_grad(self) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        if self.placement_optimizer is not None:
            self.placement_optimizer.zero_grad(set_to_none=True)

    def trained_parameters(self) -> list[nn.Parameter]:
        params = list(self.localizer.parameters())
        if self.layer is not None:
            params += list(self.layer.parameters())
        return params

    def finish_step(self, batch: StepBatch, mse: torch.Tensor) -> dict[str, float]:
        """After the localizer's update: the placement's (until the hard switch: after it the
        placement is frozen and the localizer fine-tunes to it), the iteration count and
        the step's numbers."""
        if self.placement_optimizer is not None and not batch.hard:
            self.placement_optimizer.step()
        self.iteration += 1
        loss = mse.detach() + batch.reg.detach()
        return {"loss": float(loss), "mse": float(mse.detach()), "alpha": batch.alpha,
                "lambda": batch.lam if self.layer is not None else 0.0}

    # -- the loop -----------------------------------------------------------------------
    def num_beacons(self) -> int:
        return len(self.fixed) if self.layer is None else len(self.layer.beacon_sites())

    def placement(self) -> Placement:
        if self.layer is None:
            return self.fixed
        hard = self.layer.hard_assignment().cpu()
        idx = torch.nonzero(hard[:, 0] == 0).flatten().numpy()
        channel = hard[idx, 1:].argmax(-1).numpy()
        return Placement(self.plan.sites[idx].copy(), channel, self.layer.channels)

    def _record(self, name: str, value: float) -> None:
        self.history.setdefault(name, []).append(float(value))

    def run(self, callback: Callback | None = None) -> bool:
        """Train to the end; returns False when a callback cancelled the run or a
        ``beaconlib.interrupt.stop_when`` predicate asked to stop (the state is then the
        one after the last whole step, to resume from)."""
        self.begin_run()
        while not self.done():
            if interrupt.stop_requested():
                return False
            started = time.perf_counter()
            info = self.step()
            self.train_seconds += time.perf_counter() - started
            if self.after_step(info, callback):
                return False
        return True

    def begin_run(self) -> None:
        self._window: list[float] = []  # the step MSEs since the last logged point

    def done(self) -> bool:
        return self.iteration >= self.config.training.iterations

    def after_step(self, info: dict[str, float], callback: Callback | None) -> bool:
        """Log, snapshot and checkpoint as the config says after a step; True when a
        callback asked to stop."""
        cfg = self.config.training
        self._window.append(info["mse"])
        t = self.iteration
        cancel = False
        if t % cfg.log_every == 0 or t == cfg.iterations:
            metrics = {
                "loss": info["loss"],
                "mse": float(np.mean(self._window)),
                "alpha": info["alpha"],
                "lambda": info["lambda"],
                "beacons": float(self.num_beacons()),
            }
            if self.layer is not None:
                metrics["entropy"] = self.layer.mean_entropy(info["alpha"])
            self._window = []
            self.history.setdefault("iteration", []).append(int(t))
            for key, value in metrics.items():
                self._record(key, value)
            if callback:
                cancel = bool(callback("metrics", t, metrics)) or cancel
        if callback and cfg.snapshot_every and (t % cfg.snapshot_every == 0 or t == cfg.iterations):
            cancel = bool(callback("snapshot", t, self.placement().to_dict())) or cancel
        if callback and cfg.checkpoint_every and t % cfg.checkpoint_every == 0 and t < cfg.iterations:
            cancel = bool(callback("checkpoint", t, self.state_dict())) or cancel
        return cancel

    # -- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The state to resume from, in copies: a grouped member's tensors are views into
        the group's stacked storage, which a saved view would carry whole."""
        state = {
            "iteration": self.iteration,
            "localizer": _copied(self.localizer.state_dict()),
            "optimizer": _copied(self.optimizer.state_dict()),
            "generator": self.generator.get_state(),
            "history": {k: list(v) for k, v in self.history.items()},
            "train_seconds": self.train_seconds,
            "config": self.config.as_dict(),
        }
        if self.layer is not None:
            state["layer"] = _copied(self.layer.state_dict())
            state["placement_optimizer"] = _copied(self.placement_optimizer.state_dict())
        return state

    def load_state_dict(self, state: dict) -> None:
        self.iteration = int(state["iteration"])
        self.localizer.load_state_dict(state["localizer"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"].cpu() if hasattr(state["generator"], "cpu") else state["generator"])
        self.history = {k: list(v) for k, v in state["history"].items()}
        self.train_seconds = float(state.get("train_seconds", 0.0))
        if self.layer is not None:
            self.layer.load_state_dict(state["layer"])
            self.placement_optimizer.load_state_dict(state["placement_optimizer"])

    @torch.no_grad()
    def recalibrate_batchnorm(self, batches: int) -> None:
        """Re-estimate BN statistics as exact averages over ``batches`` fresh batches of the
        final hard placement; short runs otherwise evaluate with running averages that
        still remember the first iterations (decay 0.99)."""
        if batches <= 0:
            return
        norms = [m for m in self.localizer.modules() if isinstance(m, nn.BatchNorm1d)]
        saved = [m.momentum for m in norms]
        for m in norms:
            m.reset_running_stats()
            m.momentum = None  # cumulative average
        self.localizer.train()
        if self.layer is not None:
            assignment = self.layer.hard_assignment()[:, 1:]
        else:
            assignment = self.fixed_assignment
        for _ in range(batches):
            interrupt.check()
            self.localizer(self._simulate(assignment)[1])
        for m, momentum in zip(norms, saved, strict=True):
            m.momentum = momentum

    def predictor(self):
        self.localizer.eval()
        return lambda powers: self.localizer(powers)
