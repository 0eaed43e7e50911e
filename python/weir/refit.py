"""Boundary masses refitted to the ideal sheet: the paper's method on an
irregular sampling.

Nie et al. eqs. (5)-(6) weight each boundary particle by its number density,
which evens out how densely a sampling covers a surface, but not where its
samples fall: one spacing out from an irregular sampling the boundary's
density still varies from place to place, and PCISPH turns that into a kick
(docs/method.md, "Irregular sampling"). Here the weighted masses are the
prior of a damped least-squares fit to what the ideal sheet reads at points
where fluid can be:

- the ideal sheet is the surface as a fine quadrature (``Solids.sheet``: its
  triangles cut into equal ones with edges of at most r, their centroids set
  r inside as the samples are, with their areas), weighted as eqs. (5)-(6)
  weight the samples but by area: m_q = mu A0 a_q / rho_a(q), with rho_a(q) = sum_q' a_q' W(y_q
  - y_q') over the sheet and its mirror images across the container faces
  within h (boundary_nie.c), A0 the integral of W over a plane through its
  centre and mu the sheet mass of boundary.c; halved on a container face.
  On an open plane m_q = mu a_q; where two faces of a thin part meet, each
  carries half; beside a wall the mirror keeps it as in open space;
- the points are PROBES per sample, each NEAR d to FAR d out along its
  normal (where fluid at rest lies, one spacing d out, and a little
  farther) and up to d / 2 aside, inside the container;
- the fit minimises |A m - T|^2 + lambda^2 |m - m0|^2, A_tk = W(x_t - x_k),
  with lambda RIDGE times a column's rms norm, and keeps every mass within
  SPAN of its prior: on a sampled plane the fit moves 99 % of them by less
  than a fifth, and where a coarse sampling meets fine geometry (the
  letters of the CBD preview, strokes a few spacings wide) it would move
  some ten-fold.

The probes come from a fixed seed, so a resumed bake gets the same masses.
"""
from __future__ import annotations

import itertools

import numpy as np

#: Probe points per boundary particle, the ridge towards eqs. (5)-(6), and
#: the most a fitted mass may differ from the prior (a factor either way).
PROBES = 8
RIDGE = 0.1
SPAN = 4.0 / 3.0
#: How far out the probes lie, in fluid spacings d.
NEAR, FAR = 0.9, 1.4
#: Points per chunk of the sheet's sums (memory: about 400 pairs each).
CHUNK = 20_000
#: A point within this many particle radii of a container face lies on it (boundary.c).
ON_FACE = 0.01


def _pairs(tree, x: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (into x), columns (into the tree's points) and distances of the
    pairs closer than h."""
    from scipy.spatial import cKDTree

    near = cKDTree(x).sparse_distance_matrix(tree, h, output_type="ndarray")
    return near["i"].astype(np.int64), near["j"].astype(np.int64), near["v"]


def _weights(points: np.ndarray, x: np.ndarray, h: float, kind: str):
    """W(x_t - p_k) as a sparse (len(x), len(points)) matrix."""
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    from .core import kernel

    rows, cols, dist = _pairs(cKDTree(points), x, h)
    return sp.csr_matrix((kernel(dist, h, kind)[0], (rows, cols)), shape=(len(x), len(points)))


def _sums(tree, mass: np.ndarray, x: np.ndarray, h: float, kind: str) -> np.ndarray:
    """sum_q mass_q W(x_t - p_q) over the tree's points p_q, for each x_t,
    CHUNK at a time."""
    from .core import kernel

    out = np.zeros(len(x))
    for a in range(0, len(x), CHUNK):
        part = x[a:a + CHUNK]
        rows, cols, dist = _pairs(tree, part, h)
        out[a:a + CHUNK] = np.bincount(rows, kernel(dist, h, kind)[0] * mass[cols],
                                       minlength=len(part))
    return out


def _on_faces(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: float):
    """(n, 3) booleans: on the min face of each axis, and on the max face."""
    return np.abs(points - lo) < ON_FACE * r, np.abs(hi - points) < ON_FACE * r


def sheet_masses(sheet: tuple[np.ndarray, np.ndarray, np.ndarray], params,
                 sheet_mass: float, tree=None) -> np.ndarray:
    """The masses m_q of the fine quadrature ``sheet`` = (points, normals,
    area): eqs. (5)-(6) by area, with the container's mirror images (module
    docstring); ``sheet_mass`` is mu, kg/m^2; ``tree``: a cKDTree of the
    points, if the caller has one."""
    from scipy.spatial import cKDTree

    from .core import kernel

    y, area = sheet[0], sheet[2]
    h, kind, r = params.support_radius, params.kernel, params.particle_radius
    lo, hi = np.asarray(params.box_min), np.asarray(params.box_max)
    tree = cKDTree(y) if tree is None else tree
    rho = _sums(tree, area, y, h, kind)  # the point itself included: a_q W(0)
    on_lo, on_hi = _on_faces(y, lo, hi, r)
    near_lo, near_hi = y - lo < h, (hi - y < h) & ~(y - lo < h)
    # every non-empty set of near faces, one per axis: mirror the point across them
    for sides in itertools.product((None, 0, 1), repeat=3):
        if sides == (None, None, None):
            continue
        pick = np.ones(len(y), dtype=bool)
        off = np.ones(len(y), dtype=bool)  # the sheet's points not on those faces
        image = y.copy()
        for k, side in enumerate(sides):
            if side is None:
                continue
            pick &= (near_lo if side == 0 else near_hi)[:, k]
            off &= ~(on_lo if side == 0 else on_hi)[:, k]
            plane = lo[k] if side == 0 else hi[k]
            image[:, k] = 2.0 * plane - y[:, k]
        if pick.any():
            rho[pick] += _sums(tree, area * off, image[pick], h, kind)
    s = np.linspace(0.0, h, 4001)
    a0 = 2.0 * np.pi * np.trapz(kernel(s, h, kind)[0] * s, s)
    share = 0.5 ** (on_lo.sum(axis=1) + on_hi.sum(axis=1))
    return sheet_mass * a0 * area * share / rho


def refit(solver, sheet: tuple[np.ndarray, np.ndarray, np.ndarray],
          seed: int = 0) -> np.ndarray:
    """The masses of ``solver``'s boundary particles (``boundary_pos`` order)
    fitted to the ideal sheet ``sheet`` = (points, normals, area), the fine
    quadrature of their surfaces (module docstring)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    from scipy.spatial import cKDTree

    prm = solver.params
    h, d, kind = prm.support_radius, prm.spacing, prm.kernel
    pos = solver.boundary_pos.T.astype(np.float64)
    normal = solver.boundary_normal.T.astype(np.float64)
    prior = solver.boundary_mass.astype(np.float64)
    nb = len(pos)
    if nb == 0 or len(sheet[0]) == 0:
        return prior
    lo, hi = np.asarray(prm.box_min), np.asarray(prm.box_max)
    # probes out along each normal and aside, in the container
    rng = np.random.default_rng(seed)
    k = np.repeat(np.arange(nb), PROBES)
    n = normal[k]
    side = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    side /= np.linalg.norm(side, axis=1)[:, None]
    other = np.cross(n, side)
    angle = rng.uniform(0.0, 2.0 * np.pi, len(k))
    radius = 0.5 * d * np.sqrt(rng.uniform(0.0, 1.0, len(k)))
    x = (pos[k] + n * (d * rng.uniform(NEAR, FAR, len(k)))[:, None]
         + (radius * np.cos(angle))[:, None] * side + (radius * np.sin(angle))[:, None] * other)
    x = x[np.all((x >= lo) & (x <= hi), axis=1)]
    tree = cKDTree(sheet[0])
    target = _sums(tree, sheet_masses(sheet, prm, solver.sheet_mass, tree), x, h, kind)
    scale = float(prior.mean())
    a = _weights(pos, x, h, kind) * scale
    lam = RIDGE * float(np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).mean()))
    step = sla.lsqr(sp.vstack([a, lam * sp.identity(nb)]),
                    np.concatenate([target - a @ (prior / scale), np.zeros(nb)]),
                    atol=1e-10, btol=1e-10, iter_lim=5000)[0]
    return np.clip(prior + step * scale, prior / SPAN, prior * SPAN)
