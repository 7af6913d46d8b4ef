"""The placement engine: where K beacons go, on which channels, chosen in seconds by the
information bound of the map's own RF model (walls, channels, interference), with a target
count, robustness to a failed beacon, beacons already mounted, and the install sheet.

- ``information``: the Fisher information per point of beacons on channels, the objectives;
- ``optimize``: lazy greedy over (site, channel) pairs, then swap local search;
- ``run``: the spec's ``placement: {kind: optimized}``, and the bound every placement reports;
- ``sheet``: the install sheet (standard library only: the service writes it)."""
