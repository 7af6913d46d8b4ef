"""The one preset table: what ``smoke``, ``quick`` and ``paper`` fill in for every section a
spec leaves out (``beaconlib.specs`` merges it; explicit values always win).

- ``smoke``: seconds; tests and demos.
- ``quick``: the CPU default, minutes on two cores. Its regulariser decays faster
  (``decay_fraction`` 0.06 T rather than the paper's 0.1 T), because at 40k iterations the
  paper's decay leaves more beacons than a localizer trained that briefly can use.
- ``paper``: the seed-000 authors' reference code where the spec can express it (a fixed
  set of uniform training locations, continuous phases, the staircase lambda decay, eta per
  map, the reference localizer layers); what still differs is listed in
  docs/implementation-notes.md.

``evaluation`` is chosen by the spec's ``evaluation.preset``; ``training``, ``inference``
and ``regularizer`` (``placement.regularizer``) follow ``training.preset``; a top-level
``preset`` is the default of both. ``resolve`` is the one place a spec's data is merged with
the table (``ExperimentSpec`` calls it before validating)."""

from __future__ import annotations

from typing import Any, Literal

PresetName = Literal["smoke", "quick", "paper"]
DEFAULT_PRESET = "quick"

PRESETS: dict[str, dict[str, dict]] = {
    "smoke": {
        "training": dict(iterations=300, batch_size=128, lr=0.01, momentum=0.9, clip=1.0,
                         placement_optimizer="adam", placement_lr=0.05, alpha_max=126.0, alpha_power=2.0,
                         hard_fraction=0.9, phases="per-beacon", lattice_step=0.01, log_every=10,
                         snapshot_every=50, checkpoint_every=100, bn_recalibration=50,
                         locations="lattice", location_count=100_000, phase_draws="sliced"),
        "inference": dict(width=64, blocks=2, input_transform="none", layers="bias-before-bn"),
        "regularizer": dict(decay_fraction=0.1, decay="smooth"),
        "evaluation": dict(step=0.05, offset=0.025, draws=4, block=2, phase_draws="sliced"),
    },
    "quick": {
        "training": dict(iterations=40_000, batch_size=256, lr=0.02, momentum=0.9, clip=1.0,
                         placement_optimizer="adam", placement_lr=0.01, alpha_max=126.0, alpha_power=2.0,
                         hard_fraction=0.8, lr_decay_start=0.8, phases="per-beacon", lattice_step=0.004,
                         log_every=200, snapshot_every=2000, checkpoint_every=4000, bn_recalibration=100,
                         compile=True, locations="lattice", location_count=100_000, phase_draws="sliced"),
        "inference": dict(width=256, blocks=6, input_transform="none", layers="bias-before-bn"),
        "regularizer": dict(decay_fraction=0.06, decay="smooth"),
        "evaluation": dict(step=0.01, offset=0.005, draws=20, block=20, phase_draws="sliced"),
    },
    "paper": {
        "training": dict(iterations=1_000_000, batch_size=1000, lr=0.01, momentum=0.9, clip=1.0,
                         placement_optimizer="sgd", placement_lr=0.01, alpha_max=126.0, alpha_power=2.0,
                         hard_fraction=0.9, phases="per-channel", lattice_step=0.004, log_every=1000,
                         snapshot_every=10_000, checkpoint_every=50_000, bn_recalibration=0,
                         locations="uniform", location_count=100_000, phase_draws="continuous"),
        "inference": dict(width=1024, blocks=6, input_transform="none", layers="reference"),
        "regularizer": dict(decay_fraction=0.1, decay="steps"),
        "evaluation": dict(step=0.004, offset=0.001, draws=100, block=20, phase_draws="continuous"),
    },
}


# the reference code's regulariser decay per map (eta; NOTES.md: 0.25 on map 1, 0.5 on map 2),
# which the paper preset takes for a built-in map unless the spec sets its own
PAPER_ETA = {"map1": 0.25, "map2": 0.5}


def is_preset(name: object) -> bool:
    """``name`` is a preset (a list or dict given as one is not: the ``preset`` field's own
    validation refuses it with its path rather than a TypeError here)."""
    return isinstance(name, str) and name in PRESETS


def preset_values(name: str, section: str) -> dict:
    """A copy of one section of a preset."""
    return dict(PRESETS[name][section])


def resolve(data: Any) -> Any:
    """A spec's raw data with every section a preset fills completed from it, explicit
    values winning (an explicit null included: ``lr_decay_start: null`` is a constant rate;
    but an explicit null in ``inference`` is the preset's, e.g. its width):

    - a top-level ``preset`` is the preset of ``training`` and ``evaluation`` unless they
      name their own;
    - ``training`` and ``evaluation`` from their preset (``quick`` unless named);
    - ``inference`` and ``placement.regularizer`` from the training preset, with the paper's
      ``eta`` for its built-in map (``PAPER_ETA``) under the ``paper`` preset.

    What is not a mapping, and a preset name that is none, is left as it is: validation
    refuses it with its path."""
    if not isinstance(data, dict):
        return data
    data = dict(data)
    top = data.get("preset")
    for section in ("training", "evaluation"):
        value = data.get(section)
        if is_preset(top):
            value = value or {}
            if isinstance(value, dict):
                value = {"preset": top, **value}
        data[section] = _section(value, section)
    training = data["training"]
    name = training.get("preset", DEFAULT_PRESET) if isinstance(training, dict) else DEFAULT_PRESET
    if not is_preset(name):
        return data
    inference = data.get("inference") or {}
    if isinstance(inference, dict):
        data["inference"] = {
            **preset_values(name, "inference"),
            **{k: v for k, v in inference.items() if v is not None},
        }
    placement = data.get("placement") or {}
    regularizer = (placement.get("regularizer") or {}) if isinstance(placement, dict) else None
    if isinstance(regularizer, dict):
        map_name = data.get("map")
        per_map = (
            {"eta": PAPER_ETA[map_name]}
            if name == "paper" and isinstance(map_name, str) and map_name in PAPER_ETA
            else {}
        )
        data["placement"] = {
            **placement,
            "regularizer": {**preset_values(name, "regularizer"), **per_map, **regularizer},
        }
    return data


def _section(data: Any, section: str) -> Any:
    """``training`` or ``evaluation``: the fields left out, from its named preset."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        return data
    name = data.get("preset", DEFAULT_PRESET)
    if not is_preset(name):
        return data
    return {**preset_values(name, section), **{k: v for k, v in data.items() if k != "preset"}, "preset": name}
