"""Seed 002: choosing which beacons an unknown listens to by the Cramér-Rao bound: the
bound (``crlb``), the exhaustive optimum (``subsets``), the selection rules as response
orders (``rules``), the same rules over a batch of trials (``batch``) and the studies a
spec runs (``study``: the paper's Fig. 3 and the floor-plan variant)."""
