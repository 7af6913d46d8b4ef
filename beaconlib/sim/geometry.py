"""Wall crossings between receivers and beacon sites (the seed-000 reference convention).

A wall counts when the segment receiver -> site meets it, both segments closed, within a
length ``eps``: the reference code counts a wall when the intersection of the two lines
lies inside both segments, inclusive, with 1e-4 in its raw map coordinates (1000 wide),
i.e. 1e-7 of the map's size (``CROSSING_EPS``; ``crossing_eps(plan)``). Here that reads:
the wall is extended by ``eps`` at both ends, and the receiver may lie up to ``eps`` short
of the wall's line. So a ray through a wall's end point, a T-junction, or a receiver a
fraction of a millimetre from a wall all count it. A site on a wall's line (within
``eps``) never counts that wall (the receiver segment is then parallel to it or ends on
it), as the reference's parallel-line case.

The direct count (``count_crossings``) and the lattice build (``lattice_crossings``, one
x-interval per lattice row) apply the same tests to the same extended walls, so their
counts agree wherever a point is not exactly on a test's boundary (a set of measure zero
once the walls are extended; tested on the built-in maps). Counting is vectorised in
torch and chunked over points, sites and walls (integer counts: chunking changes no
result) so memory stays bounded whatever the batch, and ``beaconlib.interrupt.check()``
runs between chunks.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from beaconlib import interrupt
from beaconlib.sim.maps import FloorPlan, lattice_shape

CROSSING_EPS = 1e-7  # of the map's size (its larger side)
_CHUNK_ELEMENTS = 8_000_000  # (points x sites x walls) per chunk: ~100 MB of temporaries
_LATTICE_CHUNK_ELEMENTS = 2_000_000  # (sites x walls x rows) per chunk of the lattice build


def as_tensor64(x) -> torch.Tensor:
    """A float64 tensor copy of an array, list or tensor (read-only numpy arrays included)."""
    if isinstance(x, torch.Tensor):
        return x.to(torch.float64)
    return torch.tensor(np.array(x, dtype=np.float64))


def crossing_eps(plan: FloorPlan) -> float:
    """The length tolerance of wall crossings on ``plan``: ``CROSSING_EPS`` of its size."""
    return CROSSING_EPS * max(plan.width, plan.height)


def extended_walls(walls: torch.Tensor, eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Walls (W, 4) with both ends moved ``eps`` outward along the wall, and the tolerance
    of each wall's orientation tests: ``eps`` x its extended length (an area, as the
    orientation products are: a point within ``eps`` of the line passes)."""
    d = walls[:, 2:] - walls[:, :2]
    length = torch.linalg.vector_norm(d, dim=1, keepdim=True)
    u = d / length.clamp_min(torch.finfo(walls.dtype).tiny)
    ext = torch.cat([walls[:, :2] - eps * u, walls[:, 2:] + eps * u], 1)
    return ext, eps * (length.squeeze(1) + 2 * eps)


def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def count_crossings(
    points: torch.Tensor, sites: torch.Tensor, walls: torch.Tensor, eps: float = CROSSING_EPS
) -> torch.Tensor:
    """Walls crossed by each receiver->site segment: (N, 2), (L, 2), (W, 4) -> (N, L) int16.
    ``eps``: the length tolerance (``crossing_eps(plan)``; the default suits a map whose
    larger side is 1)."""
    points = as_tensor64(points)
    sites = as_tensor64(sites).to(points.device)
    walls, tolerance = extended_walls(as_tensor64(walls).to(points.device), eps)
    n, num_sites, num_walls = len(points), len(sites), len(walls)
    out = torch.zeros((n, num_sites), dtype=torch.int16, device=points.device)
    if num_walls == 0 or n == 0:
        return out
    # blocks of sites x walls of at most _CHUNK_ELEMENTS; on any map of usual size one
    # block holds them all and only the points are chunked
    wall_step = min(num_walls, _CHUNK_ELEMENTS)
    site_step = min(num_sites, max(1, _CHUNK_ELEMENTS // wall_step))
    step = max(1, _CHUNK_ELEMENTS // (site_step * wall_step))
    blocks = [(s, w) for s in range(0, num_sites, site_step) for w in range(0, num_walls, wall_step)]
    # The site's side of each wall does not depend on the receiver: with one block, compute once.
    single = _orient_site(sites, walls) if len(blocks) == 1 else None
    tolerance = tolerance.view(1, 1, -1)
    for start in range(0, n, step):
        p = points[start : start + step]
        px, py = p[:, 0].view(-1, 1, 1), p[:, 1].view(-1, 1, 1)
        for s0, w0 in blocks:
            interrupt.check()
            site, wall = sites[s0 : s0 + site_step], walls[w0 : w0 + wall_step]
            tol = tolerance[..., w0 : w0 + wall_step]
            d_site = single if single is not None else _orient_site(site, wall)  # (1, S, W)
            wx1, wy1, wx2, wy2 = (wall[:, i].view(1, 1, -1) for i in range(4))
            sx, sy = site[:, 0].view(1, -1, 1), site[:, 1].view(1, -1, 1)
            d_recv = _orient(wx1, wy1, wx2, wy2, px, py)
            e1 = _orient(px, py, sx, sy, wx1, wy1)
            e2 = _orient(px, py, sx, sy, wx2, wy2)
            # the site clear of the wall's line, the receiver beyond it (or within eps of it),
            # and the wall's (extended) ends on either side of the receiver-site line
            beyond = ((d_site > tol) & (d_recv < tol)) | ((d_site < -tol) & (d_recv > -tol))
            wedge = ((e1 > 0) & (e2 < 0)) | ((e1 < 0) & (e2 > 0))
            out[start : start + step, s0 : s0 + site_step] += (beyond & wedge).sum(-1, dtype=torch.int16)
    return out


def _orient_site(sites: torch.Tensor, walls: torch.Tensor) -> torch.Tensor:
    """Orientation of each site against each wall's line: (1, S, W)."""
    wx1, wy1, wx2, wy2 = (walls[:, i].view(1, 1, -1) for i in range(4))
    return _orient(wx1, wy1, wx2, wy2, sites[:, 0].view(1, -1, 1), sites[:, 1].view(1, -1, 1))


def _half_plane_bounds(a, b, c, sign, y, tol):
    """Row-wise x-bounds of {sign * (a x + b y + c) > tol} for rows at heights ``y``.

    a, b, c, sign: (..., 1); y: (R,). Returns (lo, hi) of shape (..., R) (strict bounds)."""
    big = torch.tensor(float("inf"), dtype=torch.float64)
    coef = sign * a
    rhs = tol - sign * (b * y + c)
    safe = torch.where(coef == 0, torch.ones_like(coef), coef)
    bound = rhs / safe
    lo = torch.where(coef > 0, bound, -big)
    hi = torch.where(coef < 0, bound, big)
    # a horizontal condition holds on the whole row or nowhere on it
    never = (coef == 0) & (rhs >= 0)
    lo = torch.where(never, big, lo)
    return lo, hi


def lattice_crossings(
    plan: FloorPlan, x0: float, y0: float, step: float, nx: int, ny: int,
    sites: np.ndarray | None = None, eps: float | None = None, site_chunk: int = 32,
) -> torch.Tensor:
    """Exact crossing counts for every point of a regular lattice, (ny * nx, L) int8.

    Point index ``iy * nx + ix`` at ``(x0 + ix step, y0 + iy step)``. Each wall's "shadow"
    seen from a site is an intersection of half-planes (beyond the wall, inside the wedge
    through its endpoints), hence one x-interval per lattice row: the count is a
    difference array over rows, O(sites x walls x rows) instead of O(sites x walls x points).
    """
    walls, tolerance = extended_walls(torch.as_tensor(np.array(plan.walls), dtype=torch.float64).reshape(-1, 4),
                                      crossing_eps(plan) if eps is None else eps)
    tol_all = tolerance.view(1, -1, 1)
    sites_all = torch.as_tensor(
        np.array(plan.sites if sites is None else sites, dtype=np.float64).reshape(-1, 2)
    )
    num_sites = len(sites_all)
    ys = y0 + step * torch.arange(ny, dtype=torch.float64)
    counts = torch.zeros((num_sites, ny, nx), dtype=torch.int16)
    if len(walls) == 0:
        return counts.reshape(num_sites, -1).T.to(torch.int8).contiguous()
    x1_all, y1_all, x2_all, y2_all = (walls[:, i].view(1, -1, 1) for i in range(4))
    # orient(p1, p2, v) = a v_x + b v_y + c
    wa_all, wb_all = -(y2_all - y1_all), (x2_all - x1_all)
    wc_all = -(x2_all - x1_all) * y1_all + (y2_all - y1_all) * x1_all
    for start in range(0, num_sites, site_chunk):
        sites = sites_all[start : start + site_chunk]
        sx, sy = sites[:, 0].view(-1, 1, 1), sites[:, 1].view(-1, 1, 1)
        diff = torch.zeros((len(sites), ny, nx + 1), dtype=torch.int16)
        flat = diff.view(-1)
        # walls in chunks so that (sites x walls x rows) temporaries stay bounded; the
        # difference array takes integer increments, so the chunking changes nothing
        wall_step = max(1, _LATTICE_CHUNK_ELEMENTS // max(1, len(sites) * ny))
        for w0 in range(0, len(walls), wall_step):
            interrupt.check()
            w1 = w0 + wall_step
            x1, y1, x2, y2 = x1_all[:, w0:w1], y1_all[:, w0:w1], x2_all[:, w0:w1], y2_all[:, w0:w1]
            wa, wb, wc = wa_all[:, w0:w1], wb_all[:, w0:w1], wc_all[:, w0:w1]
            tol = tol_all[:, w0:w1]
            d_site = wa * sx + wb * sy + wc  # (S, W, 1)
            wall_sign = torch.where(d_site > tol, -1.0, 1.0).to(torch.float64)
            valid = d_site.abs() > tol
            # beyond the wall's line from the site, or within eps of it: -sign * f > -tol
            wlo, whi = _half_plane_bounds(wa, wb, wc, wall_sign, ys, -tol)
            # orient(v, s, p) = (s_y - p_y) v_x + (p_x - s_x) v_y + (s_x p_y - s_y p_x)
            e = [(sy - py, px - sx, sx * py - sy * px) for px, py in ((x1, y1), (x2, y2))]
            for s1, s2 in ((1.0, -1.0), (-1.0, 1.0)):
                lo1, hi1 = _half_plane_bounds(*e[0], torch.tensor(s1, dtype=torch.float64), ys, 0.0)
                lo2, hi2 = _half_plane_bounds(*e[1], torch.tensor(s2, dtype=torch.float64), ys, 0.0)
                lo = torch.maximum(torch.maximum(wlo, lo1), lo2)
                hi = torch.minimum(torch.minimum(whi, hi1), hi2)
                jmin = torch.floor((lo - x0) / step).clamp(-1, nx) + 1
                jmax = torch.ceil((hi - x0) / step).clamp(-1, nx + 1) - 1
                jmin = jmin.clamp(0, nx)
                jmax = jmax.clamp(-1, nx - 1)
                hit = (jmin <= jmax) & valid  # (S, W, R)
                s_idx, _, r_idx = torch.nonzero(hit, as_tuple=True)
                base = (s_idx * ny + r_idx) * (nx + 1)
                ones = torch.ones(len(base), dtype=torch.int16)
                flat.index_add_(0, base + jmin[hit].long(), ones)
                flat.index_add_(0, base + jmax[hit].long() + 1, -ones)
        counts[start : start + len(sites)] = diff.cumsum(-1, dtype=torch.int16)[..., :nx]
    interrupt.check()
    return counts.reshape(num_sites, -1).T.clamp(max=127).to(torch.int8).contiguous()


class CrossingLattice:
    """Exact crossing counts cached on a regular receiver lattice of one map.

    Training draws receiver locations from this lattice (cell centres, ``step`` apart), so
    the per-batch geometry is a gather instead of an (N x L x W) intersection test.
    ``step`` = 0.004 gives 250 x 175 points and 27 MB of int8 counts on a 1.0 x 0.7 map.
    """

    def __init__(
        self, plan: FloorPlan, step: float = 0.004, offset: float | None = None,
        sites: np.ndarray | None = None,
    ):
        started = time.perf_counter()
        self.step = step
        x0 = y0 = step / 2 if offset is None else offset
        self.nx, self.ny = lattice_shape(plan.width, plan.height, step, offset)
        xs = x0 + step * np.arange(self.nx)
        ys = y0 + step * np.arange(self.ny)
        self.xs, self.ys = xs, ys
        gx, gy = np.meshgrid(xs, ys)
        self.points = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1), dtype=torch.float32)
        self.counts = lattice_crossings(plan, x0, y0, step, self.nx, self.ny, sites=sites)
        self.setup_seconds = time.perf_counter() - started

    def __len__(self) -> int:
        return len(self.points)

    def sample(self, n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        idx = torch.randint(len(self.points), (n,), generator=generator)
        return self.points[idx], self.counts[idx]


def crossing_lattice(
    plan: FloorPlan, step: float = 0.004, offset: float | None = None,
    sites: np.ndarray | None = None,
) -> CrossingLattice:
    """The lattice of ``plan`` for ``step``/``offset`` (and beacon ``sites``, default the
    candidate sites), built once and kept on the plan."""
    site_key = None if sites is None else np.asarray(sites, dtype=np.float64).tobytes()
    key = ("lattice", round(step, 9), None if offset is None else round(offset, 9), site_key)
    if key not in plan._cache:
        plan._cache[key] = CrossingLattice(plan, step, offset, sites)
    return plan._cache[key]
