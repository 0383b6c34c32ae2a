"""Motion primitives of Mueller, Hehn and D'Andrea, "A Computationally Efficient Motion Primitive for
Quadrocopter Trajectory Generation", IEEE T-RO 31(6):1294-1310, 2015 (written from the paper).

Each axis minimises the integral of squared jerk over a fixed duration T, from a fixed initial state
(p0, v0, a0) to an end state whose position, velocity and acceleration may each be fixed or free. The
optimal jerk is quadratic, j(t) = alpha t^2/2 + beta t + gamma, and the coefficients have closed forms
in the end-state errors (paper §III-C, eqs. 18-25)::

    dp = pf - p0 - v0 T - a0 T^2/2,   dv = vf - v0 - a0 T,   da = af - a0

A free end component adds the natural boundary condition that its costate vanishes at T: free position
gives alpha = 0, free velocity beta + alpha T = 0, free acceleration j(T) = 0.

Feasibility (paper §IV): the thrust ||a - g|| must stay in [f_min, f_max] and the body rates, bounded
by ||j|| / ||a - g||, below w_max; the test bounds both over a time section and bisects sections it
cannot decide down to a minimum length. A plane test checks that the position stays on one side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

FEASIBLE = 0
INDETERMINABLE = 1
INFEASIBLE_THRUST_HIGH = 2
INFEASIBLE_THRUST_LOW = 3
VERDICT_NAMES = ("feasible", "indeterminable", "infeasible_thrust_high", "infeasible_thrust_low")


@dataclass
class Primitives:
    """M motion primitives in 3 axes: arrays (M, 3) and durations (M,)."""

    p0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    duration: np.ndarray

    def __len__(self) -> int:
        return self.p0.shape[0]

    def _t(self, t) -> np.ndarray:
        t = np.asarray(t, float)
        return t[..., None] if t.ndim else t

    def position(self, t) -> np.ndarray:
        t = self._t(t)
        return (self.alpha / 120 * t ** 5 + self.beta / 24 * t ** 4 + self.gamma / 6 * t ** 3
                + self.a0 / 2 * t ** 2 + self.v0 * t + self.p0)

    def velocity(self, t) -> np.ndarray:
        t = self._t(t)
        return self.alpha / 24 * t ** 4 + self.beta / 6 * t ** 3 + self.gamma / 2 * t ** 2 + self.a0 * t + self.v0

    def acceleration(self, t) -> np.ndarray:
        t = self._t(t)
        return self.alpha / 6 * t ** 3 + self.beta / 2 * t ** 2 + self.gamma * t + self.a0

    def jerk(self, t) -> np.ndarray:
        t = self._t(t)
        return self.alpha / 2 * t ** 2 + self.beta * t + self.gamma

    def cost(self) -> np.ndarray:
        """(1/T) * integral of ||j||^2 over [0, T] (paper eq. 26), summed over the axes."""
        a, b, g = self.alpha, self.beta, self.gamma
        t = self.duration[:, None]
        per_axis = g ** 2 + b * g * t + b ** 2 * t ** 2 / 3 + a * g * t ** 2 / 3 + a * b * t ** 3 / 4 + a ** 2 * t ** 4 / 20
        return per_axis.sum(axis=1)


def _coefficients(dp, dv, da, t, fp, fv, fa):
    """Closed-form (alpha, beta, gamma) for every combination of fixed (True) end components."""
    t2, t3, t4, t5 = t * t, t ** 3, t ** 4, t ** 5
    cases = [
        # (fp, fv, fa): alpha, beta, gamma
        ((1, 1, 1), (720 * dp - 360 * t * dv + 60 * t2 * da) / t5,
         (-360 * t * dp + 168 * t2 * dv - 24 * t3 * da) / t5,
         (60 * t2 * dp - 24 * t3 * dv + 3 * t4 * da) / t5),
        ((1, 1, 0), (320 * dp - 120 * t * dv) / t5, (-200 * t * dp + 72 * t2 * dv) / t5,
         (40 * t2 * dp - 12 * t3 * dv) / t5),
        ((1, 0, 1), (90 * dp - 15 * t2 * da) / (2 * t5), (-90 * t * dp + 15 * t3 * da) / (2 * t5),
         (30 * t2 * dp - 3 * t4 * da) / (2 * t5)),
        ((1, 0, 0), 20 * dp / t5, -20 * dp / t4, 10 * dp / t3),
        ((0, 1, 1), 0 * dp, (-12 * dv + 6 * t * da) / t3, (6 * dv - 2 * t * da) / t2),
        ((0, 1, 0), 0 * dp, -3 * dv / t3, 3 * dv / t2),
        ((0, 0, 1), 0 * dp, 0 * dp, da / t),
        ((0, 0, 0), 0 * dp, 0 * dp, 0 * dp),
    ]
    alpha = np.zeros(np.broadcast(dp, fp, fv, fa).shape)
    beta = np.zeros_like(alpha)
    gamma = np.zeros_like(alpha)
    for (cp, cv, ca), a, b, g in cases:
        sel = (fp == bool(cp)) & (fv == bool(cv)) & (fa == bool(ca))
        if np.all(sel):
            return np.broadcast_to(a, alpha.shape).copy(), np.broadcast_to(b, alpha.shape).copy(), \
                np.broadcast_to(g, alpha.shape).copy()
        alpha = np.where(sel, a, alpha)
        beta = np.where(sel, b, beta)
        gamma = np.where(sel, g, gamma)
    return alpha, beta, gamma


def generate(p0, v0, a0, pf, vf, af, duration, fix_pos=True, fix_vel=True, fix_acc=True) -> Primitives:
    """Plan M primitives at once. State arguments broadcast to (M, 3); duration to (M,).

    fix_pos / fix_vel / fix_acc are booleans or (M, 3) masks; a free component's target is ignored.
    """
    p0, v0, a0, pf, vf, af = (np.atleast_2d(np.asarray(x, float)) for x in (p0, v0, a0, pf, vf, af))
    m = max(x.shape[0] for x in (p0, v0, a0, pf, vf, af, np.atleast_1d(duration)))
    p0, v0, a0, pf, vf, af = (np.broadcast_to(x, (m, 3)) for x in (p0, v0, a0, pf, vf, af))
    duration = np.broadcast_to(np.asarray(duration, float), (m,)).copy()
    if np.any(duration <= 0.0):
        raise ValueError("motion primitive durations must be positive")
    t = duration[:, None]
    dp = pf - p0 - v0 * t - a0 * t * t / 2
    dv = vf - v0 - a0 * t
    da = af - a0
    masks = [np.asarray(f, bool) for f in (fix_pos, fix_vel, fix_acc)]
    if all(f.ndim == 0 and bool(f) for f in masks):
        t2, t3, t4, t5 = t * t, t ** 3, t ** 4, t ** 5
        alpha = (720 * dp - 360 * t * dv + 60 * t2 * da) / t5
        beta = (-360 * t * dp + 168 * t2 * dv - 24 * t3 * da) / t5
        gamma = (60 * t2 * dp - 24 * t3 * dv + 3 * t4 * da) / t5
    else:
        alpha, beta, gamma = _coefficients(dp, dv, da, t, *masks)
    return Primitives(p0.copy(), v0.copy(), a0.copy(), alpha, beta, gamma, duration)


@numba.njit(cache=True)
def _thrust(al, be, ga, a0, t, gz):
    """Mass-normalised thrust ||a(t) - g|| of one primitive at time t."""
    f2 = 0.0
    for i in range(3):
        acc = al[i] / 6.0 * t ** 3 + be[i] / 2.0 * t ** 2 + ga[i] * t + a0[i] - (gz if i == 2 else 0.0)
        f2 += acc * acc
    return np.sqrt(f2)


@numba.njit(cache=True)
def _section(al, be, ga, a0, t1, t2, gz, fmin, fmax, wmax, min_section):
    """One step of the paper's recursive test (§IV-B) on the section [t1, t2], in its order:

    a section shorter than the minimum is indeterminable; the thrust at both ends is tested first;
    then per axis a box around the acceleration minus gravity (its extrema at the ends and where the
    jerk vanishes), one axis beyond f_max being infeasible at once; then the bounds on the thrust norm
    and the body rates (||j|| / f_min) decide: definitely infeasible, definitely feasible, or
    INDETERMINABLE (the caller bisects).
    """
    if t2 - t1 < min_section:
        return INDETERMINABLE
    f1 = _thrust(al, be, ga, a0, t1, gz)
    f2 = _thrust(al, be, ga, a0, t2, gz)
    if max(f1, f2) > fmax:
        return INFEASIBLE_THRUST_HIGH
    if min(f1, f2) < fmin:
        return INFEASIBLE_THRUST_LOW
    fmin_sq = 0.0
    fmax_sq = 0.0
    jmax_sq = 0.0
    cand = np.empty(4)
    for i in range(3):
        a, b, g = al[i], be[i], ga[i]
        # the component a_i(t) - g_i is a cubic: extrema at the section ends and where the jerk is 0
        lo = 1e300
        hi = -1e300
        nc = 2
        cand[0] = t1
        cand[1] = t2
        if abs(a) > 1e-12:
            disc = b * b - 2.0 * a * g
            if disc >= 0.0:
                sq = np.sqrt(disc)
                for r in ((-b + sq) / a, (-b - sq) / a):
                    if t1 < r < t2:
                        cand[nc] = r
                        nc += 1
        elif abs(b) > 1e-12:
            r = -g / b
            if t1 < r < t2:
                cand[nc] = r
                nc += 1
        for c in range(nc):
            tt = cand[c]
            val = a / 6.0 * tt ** 3 + b / 2.0 * tt ** 2 + g * tt + a0[i] - (gz if i == 2 else 0.0)
            lo = min(lo, val)
            hi = max(hi, val)
        if max(lo * lo, hi * hi) > fmax * fmax:  # this axis alone is beyond f_max
            return INFEASIBLE_THRUST_HIGH
        if lo * hi >= 0.0:  # no sign change: the box keeps away from zero thrust in this axis
            mn = min(abs(lo), abs(hi))
            fmin_sq += mn * mn
        mx = max(abs(lo), abs(hi))
        fmax_sq += mx * mx
        # jerk: quadratic, extremum at the ends or at its vertex
        jm = max(abs(a / 2.0 * t1 * t1 + b * t1 + g), abs(a / 2.0 * t2 * t2 + b * t2 + g))
        if abs(a) > 1e-12:
            tv = -b / a
            if t1 < tv < t2:
                jm = max(jm, abs(a / 2.0 * tv * tv + b * tv + g))
        jmax_sq += jm * jm
    if fmax_sq < fmin * fmin:
        return INFEASIBLE_THRUST_LOW
    if fmin_sq > fmax * fmax:
        return INFEASIBLE_THRUST_HIGH
    w_bound = np.sqrt(jmax_sq / fmin_sq) if fmin_sq > 1e-12 else 1e300
    if fmin_sq < fmin * fmin or fmax_sq > fmax * fmax or w_bound > wmax:
        return INDETERMINABLE
    return FEASIBLE


@numba.njit(cache=True)
def _input_feasibility(alpha, beta, gamma, a0, duration, gz, fmin, fmax, wmax, min_section, out):
    """The recursion, depth first and left before right: an undecided section is split in halves; the
    first half that is not feasible decides the verdict (infeasible, or indeterminable when it is
    undecided at the minimum length), else the second half is tested."""
    stack = np.empty((128, 2))
    for m in range(alpha.shape[0]):
        stack[0, 0] = 0.0
        stack[0, 1] = duration[m]
        top = 1
        verdict = FEASIBLE
        while top > 0:
            top -= 1
            t1 = stack[top, 0]
            t2 = stack[top, 1]
            r = _section(alpha[m], beta[m], gamma[m], a0[m], t1, t2, gz, fmin, fmax, wmax, min_section)
            if r == FEASIBLE:
                continue
            if r != INDETERMINABLE or t2 - t1 < min_section or top + 2 > stack.shape[0]:
                verdict = r
                break  # the first section that is not feasible ends the test
            half = 0.5 * (t1 + t2)
            stack[top, 0] = half  # the second half, tested after the first
            stack[top, 1] = t2
            stack[top + 1, 0] = t1
            stack[top + 1, 1] = half
            top += 2
        out[m] = verdict


def input_feasibility(prims: Primitives, f_min: float = 5.0, f_max: float = 25.0, w_max: float = 20.0,
                      min_section: float = 0.02, gravity: float = 9.80665) -> np.ndarray:
    """(M,) verdicts: FEASIBLE, INDETERMINABLE, INFEASIBLE_THRUST_HIGH or INFEASIBLE_THRUST_LOW.

    f_min, f_max are mass-normalised thrust bounds [m/s^2], w_max the body-rate bound [rad/s]; the
    defaults are the limits the seed used with the paper's reference code (5, 25, 20, 0.02).
    """
    out = np.empty(len(prims), dtype=np.int64)
    _input_feasibility(np.ascontiguousarray(prims.alpha), np.ascontiguousarray(prims.beta),
                       np.ascontiguousarray(prims.gamma), np.ascontiguousarray(prims.a0), prims.duration,
                       -gravity, f_min, f_max, w_max, min_section, out)
    return out


@numba.njit(cache=True)
def _plane_feasibility(alpha, beta, gamma, a0, v0, p0, duration, point, normal, tol, out):
    for m in range(alpha.shape[0]):
        ca = 0.0
        cb = 0.0
        cg = 0.0
        c_a0 = 0.0
        c_v0 = 0.0
        c_p0 = 0.0
        for i in range(3):
            ca += normal[i] * alpha[m, i]
            cb += normal[i] * beta[m, i]
            cg += normal[i] * gamma[m, i]
            c_a0 += normal[i] * a0[m, i]
            c_v0 += normal[i] * v0[m, i]
            c_p0 += normal[i] * (p0[m, i] - point[i])
        tf = duration[m]

        def dist(t):
            return ca / 120 * t ** 5 + cb / 24 * t ** 4 + cg / 6 * t ** 3 + c_a0 / 2 * t ** 2 + c_v0 * t + c_p0

        worst = min(dist(0.0), dist(tf))
        # extrema of the distance: real roots of its derivative (a quartic) inside (0, T)
        coeffs = np.array([ca / 24, cb / 6, cg / 2, c_a0, c_v0])
        first = 0
        while first < 5 and abs(coeffs[first]) < 1e-14:
            first += 1
        if first < 4:
            roots = np.roots(coeffs[first:].astype(np.complex128))
            for r in roots:
                if abs(r.imag) < 1e-9 and 0.0 < r.real < tf:
                    worst = min(worst, dist(r.real))
        out[m] = worst >= -tol


def plane_feasibility(prims: Primitives, point, normal, tol: float = 1e-9) -> np.ndarray:
    """(M,) True where the position stays on the side of the plane its normal points to."""
    normal = np.asarray(normal, float)
    normal = normal / np.linalg.norm(normal)
    out = np.empty(len(prims), dtype=np.bool_)
    _plane_feasibility(np.ascontiguousarray(prims.alpha), np.ascontiguousarray(prims.beta),
                       np.ascontiguousarray(prims.gamma), np.ascontiguousarray(prims.a0),
                       np.ascontiguousarray(prims.v0), np.ascontiguousarray(prims.p0), prims.duration,
                       np.asarray(point, float), normal, tol, out)
    return out


def rest_to_rest_duration(distance: np.ndarray, v_max: float, a_max: float, t_min: float = 1.0) -> np.ndarray:
    """Shortest duration of a rest-to-rest primitive whose peak speed and acceleration stay within limits.

    For the rest-to-rest minimum-jerk profile the peak speed is 1.875 d/T and the peak acceleration
    10/sqrt(3) d/T^2 (from p(s) = d (10 s^3 - 15 s^4 + 6 s^5)).
    """
    d = np.asarray(distance, float)
    return np.maximum.reduce([1.875 * d / v_max, np.sqrt(10.0 / np.sqrt(3.0) * d / a_max), np.full_like(d, t_min)])
