"""Velocity-projection shield (docs/design.md §7): D = 0.16 + 0.12‖v⁰‖, q_max = 1.8·max(0, l − D).

Sector index = layer * 72 + azimuth sector; the middle layer (pitch 0) starts at 144.
Some cases use an 8-sector, one-layer geometry whose directions are exact multiples of
45° so the hand arithmetic stays short.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from companion.core.lidar import sector_directions
from companion.core.shield import Shield, closing_ranges
from companion.core.spec import LidarGeometry, ShieldParams

MID0 = 2 * 72  # middle layer, sector 0 (azimuth 5/3 deg)
RING8 = LidarGeometry(layer_pitch_deg=(0.0,), rays_per_layer=8, sectors_per_layer=8)
SHIELD = Shield()
DIRS = sector_directions()
EPS = 1e-12  # companion.core.shield.CORRECTION_EPS: an excess this small is rounding, not a correction


def open_ranges() -> np.ndarray:
    return np.full((5, 72), 5.0)


def reference_shield(
    v0: np.ndarray, ranges: np.ndarray, dirs: np.ndarray
) -> tuple[np.ndarray, float, int, int, int]:
    """docs/design.md §7 written as the plain loop over every sector, for comparison: nearest sector
    first, equal ranges in index order.

    Like the core, an excess of at most ``EPS`` (1e-12 m/s) is not a correction: without
    that, a candidate of ~1e-10 m/s over ranges all below D is projected out sector after
    sector with corrections of ~1e-12, which the core ignores and this loop would sum
    (hypothesis found totals 4e-12 apart). Also returns how many decisions were marginal
    (q within 1e-12 of q_max + EPS), where a different dot-product summation order may
    legitimately decide the other way.
    """
    v = np.array(v0, dtype=np.float64)
    d = 0.16 + 0.12 * math.sqrt(float(v @ v))
    q_max = 1.8 * np.maximum(0.0, ranges.reshape(-1) - d)
    total, count, last, marginal = 0.0, 0, -1, 0
    flat = ranges.reshape(-1)
    for i in sorted(range(dirs.shape[0]), key=lambda k: (flat[k], k)):
        q = float(dirs[i] @ v)
        if abs(q - (q_max[i] + EPS)) < 1e-12:
            marginal += 1
        if q > 0.0 and q > q_max[i] + EPS:
            v = v - (q - q_max[i]) * dirs[i]
            total += abs(q - q_max[i])
            count += 1
            last = i
    return v, total, count, last, marginal


# ---------------------------------------------------------------- threshold and bounds


def test_threshold_and_bounds() -> None:
    # ‖(0.3, 0.4, 0)‖ = 0.5 -> D = 0.16 + 0.12 * 0.5 = 0.22
    v = np.array([0.3, 0.4, 0.0])
    assert SHIELD.threshold_m(v) == pytest.approx(0.22, abs=1e-15)
    l = open_ranges()
    l[0, 0], l[0, 1], l[0, 2] = 0.1, 0.22, 0.5
    q_max = SHIELD.bounds_m_s(l, v)
    assert q_max.shape == (360,)
    # 1.8 * max(0, l - 0.22): 0.1 -> 0, 0.22 -> 0, 0.5 -> 1.8 * 0.28 = 0.504, 5 -> 8.604
    np.testing.assert_allclose(q_max[:4], [0.0, 0.0, 0.504, 8.604], atol=1e-12)


# ---------------------------------------------------------------- hand-worked cases


def test_one_close_sector_ahead_velocity_along_its_centre() -> None:
    # v0 = 0.5 n (n = middle layer sector 0): ‖v0‖ = 0.5, D = 0.16 + 0.06 = 0.22
    # l = 0.4 -> q_max = 1.8 * (0.4 - 0.22) = 0.324; q = 0.5 -> excess 0.176
    # v = 0.5 n - 0.176 n = 0.324 n; M_sh = 0.176
    n = DIRS[MID0]
    l = open_ranges()
    l[2, 0] = 0.4
    res = SHIELD.apply(0.5 * n, l)
    np.testing.assert_allclose(res.velocity_m_s, 0.324 * n, atol=1e-12)
    assert res.correction_m_s == pytest.approx(0.176, abs=1e-12)
    assert res.sectors == 1
    assert res.last_sector == MID0


def test_one_close_sector_ahead_velocity_forward() -> None:
    # v0 = (0.5, 0, 0); n = (cos 5/3°, sin 5/3°, 0) = (0.9995770, 0.0290847, 0); D = 0.22
    # l = 0.4: q_max = 0.324; q = 0.5 * 0.9995770 = 0.4997885; excess = 0.1757885
    # v = (0.5 - 0.1757885 * 0.9995770, -0.1757885 * 0.0290847, 0) = (0.3242859, -0.0051128, 0)
    l = open_ranges()
    l[2, 0] = 0.4
    res = SHIELD.apply(np.array([0.5, 0.0, 0.0]), l)
    np.testing.assert_allclose(res.velocity_m_s, [0.3242859, -0.0051128, 0.0], atol=1e-7)
    assert res.correction_m_s == pytest.approx(0.1757885, abs=1e-7)
    assert res.sectors == 1 and res.last_sector == MID0
    # the approach speed toward that sector is now exactly its bound
    assert float(res.velocity_m_s @ DIRS[MID0]) == pytest.approx(0.324, abs=1e-12)


def test_inside_threshold_removes_the_whole_approach_component() -> None:
    # l = 0.1 < D = 0.16 + 0.12 * 0.5 = 0.22 -> q_max = 0: v keeps only its part orthogonal to n
    n = DIRS[MID0]
    m = np.array([-n[1], n[0], 0.0])  # orthogonal to n, in the horizontal plane
    v0 = 0.4 * n + 0.3 * m  # ‖v0‖ = 0.5
    l = open_ranges()
    l[2, 0] = 0.1
    res = SHIELD.apply(v0, l)
    np.testing.assert_allclose(res.velocity_m_s, 0.3 * m, atol=1e-12)
    assert res.correction_m_s == pytest.approx(0.4, abs=1e-12)


def test_all_ranges_max_gives_no_correction() -> None:
    # D ≤ 0.16 + 0.12 * 0.6 = 0.232 -> q_max ≥ 1.8 * 4.768 = 8.58 ≫ 0.6
    v0 = np.array([0.42, -0.42, 0.1])
    res = SHIELD.apply(v0, open_ranges())
    np.testing.assert_array_equal(res.velocity_m_s, v0)
    assert res.correction_m_s == 0.0 and res.sectors == 0 and res.last_sector == -1


def test_moving_away_from_a_close_obstacle_is_untouched() -> None:
    l = open_ranges()
    l[:, 0] = 0.06  # obstacle just ahead on every layer
    v0 = np.array([-0.5, 0.0, 0.0])  # backing away: q < 0 for every near sector
    res = SHIELD.apply(v0, l)
    np.testing.assert_array_equal(res.velocity_m_s, v0)
    assert res.sectors == 0 and res.correction_m_s == 0.0


def test_zero_velocity_is_untouched_even_at_min_range() -> None:
    res = SHIELD.apply(np.zeros(3), np.full((5, 72), 0.05))
    np.testing.assert_array_equal(res.velocity_m_s, np.zeros(3))
    assert res.sectors == 0


def test_sequential_order_second_sector_sees_corrected_velocity() -> None:
    # RING8: n0 = (1, 0, 0), n1 = (1, 1, 0)/√2. v0 = (0.5, 0.5, 0), ‖v0‖ = 0.707107
    # D = 0.16 + 0.12 * 0.707107 = 0.244853
    # sector 0, l = 0.3: q_max0 = 1.8 * 0.055147 = 0.099265; q0 = 0.5; excess 0.400735
    #   -> v1 = (0.099265, 0.5, 0)
    # sector 1, l = 0.4: q_max1 = 1.8 * 0.155147 = 0.279265; q1 = 0.599265/√2 = 0.423744
    #   excess 0.144479 -> v2 = v1 - 0.144479 * (0.707107, 0.707107, 0) = (-0.002897, 0.397838, 0)
    # M_sh = 0.400735 + 0.144479 = 0.545214
    # (had sector 1 seen v0, q1 = 0.707107 and the excess would be 0.427842)
    shield = Shield(geometry=RING8)
    l = np.full((1, 8), 5.0)
    l[0, 0], l[0, 1] = 0.3, 0.4
    res = shield.apply(np.array([0.5, 0.5, 0.0]), l)
    np.testing.assert_allclose(res.velocity_m_s, [-0.0028974, 0.3978377, 0.0], atol=1e-6)
    assert res.correction_m_s == pytest.approx(0.545214, abs=1e-6)
    assert res.sectors == 2 and res.last_sector == 1


def test_sequential_order_first_correction_can_make_the_second_unneeded() -> None:
    # RING8, v0 = (0.5, 0.1, 0): ‖v0‖ = 0.509902, D = 0.221188
    # sector 0, l = 0.25: q_max0 = 1.8 * 0.028812 = 0.051861 -> v1 = (0.051861, 0.1, 0), excess 0.448139
    # sector 1, l = 0.35: q_max1 = 1.8 * 0.128812 = 0.231861
    #   with v0: q1 = 0.6/√2 = 0.424264 > 0.231861 (would correct)
    #   with v1: q1 = 0.151861/√2 = 0.107382 < 0.231861 (does not)
    shield = Shield(geometry=RING8)
    l = np.full((1, 8), 5.0)
    l[0, 0], l[0, 1] = 0.25, 0.35
    res = shield.apply(np.array([0.5, 0.1, 0.0]), l)
    np.testing.assert_allclose(res.velocity_m_s, [0.0518612, 0.1, 0.0], atol=1e-6)
    assert res.correction_m_s == pytest.approx(0.4481388, abs=1e-6)
    assert res.sectors == 1 and res.last_sector == 0


def test_wrong_number_of_ranges_raises() -> None:
    with pytest.raises(ValueError, match="360"):
        SHIELD.apply(np.zeros(3), np.full((5, 71), 5.0))


def test_does_not_modify_inputs() -> None:
    v0 = np.array([0.5, 0.0, 0.0])
    l = open_ranges()
    l[2, 0] = 0.2
    SHIELD.apply(v0, l)
    np.testing.assert_array_equal(v0, [0.5, 0.0, 0.0])
    assert l[2, 0] == 0.2 and np.count_nonzero(l != 5.0) == 1


# ---------------------------------------------------------------- properties


@st.composite
def candidates(draw: st.DrawFn) -> np.ndarray:
    """A candidate velocity with ‖v‖ ≤ 0.6 m/s."""
    comp = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
    d = np.array([draw(comp), draw(comp), draw(comp)])
    n = float(np.linalg.norm(d))
    speed = draw(st.floats(min_value=0.0, max_value=0.6))
    return d * (speed / n) if n > 1e-9 else np.zeros(3)


ranges_5x72 = arrays(np.float64, (5, 72), elements=st.floats(min_value=0.05, max_value=5.0, allow_nan=False))


@settings(max_examples=150, deadline=None)
@given(candidates(), ranges_5x72)
def test_shield_properties(v0: np.ndarray, l: np.ndarray) -> None:
    res = SHIELD.apply(v0, l)
    v = res.velocity_m_s
    assert np.all(np.isfinite(v)) and math.isfinite(res.correction_m_s)
    # never increases speed
    assert np.linalg.norm(v) <= np.linalg.norm(v0) + 1e-12
    # M_sh bounds the total change (triangle inequality) and counts are consistent
    assert np.linalg.norm(v0 - v) <= res.correction_m_s + 1e-12
    assert (res.sectors == 0) == (res.last_sector == -1) == (res.correction_m_s == 0.0)
    q_max = SHIELD.bounds_m_s(l, v0)  # from the CANDIDATE speed, before correction
    if res.sectors:
        i = res.last_sector
        assert float(v @ DIRS[i]) == pytest.approx(q_max[i], abs=1e-9)
        # no sector visited after the last corrected one (nearest first) is violated
        order = np.argsort(l.reshape(-1), kind="stable")
        later = order[int(np.flatnonzero(order == i)[0]) + 1 :]
        assert np.all(DIRS[later] @ v <= q_max[later] + 1e-12)
    else:
        np.testing.assert_array_equal(v, v0)


@settings(max_examples=100, deadline=None)
@given(candidates(), ranges_5x72)
@example(np.array([0.0, 0.0, 7.94e-12]), np.full((5, 72), 0.125))
@example(np.array([1.23091491e-10, 1.23091491e-10, 9.84731928e-10]), np.full((5, 72), 0.125))
def test_shield_matches_the_plain_sequential_loop(v0: np.ndarray, l: np.ndarray) -> None:
    res = SHIELD.apply(v0, l)
    v, total, count, last, marginal = reference_shield(v0, l, DIRS)
    # e.g. every range < D: v is projected out again and again until its excess is near
    # EPS, where the core's and this loop's dot products may round to either side; each such
    # marginal sector may add or drop a correction of at most ~1e-12
    np.testing.assert_allclose(res.velocity_m_s, v, rtol=0.0, atol=1e-12 * (1 + marginal))
    assert res.correction_m_s == pytest.approx(total, abs=1e-12 * (1 + marginal))
    assert abs(res.sectors - count) <= marginal
    if marginal == 0:
        assert res.last_sector == last


@settings(max_examples=100, deadline=None)
@given(candidates(), arrays(np.float64, (5, 72), elements=st.floats(0.0, 1.0)))
def test_no_correction_when_every_range_clears_the_bound(v0: np.ndarray, frac: np.ndarray) -> None:
    # l ≥ D + ‖v‖/1.8 -> q_max = 1.8 (l - D) ≥ ‖v‖ ≥ q for every sector
    speed = float(np.linalg.norm(v0))
    lo = 0.16 + 0.12 * speed + speed / 1.8 + 1e-12  # 1e-12: keep rounding off the equality
    l = lo + frac * (5.0 - lo)
    res = SHIELD.apply(v0, l)
    np.testing.assert_array_equal(res.velocity_m_s, v0)
    assert res.sectors == 0 and res.correction_m_s == 0.0


# ---------------------------------------------------------------- extensions: closing horizon, repulsion


def _ahead(range_m: float) -> np.ndarray:
    """Open ranges with the middle layer's sector 0 (straight ahead, within 1.7°) at ``range_m``."""
    l = open_ranges()
    l[2, 0] = range_m
    return l


def test_with_both_extensions_off_a_previous_frame_changes_nothing() -> None:
    v0 = np.array([0.5, 0.1, 0.0])
    now, before = _ahead(0.45), _ahead(0.60)
    plain = SHIELD.apply(v0, now)
    again = SHIELD.apply(v0, now, before)
    np.testing.assert_array_equal(again.velocity_m_s, plain.velocity_m_s)
    assert (again.correction_m_s, again.sectors) == (plain.correction_m_s, plain.sectors)


def test_the_closing_horizon_meets_a_sector_where_it_will_be() -> None:
    # closed 0.02 m in one 1/30 s decision: 0.6 m/s; 0.5 s on it is 0.30 m nearer
    shield = Shield(params=ShieldParams(closing_horizon_s=0.5))
    v0 = np.array([0.5, 0.0, 0.0])
    got = shield.apply(v0, _ahead(0.62), _ahead(0.64))
    want = SHIELD.apply(v0, _ahead(0.62 - 0.5 * 0.6))
    np.testing.assert_allclose(got.velocity_m_s, want.velocity_m_s, atol=1e-12)
    assert got.sectors == want.sectors >= 1
    assert got.velocity_m_s[0] < SHIELD.apply(v0, _ahead(0.62)).velocity_m_s[0]


def test_an_opening_sector_and_a_first_frame_are_met_as_they_are() -> None:
    shield = Shield(params=ShieldParams(closing_horizon_s=0.5))
    v0 = np.array([0.5, 0.0, 0.0])
    plain = SHIELD.apply(v0, _ahead(0.45)).velocity_m_s
    np.testing.assert_array_equal(shield.apply(v0, _ahead(0.45), _ahead(0.40)).velocity_m_s, plain)
    np.testing.assert_array_equal(shield.apply(v0, _ahead(0.45)).velocity_m_s, plain)


def test_a_jump_in_a_sector_counts_at_the_closing_limit() -> None:
    # 3 m in one decision is another return taking the sector, not 90 m/s: the rate is cut to 2 m/s
    out = np.empty(360)
    now, before = _ahead(1.5).reshape(-1), _ahead(4.5).reshape(-1)
    closing_ranges(now, before, 0.25, 1.0 / 30.0, 2.0, out)
    assert out[MID0] == pytest.approx(1.5 - 0.25 * 2.0, abs=1e-12)
    np.testing.assert_array_equal(np.delete(out, MID0), np.delete(now, MID0))


def test_repulsion_pushes_out_from_inside_the_safety_distance() -> None:
    # hovering (v0 = 0: D = 0.16) 0.06 m inside D: q_max = 0.5 * 1.8 * (0.10 - 0.16) = -0.054 m/s
    v0 = np.zeros(3)
    pushed = Shield(params=ShieldParams(repulsion=0.5)).apply(v0, _ahead(0.10))
    n = DIRS[MID0]
    assert float(pushed.velocity_m_s @ n) == pytest.approx(-0.054, abs=1e-12)
    assert pushed.correction_m_s == pytest.approx(0.054, abs=1e-12)
    # the paper's shield only stops the approach: a hover stays a hover
    np.testing.assert_array_equal(SHIELD.apply(v0, _ahead(0.10)).velocity_m_s, v0)


def test_repulsion_visits_every_sector_a_push_may_reach() -> None:
    # the push toward −x lengthens v; the sector behind, far enough for the paper's shortcut to skip
    # it at the candidate's speed, must still bound the pushed velocity
    l = _ahead(0.05)
    l[2, 36] = 0.20  # behind (azimuth ~181.7°)
    got = Shield(params=ShieldParams(repulsion=1.0)).apply(np.array([0.0, 0.0, 0.0]), l)
    v_ref, total, count, _last, _m = reference_shield_repulsive(np.zeros(3), l, DIRS, 1.0)
    np.testing.assert_allclose(got.velocity_m_s, v_ref, atol=1e-12)
    assert (got.sectors, got.correction_m_s) == (count, pytest.approx(total, abs=1e-12))


def reference_shield_repulsive(v0: np.ndarray, ranges: np.ndarray, dirs: np.ndarray,
                               repulsion: float) -> tuple[np.ndarray, float, int, int, int]:
    """:func:`reference_shield` with the repulsive bound below D, over every sector."""
    v = np.array(v0, dtype=np.float64)
    d = 0.16 + 0.12 * math.sqrt(float(v @ v))
    flat = ranges.reshape(-1)
    gap = flat - d
    q_max = np.where(gap > 0.0, 1.8 * gap, repulsion * 1.8 * gap)
    total, count, last = 0.0, 0, -1
    for i in sorted(range(dirs.shape[0]), key=lambda k: (flat[k], k)):
        q = float(dirs[i] @ v)
        if q > q_max[i] + EPS:
            v = v - (q - q_max[i]) * dirs[i]
            total += abs(q - q_max[i])
            count += 1
            last = i
    return v, total, count, last, 0


def test_a_nan_range_stops_the_approach_and_pushes_nothing_under_repulsion() -> None:
    shield = Shield(params=ShieldParams(repulsion=1.0, closing_horizon_s=0.5))
    l = _ahead(float("nan"))
    got = shield.apply(np.array([0.5, 0.0, 0.0]), l, _ahead(0.3))
    assert float(got.velocity_m_s @ DIRS[MID0]) == pytest.approx(0.0, abs=1e-12)
    still = shield.apply(np.zeros(3), l)
    np.testing.assert_array_equal(still.velocity_m_s, np.zeros(3))


@pytest.mark.parametrize("field, value", [("closing_horizon_s", -0.1), ("closing_horizon_s", float("nan")),
                                          ("repulsion", float("inf")), ("closing_limit_m_s", 0.0),
                                          ("decision_period_s", -1.0), ("projection_gain", -1.8)])
def test_bad_shield_parameters_are_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"shield.{field}"):
        ShieldParams(**{field: value})
