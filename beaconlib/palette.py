"""Colours for pictures of runs: one per channel, shared by the service's PNGs and the
worker's recordings so that a channel looks the same in both. Presentation only (no
science reads it); it sits in beaconlib because the service and the worker never import
each other. Sixteen colours of Sasha Trubetskoy's distinct-colour list, in its order."""

from __future__ import annotations

CHANNEL_COLOURS: list[tuple[int, int, int]] = [
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128), (220, 190, 255),
    (170, 110, 40), (255, 250, 200), (128, 0, 0), (170, 255, 195)]


def channel_colour(channel: int) -> tuple[int, int, int]:
    """The colour of ``channel`` (the list repeats beyond 16 channels)."""
    return CHANNEL_COLOURS[int(channel) % len(CHANNEL_COLOURS)]
