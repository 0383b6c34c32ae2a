"""Mueller motion primitives: end conditions, optimality conditions, feasibility against dense sampling."""

import itertools

import numpy as np
import pytest

from zuav.models import planner

RNG = np.random.default_rng(11)


def random_problem(m, seed=None):
    rng = RNG if seed is None else np.random.default_rng(seed)
    return [rng.normal(size=(m, 3)) * s for s in (5, 2, 2, 5, 2, 2)] + [rng.uniform(0.5, 4.0, m)]


@pytest.mark.parametrize("fix_pos,fix_vel,fix_acc", list(itertools.product([True, False], repeat=3)))
def test_end_conditions_and_natural_boundary_conditions(fix_pos, fix_vel, fix_acc):
    p0, v0, a0, pf, vf, af, t = random_problem(500)
    prim = planner.generate(p0, v0, a0, pf, vf, af, t, fix_pos, fix_vel, fix_acc)
    assert np.abs(prim.position(0.0 * t) - p0).max() < 1e-12
    assert np.abs(prim.velocity(0.0 * t) - v0).max() < 1e-12
    assert np.abs(prim.acceleration(0.0 * t) - a0).max() < 1e-12
    # fixed components are met to 1e-9; free ones satisfy the costate condition of the paper
    if fix_pos:
        assert np.abs(prim.position(t) - pf).max() < 1e-9
    else:
        assert np.abs(prim.alpha).max() < 1e-9
    if fix_vel:
        assert np.abs(prim.velocity(t) - vf).max() < 1e-9
    else:
        assert np.abs(prim.beta + prim.alpha * t[:, None]).max() < 1e-9
    if fix_acc:
        assert np.abs(prim.acceleration(t) - af).max() < 1e-9
    else:
        assert np.abs(prim.jerk(t)).max() < 1e-9


def test_free_end_state_costs_no_more_than_fixed():
    p0, v0, a0, pf, vf, af, t = random_problem(200)
    fixed = planner.generate(p0, v0, a0, pf, vf, af, t).cost()
    free_acc = planner.generate(p0, v0, a0, pf, vf, af, t, True, True, False).cost()
    assert np.all(free_acc <= fixed + 1e-9)


def test_cost_formula_matches_numerical_integral():
    p0, v0, a0, pf, vf, af, t = random_problem(20)
    prim = planner.generate(p0, v0, a0, pf, vf, af, t)
    s = np.linspace(0.0, 1.0, 20001)
    for i in range(20):
        jerk = prim.alpha[i] / 2 * (s[:, None] * t[i]) ** 2 + prim.beta[i] * s[:, None] * t[i] + prim.gamma[i]
        integral = np.trapezoid((jerk ** 2).sum(axis=1), s * t[i]) / t[i]
        assert prim.cost()[i] == pytest.approx(integral, rel=1e-6)


def dense_check(prim, i, fmin, fmax, wmax, samples=4001):
    tt = np.linspace(0.0, prim.duration[i], samples)
    al, be, ga, a0 = prim.alpha[i], prim.beta[i], prim.gamma[i], prim.a0[i]
    acc = al / 6 * tt[:, None] ** 3 + be / 2 * tt[:, None] ** 2 + ga * tt[:, None] + a0
    jerk = al / 2 * tt[:, None] ** 2 + be * tt[:, None] + ga
    thrust = np.linalg.norm(acc + [0, 0, 9.80665], axis=1)
    rate = np.linalg.norm(jerk, axis=1) / thrust
    return thrust.min(), thrust.max(), rate.max()


def test_input_feasibility_verdict_agrees_with_dense_sampling():
    p0, v0, a0, pf, vf, af, t = random_problem(3000)
    prim = planner.generate(p0, v0 * 0.5, a0 * 0.5, pf, vf * 0.5, af * 0.5, t)
    fmin, fmax, wmax = 5.0, 25.0, 20.0
    verdict = planner.input_feasibility(prim, fmin, fmax, wmax)
    counts = np.bincount(verdict, minlength=4)
    assert counts[planner.FEASIBLE] > 100 and counts[planner.INFEASIBLE_THRUST_HIGH] + counts[planner.INFEASIBLE_THRUST_LOW] > 100
    for i in range(len(prim)):
        lo, hi, w = dense_check(prim, i, fmin, fmax, wmax)
        if verdict[i] == planner.FEASIBLE:
            assert lo >= fmin - 1e-9 and hi <= fmax + 1e-9 and w <= wmax + 1e-9
        elif verdict[i] == planner.INFEASIBLE_THRUST_HIGH:
            assert hi > fmax
        elif verdict[i] == planner.INFEASIBLE_THRUST_LOW:
            assert lo < fmin


def test_plane_test_agrees_with_dense_sampling_and_accepts_a_start_on_the_floor():
    p0, v0, a0, pf, vf, af, t = random_problem(2000)
    p0[:, 2] = np.abs(p0[:, 2])
    pf[:, 2] = np.abs(pf[:, 2])
    prim = planner.generate(p0, v0, a0, pf, vf, af, t)
    ok = planner.plane_feasibility(prim, [0, 0, 0], [0, 0, 1])
    assert 0 < ok.sum() < len(ok)
    s = np.linspace(0, 1, 4001)
    for i in range(len(prim)):
        tt = s * t[i]
        zz = (prim.alpha[i, 2] / 120 * tt ** 5 + prim.beta[i, 2] / 24 * tt ** 4 + prim.gamma[i, 2] / 6 * tt ** 3
              + prim.a0[i, 2] / 2 * tt ** 2 + prim.v0[i, 2] * tt + prim.p0[i, 2])
        assert ok[i] == (zz.min() >= -1e-6) or abs(zz.min()) < 1e-6
    # the seed's floor check always failed because a takeoff starts at z = 0; this one must not
    takeoff = planner.generate([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 10], [0, 0, 0], [0, 0, 0], 5.0)
    assert planner.plane_feasibility(takeoff, [0, 0, 0], [0, 0, 1])[0]
    assert planner.input_feasibility(takeoff)[0] == planner.FEASIBLE


def test_rest_to_rest_duration_respects_speed_and_acceleration_limits():
    d = np.array([1.0, 10.0, 100.0])
    t = planner.rest_to_rest_duration(d, v_max=5.0, a_max=3.0, t_min=0.1)
    prim = planner.generate(np.zeros((3, 3)), 0, 0, np.stack([d, 0 * d, 0 * d], 1), 0, 0, t)
    tt = np.linspace(0, 1, 2001)
    for i in range(3):
        ts = tt * t[i]
        vel = prim.alpha[i, 0] / 24 * ts ** 4 + prim.beta[i, 0] / 6 * ts ** 3 + prim.gamma[i, 0] / 2 * ts ** 2
        acc = prim.alpha[i, 0] / 6 * ts ** 3 + prim.beta[i, 0] / 2 * ts ** 2 + prim.gamma[i, 0] * ts
        assert vel.max() <= 5.0 + 1e-9 and np.abs(acc).max() <= 3.0 + 1e-9
        assert max(vel.max() / 5.0, np.abs(acc).max() / 3.0) > 0.99  # and is the shortest such duration


def test_non_positive_duration_is_an_error():
    with pytest.raises(ValueError, match="positive"):
        planner.generate([0, 0, 0], 0, 0, [1, 0, 0], 0, 0, 0.0)


def _reference_recursion(prim, i, fmin, fmax, wmax, min_section, g=9.80665):
    """Mueller et al. §IV-B written out independently and recursively (the test's oracle): extrema found
    by numpy's polynomial roots rather than the kernel's closed forms."""
    al, be, ga, a0 = prim.alpha[i], prim.beta[i], prim.gamma[i], prim.a0[i]
    grav = np.array([0.0, 0.0, -g])

    def acc(t):
        return al / 6 * t ** 3 + be / 2 * t ** 2 + ga * t + a0

    def thrust(t):
        return np.linalg.norm(acc(t) - grav)

    def section(t1, t2):
        if t2 - t1 < min_section:
            return planner.INDETERMINABLE
        if max(thrust(t1), thrust(t2)) > fmax:
            return planner.INFEASIBLE_THRUST_HIGH
        if min(thrust(t1), thrust(t2)) < fmin:
            return planner.INFEASIBLE_THRUST_LOW
        fmin_sq = fmax_sq = jmax_sq = 0.0
        for k in range(3):
            ts = [t1, t2] + [r.real for r in np.roots([al[k] / 2, be[k], ga[k]]) if abs(r.imag) < 1e-12
                             and t1 < r.real < t2] if abs(al[k]) > 1e-12 or abs(be[k]) > 1e-12 else [t1, t2]
            vals = [acc(t)[k] - grav[k] for t in ts]
            v1, v2 = min(vals), max(vals)
            if max(v1 * v1, v2 * v2) > fmax * fmax:
                return planner.INFEASIBLE_THRUST_HIGH
            if v1 * v2 >= 0:
                fmin_sq += min(abs(v1), abs(v2)) ** 2
            fmax_sq += max(abs(v1), abs(v2)) ** 2
            jt = [t1, t2] + ([-be[k] / al[k]] if abs(al[k]) > 1e-12 and t1 < -be[k] / al[k] < t2 else [])
            jmax_sq += max((al[k] / 2 * t * t + be[k] * t + ga[k]) ** 2 for t in jt)
        if fmax_sq < fmin * fmin:
            return planner.INFEASIBLE_THRUST_LOW
        if fmin_sq > fmax * fmax:
            return planner.INFEASIBLE_THRUST_HIGH
        w = np.sqrt(jmax_sq / fmin_sq) if fmin_sq > 1e-12 else np.inf
        if fmin_sq < fmin * fmin or fmax_sq > fmax * fmax or w > wmax:
            half = (t1 + t2) / 2
            first = section(t1, half)
            return section(half, t2) if first == planner.FEASIBLE else first
        return planner.FEASIBLE

    return section(0.0, prim.duration[i])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_input_feasibility_is_the_papers_recursion_in_every_detail(seed):
    """Issue #6: end-point thrust first, an axis beyond f_max at once, the minimum section on entry, and
    the verdict of the first section that is not feasible: identical verdicts on random primitives."""
    p0, v0, a0, pf, vf, af, t = random_problem(1500, seed=seed)
    prim = planner.generate(p0, v0 * 0.5, a0 * 0.5, pf, vf * 0.5, af * 0.5, t)
    args = (5.0, 25.0, 20.0, 0.02)
    got = planner.input_feasibility(prim, *args)
    want = np.array([_reference_recursion(prim, i, *args) for i in range(len(prim))])
    assert np.bincount(want, minlength=4)[planner.INDETERMINABLE] > 0  # the cases that used to differ occur
    assert np.array_equal(got, want), np.flatnonzero(got != want)[:10]
