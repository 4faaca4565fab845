"""Tests of the proxemic metric (SPEC §8, thesis eq. 5.9) and its ASFM variant (thesis 3.4.6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from nasfm.world.metric import (
    AsfmMetricParams,
    MetricParams,
    asfm_score,
    ball_intersection_volume,
    ball_volume,
    episode_score,
    lens_volume,
    proxemic_at,
    proxemic_score,
)

ORIGIN = np.zeros(3)


def _on_x(d: float) -> np.ndarray:
    return np.array([d, 0.0, 0.0])


def _unit_ball_grid(n: int, rng: np.random.Generator) -> np.ndarray:
    """(m, 3) a randomly shifted n^3 lattice on [-1, 1]^3, kept inside the unit ball.

    A shifted lattice is an unbiased, low-variance Monte Carlo rule for volume fractions.
    """
    t = (np.arange(n) + rng.uniform()) * (2.0 / n) - 1.0
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    return g[np.einsum("ij,ij->i", g, g) <= 1.0]


def _random_offsets(rng: np.random.Generator, n: int, r_max: float) -> np.ndarray:
    """(n, 3) random directions, distances uniform in [0, r_max] m."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * rng.uniform(0.0, r_max, size=(n, 1))


# ---------------------------------------------------------------- ball_intersection_volume


def test_the_scalar_kernels_equal_the_array_functions():
    """lens_volume / proxemic_at (numba, one value) against the checked array versions, over
    every case: disjoint, tangent, contained, lens, and distances on the zone radii."""
    rng = np.random.default_rng(5)
    p = MetricParams()
    d = np.concatenate([rng.uniform(0, 4, 400), [0.0, p.d_c, p.d_b, p.d_a, p.d_c + p.d_r,
                                                p.d_b - p.d_r, p.d_a + p.d_r, 1e-12]])  # fmt: skip
    r1, r2 = rng.uniform(0, 2, d.size), rng.uniform(0, 2, d.size)
    lens = np.array([lens_volume(a, b, c) for a, b, c in zip(d, r1, r2, strict=True)])
    np.testing.assert_allclose(lens, ball_intersection_volume(d, r1, r2), rtol=1e-12, atol=1e-15)
    score = np.array([proxemic_at(x, p.d_c, p.d_b, p.d_a, p.d_r) for x in d])
    np.testing.assert_allclose(score, proxemic_score(ORIGIN, d[:, None] * [[1, 0, 0]], p),
                               rtol=1e-12, atol=1e-15)  # fmt: skip
    assert {0.0, 1.0} <= set(np.round(score, 12)) and 0.5 in np.round(score, 12)


def test_identical_balls_give_the_ball_volume():
    assert ball_intersection_volume(0.0, 1.3, 1.3) == pytest.approx(4 / 3 * math.pi * 1.3**3)


def test_tangent_and_disjoint_balls_give_zero():
    assert ball_intersection_volume(3.0, 1.0, 2.0) == 0.0  # externally tangent
    assert ball_intersection_volume(10.0, 1.0, 2.0) == 0.0


def test_ball_inside_another_gives_the_smaller_volume():
    small = 4 / 3 * math.pi * 0.5**3
    assert ball_intersection_volume(0.3, 2.0, 0.5) == pytest.approx(small)
    assert ball_intersection_volume(1.5, 0.5, 2.0) == pytest.approx(small)  # internally tangent


def test_lens_equal_unit_balls_one_apart():
    # Two caps of height 1/2: 2 * pi (1/2)^2 (3 - 1/2) / 3 = 5 pi / 12.
    assert ball_intersection_volume(1.0, 1.0, 1.0) == pytest.approx(5 * math.pi / 12)


def test_lens_unequal_balls_by_caps():
    # r1 = 2 at 0, r2 = 1 at 2: radical plane x = (d^2 - r2^2 + r1^2) / (2 d) = 7/4.
    # Cap of ball 1: h = 1/4, pi h^2 (3 r1 - h) / 3 = 23 pi / 192.
    # Cap of ball 2: h = 3/4, pi h^2 (3 r2 - h) / 3 = 81 pi / 192. Sum: 104 pi / 192 = 13 pi / 24.
    assert ball_intersection_volume(2.0, 2.0, 1.0) == pytest.approx(13 * math.pi / 24)
    assert ball_intersection_volume(2.0, 1.0, 2.0) == pytest.approx(13 * math.pi / 24)


def test_lens_is_continuous_at_both_tangencies():
    eps = 1e-9
    assert ball_intersection_volume(3.0 - eps, 1.0, 2.0) == pytest.approx(0.0, abs=1e-12)
    small = 4 / 3 * math.pi
    assert ball_intersection_volume(1.0 + eps, 2.0, 1.0) == pytest.approx(small, abs=1e-7)


def test_volume_decreases_with_distance_and_broadcasts():
    d = np.linspace(0.0, 4.0, 401)
    v = ball_intersection_volume(d[:, None], np.array([[0.5, 1.0, 2.5]]), 1.0)
    assert v.shape == (401, 3)
    assert v.dtype == np.float64
    assert np.all(np.diff(v, axis=0) <= 1e-15)


def test_volume_rejects_negative_radii():
    with pytest.raises(ValueError, match="r2"):
        ball_intersection_volume(1.0, 1.0, -0.1)


# ---------------------------------------------------------------- proxemic_score


def test_drone_wholly_in_b_scores_one():
    assert proxemic_score(ORIGIN, _on_x(1.2)) == 1.0  # 0.85 .. 1.55 m, inside 0.81 .. 1.6


def test_drone_wholly_in_a_scores_half():
    assert proxemic_score(ORIGIN, _on_x(2.3)) == 0.5  # 1.95 .. 2.65 m, inside 1.6 .. 3.1


def test_drone_beyond_a_scores_zero():
    assert proxemic_score(ORIGIN, _on_x(3.1 + 0.35 + 1e-9)) == 0.0
    assert proxemic_score(ORIGIN, _on_x(50.0)) == 0.0


def test_drone_on_the_companion_scores_zero():
    assert proxemic_score(ORIGIN, ORIGIN) == 0.0
    assert proxemic_score(ORIGIN, _on_x(0.3)) == 0.0  # wholly inside C (0.65 < 0.81)


def test_score_depends_only_on_the_offset():
    c = np.array([4.0, -2.0, 1.2])
    off = np.array([0.9, 0.8, 0.5])
    assert proxemic_score(c, c + off) == pytest.approx(proxemic_score(ORIGIN, off), abs=1e-15)


def test_matches_monte_carlo_on_random_configurations():
    rng = np.random.default_rng(20240601)
    p = MetricParams()
    nodes = p.d_r * _unit_ball_grid(100, rng)  # ~5.2e5 points in R
    # Every drone straddles a zone boundary, where the lens formula is exercised.
    dist = rng.choice([p.d_c, p.d_b, p.d_a], size=20) + rng.uniform(-p.d_r, p.d_r, size=20)
    offsets = _random_offsets(rng, 20, 1.0)
    offsets *= (dist / np.linalg.norm(offsets, axis=1))[:, None]
    exact = proxemic_score(ORIGIN, offsets)
    assert np.all((exact > 0.0) & (exact < 1.0) & (exact != 0.5))
    for off, rho in zip(offsets, exact, strict=True):
        u = nodes + off
        r = np.sqrt(np.einsum("ij,ij->i", u, u))
        in_b = (r >= p.d_c) & (r < p.d_b)
        in_a = (r >= p.d_b) & (r < p.d_a)
        mc = in_b.mean() + 0.5 * in_a.mean()
        assert rho == pytest.approx(mc, abs=1e-3), off


def test_score_stays_in_unit_interval():
    rng = np.random.default_rng(7)
    rho = proxemic_score(ORIGIN, _random_offsets(rng, 100_000, 4.0))
    assert rho.shape == (100_000,)
    assert np.all((rho >= 0.0) & (rho <= 1.0))
    assert rho.max() == 1.0  # some points are wholly in B


def test_broadcasting_matches_elementwise():
    rng = np.random.default_rng(3)
    centres = rng.uniform(-2, 2, size=(4, 1, 3))
    drones = rng.uniform(-2, 2, size=(1, 6, 3))
    rho = proxemic_score(centres, drones)
    assert rho.shape == (4, 6)
    for i in range(4):
        for j in range(6):
            assert rho[i, j] == proxemic_score(centres[i, 0], drones[0, j])
    assert proxemic_score(ORIGIN, drones[0]).shape == (6,)
    assert np.ndim(proxemic_score(ORIGIN, _on_x(1.0))) == 0


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        proxemic_score(np.zeros(2), np.zeros(2))


def test_params_override_changes_the_score():
    assert proxemic_score(ORIGIN, _on_x(2.3), MetricParams(d_b=2.8)) == 1.0
    assert proxemic_score(ORIGIN, _on_x(1.2), MetricParams(d_c=1.0)) < 1.0
    assert proxemic_score(ORIGIN, _on_x(1.2), MetricParams(d_r=0.01)) == 1.0


def test_params_defaults_are_the_thesis_values():
    p = MetricParams()
    assert (p.d_c, p.d_b, p.d_a, p.d_r) == (0.81, 1.6, 3.1, 0.35)
    assert p.drone_volume == pytest.approx(4 / 3 * math.pi * 0.35**3)


@pytest.mark.parametrize("kw", [{"d_c": 1.6}, {"d_c": 2.0}, {"d_b": 3.1}, {"d_a": 1.0}])
def test_params_refuse_wrong_order(kw):
    with pytest.raises(ValidationError, match="d_c < d_b < d_a"):
        MetricParams(**kw)


def test_params_refuse_nonpositive_extra_and_mutation():
    with pytest.raises(ValidationError):
        MetricParams(d_r=0.0)
    with pytest.raises(ValidationError):
        MetricParams(d_e=1.0)
    p = MetricParams()
    with pytest.raises(ValidationError):
        p.d_b = 2.0


def test_episode_score_is_the_mean():
    assert episode_score(np.array([1.0, 0.5, 0.0, 0.5])) == 0.5
    with pytest.raises(ValueError):
        episode_score(np.array([]))


# ---------------------------------------------------------------- asfm_score
# Companion at the origin, heading +x. With the defaults (lam = xi = 0.25, h = 1.8 m) the
# personal space reaches psi = 1 * (1.8 + 0.25) = 2.05 m ahead and 0.25 * (1.8 + 0.0625) = 0.47 m
# behind; B reaches 3 psi (6.15 m ahead, 1.40 m behind), A 3 m.

HEADING = np.array([1.0, 0.0])


def test_asfm_ahead_is_field_of_view():
    # 2.15 .. 2.85 m ahead: outside C (psi <= 2.05), well inside 3 psi.
    assert asfm_score(ORIGIN, _on_x(2.5), HEADING) == 1.0
    assert proxemic_score(ORIGIN, _on_x(2.5)) == 0.5  # the isotropic metric calls it A


def test_asfm_behind_is_social_space():
    # 1.95 .. 2.65 m behind: beyond 3 psi (<= 1.40 m), inside 3 m.
    assert asfm_score(ORIGIN, _on_x(-2.3), HEADING) == 0.5
    assert asfm_score(ORIGIN, _on_x(-3.5), HEADING) == 0.0


def test_asfm_straight_above_is_social_space():
    # Within 10 degrees of the vertical cos(theta) <= 0.17, so 3 psi <= 1.1 m < 1.65 m.
    assert asfm_score(ORIGIN, np.array([0.0, 0.0, 2.0]), HEADING) == 0.5


def test_asfm_inside_personal_space_scores_zero():
    assert asfm_score(ORIGIN, _on_x(1.0), HEADING) == 0.0


def test_asfm_heading_length_and_dimension_do_not_matter():
    x = np.array([1.1, 1.7, 0.4])
    ref = asfm_score(ORIGIN, x, HEADING)
    assert asfm_score(ORIGIN, x, 3.7 * HEADING) == ref
    assert asfm_score(ORIGIN, x, np.array([1.0, 0.0, 0.0])) == ref


def test_asfm_without_anisotropy_ignores_heading():
    p = AsfmMetricParams(lam=1.0)
    x = np.array([1.4, 0.9, -0.3])
    assert asfm_score(ORIGIN, x, HEADING, p) == asfm_score(ORIGIN, x, -HEADING, p)
    assert np.isfinite(asfm_score(ORIGIN, x, np.zeros(2)))


def test_asfm_matches_a_fine_reference():
    rng = np.random.default_rng(11)
    p = AsfmMetricParams()
    nodes = p.d_r * _unit_ball_grid(100, rng)
    offsets = _random_offsets(rng, 6, 3.4)
    headings = rng.normal(size=(6, 2))
    got = asfm_score(ORIGIN, offsets, headings)
    for off, e2, rho in zip(offsets, headings, got, strict=True):
        u = nodes + off
        e = np.append(e2, 0.0) / np.linalg.norm(e2)
        r = np.linalg.norm(u, axis=1)
        omega = p.lam + (1 - p.lam) * (1 + u @ e / r) / 2  # eq. 3.27-3.28
        psi = omega * np.hypot(u[:, 0], u[:, 1]) / r * (p.h + p.xi * omega)  # eq. 3.26
        in_b = (r >= psi) & (r < 3 * psi)
        in_a = (r >= 3 * psi) & (r < 3.0)
        assert rho == pytest.approx(in_b.mean() + 0.5 * in_a.mean(), abs=5e-3), off


def test_asfm_other_persons_personal_space_scores_zero():
    x = _on_x(2.5)
    # Someone 0.6 m to the side of the drone, facing it: the drone is 0.25 .. 0.95 m from them,
    # within 36 degrees of their heading and of the horizontal, where their psi >= 1.5 m.
    others = (x + np.array([0.0, 0.6, 0.0]))[None, :]
    facing = np.array([[0.0, -1.0]])
    assert asfm_score(ORIGIN, x, HEADING, others_centre=others, others_heading=facing) == 0
    far = np.array([[20.0, 0.0, 0.0]])
    assert asfm_score(ORIGIN, x, HEADING, others_centre=far, others_heading=HEADING[None]) == 1
    with pytest.raises(ValueError, match="both"):
        asfm_score(ORIGIN, x, HEADING, others_centre=far)


def test_asfm_shapes_and_range():
    rng = np.random.default_rng(5)
    drones = _random_offsets(rng, 60, 4.0).reshape(3, 20, 3)
    heading = rng.normal(size=(3, 1, 2))
    rho = asfm_score(ORIGIN, drones, heading)
    assert rho.shape == (3, 20)
    assert np.all((rho >= 0.0) & (rho <= 1.0))
    assert rho[1, 4] == asfm_score(ORIGIN, drones[1, 4], heading[1, 0])


def test_asfm_params_validate():
    with pytest.raises(ValidationError):
        AsfmMetricParams(lam=1.5)
    with pytest.raises(ValidationError):
        AsfmMetricParams(n_grid=2)
    assert AsfmMetricParams().psi(np.array(1.0), np.array(1.0)) == pytest.approx(2.05)
    assert float(ball_volume(1.0)) == pytest.approx(4 / 3 * math.pi)
