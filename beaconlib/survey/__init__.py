"""Real buildings: survey datasets (``dataset``: transmitters with known positions, RSS
measured at known points) and their readers (``csv_format``: the common one-column-per-
transmitter CSV shape, as UJIIndoorLoc; ``tetam``: the tetam BLE layout, fingerprints and
tracks windowed into samples)."""
