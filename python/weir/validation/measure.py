"""The measurements of ``weir validate``: plain functions of particle data,
tested on their own (tests/test_validation.py) so that a case cannot pass
because its measurement is broken."""
from __future__ import annotations

import numpy as np

#: Particles closer than this many fluid spacings are connected; the bulk is
#: the largest set of particles connected to each other.
ATTACHED_RADIUS = 1.5


def front_position(positions: np.ndarray, spacing: float) -> float:
    """The leading edge of a surge along +x, m.

    The largest x over the bulk, the largest set of particles connected by
    distances below ATTACHED_RADIUS spacings (a droplet or a spray cluster
    thrown ahead of the surge is not part of it, a thin tongue of liquid
    running ahead is), plus half a spacing: the liquid ends r beyond its
    outermost centres, as a block filled at x = r + k d ends half a spacing
    beyond its last ones.

    Parameters
    ----------
    positions : (n, 3) float array, m
    spacing : float
        The fluid's rest spacing d = 2r, m.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    p = np.asarray(positions, dtype=np.float64)
    if len(p) == 0:
        return float("nan")
    pairs = cKDTree(p).query_pairs(ATTACHED_RADIUS * spacing, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(p),) * 2)
    _, label = connected_components(graph, directed=False)
    bulk = label == np.argmax(np.bincount(label))
    return float(p[bulk, 0].max()) + 0.5 * spacing


def free_surface_height(count: int, spacing: float, base_area: float) -> float:
    """Height of the free surface of ``count`` particles at rest spacing over a
    flat base: the volume count d^3 spread over the base. A block filled at
    z = r + k d has its surface half a spacing above its top centres."""
    return count * spacing ** 3 / base_area


def hydrostatic_profile(z: np.ndarray, pressure: np.ndarray, surface: float, spacing: float,
                        rho0: float, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pressure binned by depth below the free surface, one bin per spacing.

    Returns
    -------
    depth : (bins,) array, m
        The middle of each bin that holds particles.
    measured : (bins,) array, Pa
        Mean pressure of the particles in the bin.
    exact : (bins,) array, Pa
        rho0 g depth, at the mean depth of those particles.
    """
    depth = surface - np.asarray(z, dtype=np.float64)
    pressure = np.asarray(pressure, dtype=np.float64)
    k = np.floor(depth / spacing).astype(np.int64)
    keep = depth >= 0
    k, depth, pressure = k[keep], depth[keep], pressure[keep]
    bins = np.unique(k)
    counts = np.bincount(k, minlength=bins.max() + 1 if len(bins) else 0)[bins]
    mean_depth = np.bincount(k, depth)[bins] / counts
    measured = np.bincount(k, pressure)[bins] / counts
    return (bins + 0.5) * spacing, measured, rho0 * g * mean_depth


def worst_relative_error(simulated_t: np.ndarray, simulated: np.ndarray, reference_t: np.ndarray,
                         reference: np.ndarray, lo: float, hi: float) -> float:
    """max |s(t_k) - r_k| / r_k over the reference points t_k in [lo, hi], with
    s interpolated linearly in the simulated series; NaN if none lies there."""
    reference_t, reference = np.asarray(reference_t), np.asarray(reference)
    inside = (reference_t >= lo) & (reference_t <= hi)
    if not inside.any():
        return float("nan")
    s = np.interp(reference_t[inside], simulated_t, simulated)
    return float(np.max(np.abs(s - reference[inside]) / np.abs(reference[inside])))


def oscillation_period(t: np.ndarray, signal: np.ndarray, band: float = 0.25) -> float:
    """Period of an oscillating signal, s: twice the mean time between its
    crossings of its mean value (linearly interpolated); NaN with fewer than
    two crossings. A crossing counts once the signal has gone from beyond
    band times its largest excursion on one side to beyond it on the other
    (the last crossing between them), so that noise about the mean does not
    add crossings."""
    t, s = np.asarray(t, dtype=np.float64), np.asarray(signal, dtype=np.float64)
    s = s - s.mean()
    theta = band * np.abs(s).max()
    side = np.where(s > theta, 1, np.where(s < -theta, -1, 0))
    outside = np.flatnonzero(side)
    crossings = []
    for k0, k1 in zip(outside[:-1], outside[1:]):  # frames, not particles
        if side[k0] == side[k1]:
            continue
        between = np.flatnonzero(np.sign(s[k0:k1]) * np.sign(s[k0 + 1:k1 + 1]) < 0) + k0
        j = between[-1]
        crossings.append(t[j] + (t[j + 1] - t[j]) * s[j] / (s[j] - s[j + 1]))
    if len(crossings) < 2:
        return float("nan")
    return float(2.0 * np.mean(np.diff(crossings)))


#: Columns beside each end wall that surface_slope leaves out.
SLOPE_MARGIN = 3


def column_tops(x: np.ndarray, z: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The free surface along x: the highest particle of each column
    [k d, (k + 1) d). Returns the columns' centres and their heights, m."""
    column = np.floor(np.asarray(x) / spacing).astype(int)
    top = np.full(column.max() + 1, -np.inf)
    np.maximum.at(top, column, z)
    return (np.arange(len(top)) + 0.5) * spacing, top


def surface_slope(positions: np.ndarray, spacing: float,
                  margin: int = SLOPE_MARGIN) -> tuple[np.ndarray, np.ndarray, float]:
    """The free surface along x of a tank at rest (``column_tops``) and its
    slope dz/dx: their least-squares line, leaving out ``margin`` columns at
    each end wall. Returns the columns' centres (m), their surface heights
    (m) and the slope.
    """
    x, top = column_tops(positions[:, 0], positions[:, 2], spacing)
    keep = slice(margin, len(top) - margin)
    return x, top, float(np.polyfit(x[keep], top[keep], 1)[0])
