"""The shared simulator: floor plans (``maps``), wall crossings (``geometry``), the RF model
with walls and same-channel interference (``propagation``), fixed beacon layouts
(``layouts``) and the error-map evaluation (``evaluation``). It imports none of the method
packages (``nbp``, ``baselines``, ``selection``, ``network``), which all build on it."""
