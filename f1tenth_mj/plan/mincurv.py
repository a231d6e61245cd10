"""The minimum-curvature racing line (Heilmeier et al. 2019), iterated to convergence at F1TENTH scale.

The variables are lateral offsets alpha of evenly spaced center-line stations along fixed directions (the
center line's normals, blurred so that neighbours do not cross in tight hairpins). The line through the
shifted stations p = c + alpha d is a closed cubic spline, one parameter unit per segment, whose knot second
derivatives M = S p and first derivatives p' = W p are linear in alpha (S and W are fixed circulant
matrices). The objective is the integral of the squared curvature along the line. Unlike TUM's
opt_min_curv, which freezes p' (and so rewards moving inwards on a circle), the curvature
cross(p', M) / |p'|^3 is linearised in both, and each step is a damped QP inside a trust region that is
only taken when it lowers the true objective (a Gauss-Newton method). The line is
checked against the real track after every step, between stations too, so the margin cannot drift.

Minimum curvature is not minimum time where the car reaches its speed limit: there the shorter line is the
faster one. The lap-time-aware line (lap_time_line) blends in the length, as TUM's trajectory_planning_helpers
blends its shortest-path and minimum-curvature objectives: the squared chords sum(|p_{i+1} - p_i|^2) / 2h
(quadratic in alpha) stand for the length, and TOPPRA's lap time picks the blend.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from f1tenth_mj.line import ClosedLine
from f1tenth_mj.plan.speed import SpeedLimits, lap_time, speed_profile

QP_SPACING = 0.5
"""Station spacing (m) of the optimisation."""
MAX_ITERATIONS = 30
"""Cap on the linearise-and-solve iterations."""
LENGTH_WEIGHTS = (5.0, 7.5)
"""Weights of the length against the curvature tried by lap_time_line, in units of (a_max / v_max^2)^2."""
_COST_TOLERANCE = 1e-3
# Relative fall of the sum of squared curvature below which the iteration has converged.
_STEP_TOLERANCE = 1e-3
# Offset step (m) below which the iteration has converged.
_DIRECTION_BLUR = 1.5
# Standard deviation of the blur of the directions, in track widths: wide enough that in the hairpins
# of the race-track maps the directions cross beyond the inner edge.
_CROSSING_FRACTION = 0.8
# Offsets stop at this fraction of the distance to where neighbouring directions cross.
_SAFETY = 0.005
# Extra margin (m) kept inside the bounds, so that resampling between stations seldom breaks the margin (where it
# does, within_margin pulls the line back): every millimetre of it costs about 0.01 % of the lap.
_PULL_EXTRA = 0.002
# Pulled back this much (m) beyond the margin, so that a pull need not be repeated.
_SAMPLES = 3
# Points per segment, besides the station, at which the line is checked against the track.
_REMEASURE_TRIES = 5
# Rounds of re-measuring the widths of one step against the track.
_QP_ITERATIONS = 200
# ADMM iterations per QP: each QP is one step of the outer iteration, which checks its gain.
_DAMPING = 1e-3
# Levenberg-Marquardt weight on the squared step (1/m^2 per m^2 of step).
_QP_EPS = 1e-5
# OSQP's absolute and relative tolerances.
_TIMING_SPACING = 0.5
# Vertex spacing (m) at which lap_time_line times its candidate lines.
_TRUNCATION = 1e-7
# Entries of the circulant spline maps below this fraction of the largest are dropped (they decay
# geometrically away from the diagonal, so the maps are banded).


def clearance(track, xy) -> np.ndarray:
    """Distance (M,) of points (M, 2) from the nearer track edge, measured across the center line (negative outside)."""
    projection = track.centerline.project(np.asarray(xy, dtype=float).reshape(-1, 2))
    w_left, w_right = track.width_at(projection.s)
    return np.minimum(w_left - projection.offset, w_right + projection.offset)


def curvature_integral(line: ClosedLine) -> float:
    """Integral of the squared curvature along the evenly resampled line (1/m), the objective."""
    return float(np.sum(line.curvature**2) * line.length / len(line))


def _circulant(column: np.ndarray) -> sp.csr_matrix:
    """Sparse circulant matrix with the given first column, entries below _TRUNCATION of the largest dropped."""
    n = len(column)
    keep = np.flatnonzero(np.abs(column) > _TRUNCATION * np.abs(column).max())
    rows = (np.arange(n)[:, None] + keep[None, :]) % n
    cols = np.broadcast_to(np.arange(n)[:, None], rows.shape)
    return sp.csr_matrix((np.broadcast_to(column[keep], rows.shape).ravel(), (rows.ravel(), cols.ravel())),
                         shape=(n, n))


class _SplineMaps:
    """The linear maps of a closed cubic spline with unit parameter steps: M = S p, p' = W p at the knots."""

    def __init__(self, n: int):
        unit = np.zeros(n)
        unit[0] = 1.0
        # Continuity of p': M_{i-1} + 4 M_i + M_{i+1} = 6 (p_{i-1} - 2 p_i + p_{i+1}); circulant, so by FFT.
        a, b = 4 * unit + np.roll(unit, 1) + np.roll(unit, -1), 6 * (np.roll(unit, 1) - 2 * unit + np.roll(unit, -1))
        s_column = np.real(np.fft.ifft(np.fft.fft(b) / np.fft.fft(a)))
        # p'_i = p_{i+1} - p_i - (2 M_i + M_{i+1}) / 6.
        w_column = np.roll(unit, -1) - unit - (2 * s_column + np.roll(s_column, -1)) / 6
        self.S, self.W = _circulant(s_column), _circulant(w_column)


class _Spline:
    """The spline through stations p: knot derivatives, the curvature residuals and their gradients, and with
    length_weight w > 0 the residuals sqrt(w / 2h) (p_{i+1} - p_i), whose squares add about w times the
    length (stations h apart)."""

    def __init__(self, maps: _SplineMaps, p: np.ndarray, length_weight: float = 0.0, spacing: float = 1.0):
        self.p = p
        self.length_scale = np.sqrt(length_weight / (2 * spacing))
        self.m = maps.S @ p
        self.g = maps.W @ p
        norm = np.linalg.norm(self.g, axis=1)
        cross = self.g[:, 0] * self.m[:, 1] - self.g[:, 1] * self.m[:, 0]
        # Residuals kappa sqrt(|p'|) = cross(p', M) / |p'|^2.5: their squares sum to the integral of kappa^2
        # along the line (|p'| is the arc length per parameter step), not over the stations.
        curvature = cross / norm**2.5
        self.dr_dm = np.stack([-self.g[:, 1], self.g[:, 0]], axis=1) / norm[:, None] ** 2.5
        self.dr_dg = (np.stack([self.m[:, 1], -self.m[:, 0]], axis=1) / norm[:, None] ** 2.5
                      - 2.5 * (curvature / norm**2)[:, None] * self.g)
        # sum |dp|^2 / 2h has the gradient of the length where the stations are about h apart.
        chords = self.length_scale * (np.roll(p, -1, axis=0) - p).T.ravel()
        self.residual = np.concatenate([curvature, chords]) if self.length_scale > 0 else curvature
        self.cost = float(np.sum(self.residual**2))

    def samples(self, count: int) -> np.ndarray:
        """Points (N, count, 2) of the spline at fractions (k + 1) / (count + 1) along each segment."""
        t = ((np.arange(count) + 1.0) / (count + 1))[None, :, None]
        p, m = self.p[:, None], self.m[:, None]
        p_next, m_next = np.roll(p, -1, axis=0), np.roll(m, -1, axis=0)
        return (1 - t) * p + t * p_next + ((((1 - t) ** 3 - (1 - t)) * m + (t**3 - t) * m_next) / 6)


def _directions(center: ClosedLine, sigma: float) -> np.ndarray:
    """The center line's normals blurred over sigma metres, so that they rotate no faster than the track allows."""
    step = center.length / len(center)
    blurred = gaussian_filter1d(center.normals, sigma / step, axis=0, mode="wrap")
    return blurred / np.linalg.norm(blurred, axis=1, keepdims=True)


def _crossing_limits(c: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest offsets (left, right) along d before the ray of a station crosses a neighbour's."""
    left = np.full(len(c), np.inf)
    right = np.full(len(c), np.inf)
    for shift in (1, -1):
        dn, gap = np.roll(d, -shift, axis=0), np.roll(c, -shift, axis=0) - c
        # Solve c + a d = c_next + b d_next for a (Cramer's rule on [d, -d_next]).
        det = -d[:, 0] * dn[:, 1] + d[:, 1] * dn[:, 0]
        safe = np.abs(det) > 1e-12
        a = np.where(safe, (-gap[:, 0] * dn[:, 1] + gap[:, 1] * dn[:, 0]) / np.where(safe, det, 1.0), np.inf)
        left = np.where(safe & (a > 0), np.minimum(left, a), left)
        right = np.where(safe & (a < 0), np.minimum(right, -a), right)
    return _CROSSING_FRACTION * left, _CROSSING_FRACTION * right


def _overshoot(track, xy: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """How far (m) points (M, 2) reach into the left and the right margin of half_width, on the real track."""
    projection = track.centerline.project(xy)
    w_left, w_right = track.width_at(projection.s)
    return (np.maximum(projection.offset - (w_left - half_width), 0.0),
            np.maximum(-(w_right - half_width) - projection.offset, 0.0))


def _violation(track, spline: _Spline, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """How far (m) the line reaches into the left and the right margin next to each station."""
    points = np.concatenate([spline.p[:, None], spline.samples(_SAMPLES)], axis=1)
    left, right = (over.reshape(points.shape[:2]).max(axis=1)
                   for over in _overshoot(track, points.reshape(-1, 2), half_width))
    # A segment reaching into the margin is pulled back at both of its stations.
    return np.maximum(left, np.roll(left, 1)), np.maximum(right, np.roll(right, 1))


def _qp_step(maps: _SplineMaps, spline: _Spline, d: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """Offset step (N,) minimising the linearised sum of squared curvature within [lower, upper], and its prediction."""
    n = len(d)
    # residual + G step: the chain rule through p = c + alpha d, M = S p and p' = W p.
    G = sum(sp.diags(spline.dr_dg[:, k]) @ maps.W @ sp.diags(d[:, k])
            + sp.diags(spline.dr_dm[:, k]) @ maps.S @ sp.diags(d[:, k]) for k in range(2))
    if spline.length_scale > 0:
        # The chord residuals, x then y: (p_{i+1} - p_i) through p = c + alpha d.
        difference = sp.eye(n, k=1) + sp.csr_matrix(([1.0], ([n - 1], [0])), shape=(n, n)) - sp.eye(n)
        G = sp.vstack([G] + [spline.length_scale * difference @ sp.diags(d[:, k]) for k in range(2)])
    G = G.tocsc()
    # The damping (Levenberg-Marquardt) keeps the QP strictly convex where straights leave the curvature
    # flat; it vanishes with the step, so the converged line does not depend on it.
    P = 2 * (G.T @ G) + 2 * _DAMPING * sp.eye(n)
    solver = osqp.OSQP()
    solver.setup(sp.triu(P, format="csc"), 2 * (G.T @ spline.residual), sp.eye(n, format="csc"), lower, upper,
                 verbose=False, eps_abs=_QP_EPS, eps_rel=_QP_EPS, max_iter=_QP_ITERATIONS)
    result = solver.solve(raise_error=False)
    if result.x is None or not np.all(np.isfinite(result.x)):
        raise RuntimeError(f"the curvature QP failed: {result.info.status}")
    step = np.clip(result.x, lower, upper)
    return step, float(np.sum((spline.residual + G @ step) ** 2))


def min_curvature_line(track, vehicle_width: float, spacing: float = 0.1,
                       qp_spacing: float = QP_SPACING, max_iterations: int = MAX_ITERATIONS) -> ClosedLine:
    """The closed line of least squared curvature keeping vehicle_width / 2 from the edges, resampled at spacing.

    `track` has a `centerline` (ClosedLine) and `w_left`, `w_right` at its vertices; `vehicle_width`
    includes the safety margins.
    """
    problem = _Offsets(track, vehicle_width, qp_spacing, max_iterations)
    return problem.line(problem.descend(np.zeros(problem.n)), spacing)


def lap_time_line(track, vehicle_width: float, limits: SpeedLimits, spacing: float = 0.1,
                  qp_spacing: float = QP_SPACING, max_iterations: int = MAX_ITERATIONS,
                  length_weights=LENGTH_WEIGHTS) -> ClosedLine:
    """Of the minimum-curvature line and the lines of least sum(kappa^2 ds) + w * length, the fastest under `limits`.

    Each length weight w is given in units of kappa_v^2, where kappa_v = a_max / v_max^2 is the sharpest
    curve the car takes at its speed limit: the slower the car's top speed against its grip, the more of the lap it
    drives flat out, and the more the length counts. Each blend starts from the line before it; TOPPRA times
    every candidate, so the line is never slower than the minimum-curvature one.
    """
    weights = [float(w) for w in length_weights]
    if not all(np.isfinite(w) and w > 0 for w in weights):
        raise ValueError(f"length weights must be positive numbers, got {list(length_weights)!r}")
    problem = _Offsets(track, vehicle_width, qp_spacing, max_iterations)
    alpha = problem.descend(np.zeros(problem.n))
    best, best_time = alpha, problem.lap_time(alpha, limits)
    kappa_v = limits.a_max / limits.v_max**2
    for weight in weights:
        alpha = problem.descend(alpha, weight * kappa_v**2)
        time = problem.lap_time(alpha, limits)
        if time < best_time:
            best, best_time = alpha, time
    return problem.line(best, spacing)


class _Offsets:
    """The lateral offsets of a track's stations: their bounds, and descents of weighted objectives within them."""

    def __init__(self, track, vehicle_width: float, qp_spacing: float, max_iterations: int):
        if not (np.isfinite(vehicle_width) and vehicle_width > 0):
            raise ValueError(f"vehicle_width must be positive, got {vehicle_width!r}")
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        self.track, self.half, self.max_iterations = track, 0.5 * vehicle_width, max_iterations
        center = ClosedLine(track.centerline.xy, spacing=qp_spacing)
        w_left, w_right = track.width_at(track.centerline.project(center.xy).s)
        room = np.minimum(w_left, w_right) - self.half - _SAFETY
        if np.any(room < 0):
            worst = int(np.argmin(room))
            raise ValueError(f"vehicle_width={vehicle_width} does not fit the track at s={center.s[worst]:.2f} m "
                             f"(width {w_left[worst] + w_right[worst]:.3f} m)")
        self.c = center.xy
        self.n = len(self.c)
        self.d = _directions(center, sigma=_DIRECTION_BLUR * float(np.median(w_left + w_right)))
        # An offset along the tilted direction d moves the point across the track by alpha cos(tilt).
        self.cos_tilt = np.maximum(np.einsum("ij,ij->i", self.d, center.normals), 0.1)
        cross_left, cross_right = _crossing_limits(self.c, self.d)
        self.upper = np.minimum((w_left - self.half - _SAFETY) / self.cos_tilt, cross_left)
        self.lower = -np.minimum((w_right - self.half - _SAFETY) / self.cos_tilt, cross_right)
        self.maps = _SplineMaps(self.n)
        self.step = center.length / self.n

    def spline(self, alpha: np.ndarray, length_weight: float = 0.0) -> _Spline:
        return _Spline(self.maps, self.c + alpha[:, None] * self.d, length_weight, self.step)

    def line(self, alpha: np.ndarray, spacing: float) -> ClosedLine:
        """The line through the offset stations, resampled at spacing, kept within the margin."""
        return within_margin(self.track, ClosedLine(self.spline(alpha).p, spacing=spacing), self.half)

    def lap_time(self, alpha: np.ndarray, limits: SpeedLimits) -> float:
        """TOPPRA lap time (s) along the line through the offset stations."""
        line = ClosedLine(self.spline(alpha).p, spacing=_TIMING_SPACING)
        v, _ = speed_profile(line.s, line.curvature, line.length, limits)
        return lap_time(line.s, v, line.length)

    def descend(self, alpha: np.ndarray, length_weight: float = 0.0) -> np.ndarray:
        """Offsets of least sum(kappa^2 ds) + length_weight * length from alpha (Gauss-Newton in a trust region),
        the line kept on the track."""
        track, half, d, cos_tilt = self.track, self.half, self.d, self.cos_tilt
        spline = self.spline(alpha, length_weight)
        radius = float(np.max(self.upper - self.lower))
        for _ in range(self.max_iterations):
            lower, upper = self.lower, self.upper
            step, predicted = _qp_step(self.maps, spline, d, np.maximum(lower - alpha, -radius),
                                       np.minimum(upper - alpha, radius))
            trial = alpha + step
            for _ in range(_REMEASURE_TRIES):
                # The tilted directions misjudge the width a little: tighten where the real track says so.
                left_over, right_over = _violation(track, self.spline(trial), half + _SAFETY)
                if not (np.any(left_over > 0) or np.any(right_over > 0)):
                    break
                upper = np.where(left_over > 0, np.maximum(trial - 1.5 * left_over / cos_tilt, lower), upper)
                lower = np.where(right_over > 0, np.minimum(trial + 1.5 * right_over / cos_tilt, upper), lower)
                trial = np.clip(trial, lower, upper)
            self.lower, self.upper = lower, upper
            if np.any(alpha < lower) or np.any(alpha > upper):
                alpha = np.clip(alpha, lower, upper)
                spline = self.spline(alpha, length_weight)
            trial_spline = self.spline(trial, length_weight)
            gain = (spline.cost - trial_spline.cost) / max(spline.cost - predicted, 1e-12)
            moved = float(np.max(np.abs(trial - alpha)))
            converged = 0 <= spline.cost - trial_spline.cost < _COST_TOLERANCE * spline.cost
            if trial_spline.cost < spline.cost:
                alpha, spline = trial, trial_spline
            # Trust region: grow it while the linearisation predicts well, shrink it when it does not.
            if gain > 0.75:
                radius = min(2 * radius, float(np.max(upper - lower)))
            elif gain < 0.25:
                radius = 0.25 * moved
            if converged or moved < _STEP_TOLERANCE or radius < _STEP_TOLERANCE:
                break
        return alpha


def within_margin(track, line: ClosedLine, half_width: float, reach: float = 1.0, tries: int = 5) -> ClosedLine:
    """The line with any stretch closer than half_width to an edge pulled smoothly back, each pull spread over
    `reach` metres either side; a ValueError naming where if `tries` rounds of pulls do not free it."""
    if not (np.isfinite(reach) and reach > 0):
        raise ValueError(f"reach must be a positive number of metres, got {reach!r}")
    for _ in range(tries):
        left_over, right_over = _overshoot(track, line.xy, half_width)
        if not (np.any(left_over > 0) or np.any(right_over > 0)):
            return line
        # Widen each correction (plus a little) and blur it, so that the pulled line stays smooth. It moves along
        # the line's own normals: seen from a line inside a tight corner, the center line's normals jump.
        width = max(int(round(reach / (line.length / len(line)))), 1)
        shift = sum(sign * gaussian_filter1d(maximum_filter1d(over + _PULL_EXTRA * (over > 0), 2 * width + 1,
                                                              mode="wrap"), width / 3, mode="wrap")
                    for sign, over in ((-1.0, left_over), (1.0, right_over)))
        line = ClosedLine(line.xy + shift[:, None] * line.normals)
    over = np.maximum(*_overshoot(track, line.xy, half_width))
    worst = int(np.argmax(over))
    at = track.centerline.project(line.xy[worst]).s
    raise ValueError(f"could not keep the racing line {half_width} m from the track edges: it stays "
                     f"{over[worst]:.3f} m too close at s={at:.2f} m of the center line, where the track is "
                     f"{sum(track.width_at(at)):.3f} m wide (a smaller vehicle_width may fit)")
