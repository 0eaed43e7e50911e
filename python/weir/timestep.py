"""The size of each solver step: fixed, or adaptive (``[simulation] adaptive``).

A fixed step is ``Scene.step_time``, ``steps_per_frame`` of them to a frame.

An adaptive step follows the flow. The bounds are those of Ihmsen, Akinci,
Gissler, Teschner, "Boundary handling and adaptive time-stepping for
PCISPH", VRIPHYS 2010: the fastest particle moves at most ``cfl`` spacings d
in a step, dt <= cfl d / v_max, and the largest acceleration at most a
quarter of sqrt(d / a_max) in time, dt <= 0.25 sqrt(d / a_max), both from
the step before; the viscous term's dt <= 0.125 (2r)^2 / nu (Morris,
Fox, Zhu 1997) and XSPH's dt <= 1 / xsph; within ``min_time_step`` and
``max_time_step``. Within
those the step grows by ``GROWTH`` while the corrections stop at
``min_iterations`` and shrinks by ``SHRINK`` when they take more than
``SLOW`` beyond it, since PCISPH's iterations grow with the step.

Their density-error rule becomes a retry: a step whose corrections did not
reach the thresholds within ``max_iterations``, or whose fastest particle
moved more than half the support radius, is taken again from the state
before it at half the size. PCISPH's corrections diverge when liquid closes
on a wall or on liquid by more than about a tenth of the spacing in one step
(a flat impact, bench/impact.py), and no speed bound known in advance says
when that happens; the retry finds it.

Frames land on their times k / fps: what is left of the frame is split into
the fewest equal steps no longer than the one proposed, so no step is a
sliver (PCISPH removes what compression is left in one step, and in a
sliver that makes a kick) and none jumps in size at a frame's end (PCISPH's
pressure lags a change of step, and a floating body feels it).
"""
from __future__ import annotations

import math

from .checks import MAX_SUPPORT_FRACTION, smoothing_step, viscous_step

#: Ihmsen et al. 2010's factor of the force condition.
FORCE_FACTOR = 0.25
#: The most a step may grow over the one before, and what it shrinks by
#: when its corrections were slow: PCISPH's iterations grow with the step,
#: so a step that needs many costs more than two short ones.
GROWTH = 1.5
SHRINK = 0.8
#: A step grows when its corrections stopped at ``min_iterations``, and
#: shrinks when they took more than ``min_iterations`` + SLOW (measured on
#: tanks at rest, a dam break and flat drops: bench/README.md, "Adaptive
#: steps").
SLOW = 2


class Steps:
    """The steps of a bake: their sizes, and where frames end.

    Parameters
    ----------
    scene : weir.scene.Scene
    params : weir.core.SolverParams
        The solver's (its spacing, support radius and iteration limits).
    """

    def __init__(self, scene, params):
        sim = scene.simulation
        self.adaptive = sim.adaptive
        self.fixed = scene.step_time
        self.per_frame = scene.steps_per_frame
        self.fps = sim.fps
        self.cfl, self.lo, self.hi = sim.cfl, scene.min_step, scene.max_step
        self.spacing, self.support = params.spacing, params.support_radius
        self.min_iterations, self.max_iterations = params.min_iterations, params.max_iterations
        self.thresholds = (params.density_error, params.density_error_p99)
        self.viscous = viscous_step(params.particle_radius, params.viscosity)
        self.smoothing = smoothing_step(params.xsph) * (1.0 - 1e-9)  # within the core's check
        #: The next step's size before it is fitted to the frame, s.
        self.proposal = self.fixed
        #: The last step's size, s (what the emitters count from).
        self.last = self.fixed

    def frame_end(self, frame: int) -> float:
        """The time frame ``frame`` (1-based) ends at, s."""
        if not self.adaptive:
            return frame * self.per_frame * self.fixed
        return frame / self.fps

    def size(self, step: int, time: float, frame: int) -> tuple[float, float]:
        """Step number ``step`` (1-based) from ``time``: its size and the time
        it ends at, s. A fixed step ends at ``step`` times ``step_time``; an
        adaptive one on the frame's end exactly when it is the frame's last."""
        if not self.adaptive:
            return self.fixed, step * self.fixed
        end = self.frame_end(frame)
        left = end - time
        n = math.ceil(left / self.proposal * (1.0 - 1e-9))
        if n <= 1:
            return left, end
        dt = left / n
        return dt, time + dt

    def limit(self, dt: float) -> float:
        """The fastest a particle may move in a step of ``dt``, m/s."""
        return MAX_SUPPORT_FRACTION * self.support / dt

    def failed(self, stats, dt: float) -> bool:
        """Whether a step must be taken again: a speed beyond ``limit`` (or
        not finite), or corrections that ran out before the thresholds."""
        if not math.isfinite(stats.max_speed) or stats.max_speed > self.limit(dt):
            return True
        return (stats.iterations >= self.max_iterations
                and (stats.avg_density_error >= self.thresholds[0]
                     or stats.p99_density_error >= self.thresholds[1]))

    def retry(self, dt: float) -> float | None:
        """Half of ``dt``; None when that is below ``min_time_step``."""
        half = 0.5 * dt
        return None if half < self.lo * (1.0 - 1e-9) else half

    def done(self, stats, dt: float, retried: bool) -> None:
        """After a step of ``dt`` that held: the next one's size. It grows
        from the size proposed, not from a step cut short at a frame's end;
        from ``dt`` after a retry."""
        self.last = dt
        if not self.adaptive:
            return
        d = self.spacing
        bound = min(self.hi, self.viscous, self.smoothing)
        if stats.max_speed > 0.0:
            bound = min(bound, self.cfl * d / stats.max_speed)
        if stats.max_acceleration > 0.0:
            bound = min(bound, FORCE_FACTOR * math.sqrt(d / stats.max_acceleration))
        base = dt if retried else max(dt, self.proposal)
        if retried or stats.iterations > self.min_iterations + SLOW:
            base *= 1.0 if retried else SHRINK
        elif stats.iterations <= self.min_iterations:
            base *= GROWTH
        self.proposal = max(self.lo, min(bound, base))
