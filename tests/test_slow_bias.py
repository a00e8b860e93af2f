"""The published rudder bias on the slow time scale (companion.ident.identify ``SlowBias``,
docs/design.md sec. 5) against analytic truth: rows whose bias terms carry a hull misfit that
changes sign with the side of the turn (a symmetric hull), the ship spending unequal time on
each side."""

from __future__ import annotations

import math

import pytest

from companion.ident.identify import SlowBias

B_ROWS = [-0.30, -0.12, 0.02]     # rudder gains of the sway, yaw, roll rows (prime units)
DB = math.radians(2.0)            # the sensor bias
MISFIT = 0.004                    # the bias terms' misfit in a turn to starboard (port: -)


def rows(side: int) -> list[float]:
    return [-(b * DB) + side * MISFIT * b / abs(b) for b in B_ROWS]


def feed(sb: SlowBias, n_port: int, n_stbd: int, n_straight: int = 0) -> None:
    for _ in range(n_straight):
        sb.add(B_ROWS, [0.0] * 3, rows(0), 0)
    for _ in range(n_port):
        sb.add(B_ROWS, [0.0] * 3, rows(-1), -1)
    for _ in range(n_stbd):
        sb.add(B_ROWS, [0.0] * 3, rows(1), 1)


def pooled_estimate(n_port: int, n_stbd: int) -> float:
    """The one-problem least squares the sides replace (all rows alike)."""
    num = den = 0.0
    for side, n in ((-1, n_port), (1, n_stbd)):
        for b, e in zip(B_ROWS, rows(side)):
            num -= n * b * e
            den += n * b * b
    return num / den


def test_a_helm_held_to_one_side_does_not_tip_the_bias():
    # 5:1 on the port side, memory far longer than the run: the pooled answer is 0.64 deg off
    sb = SlowBias(1e9)
    feed(sb, 500, 100)
    db, pb = sb.solve()
    assert abs(math.degrees(pooled_estimate(500, 100) - DB)) > 0.6
    assert math.degrees(db) == pytest.approx(2.0, abs=1e-6)
    assert math.isnan(pb)          # no roll column


def test_straight_rows_count_on_both_sides():
    sb = SlowBias(1e9)
    feed(sb, 0, 0, n_straight=300)
    assert math.degrees(sb.solve()[0]) == pytest.approx(2.0, abs=1e-9)


def test_a_side_seen_briefly_weighs_at_most_its_floor():
    """One side with 1 % of the rows cannot swing the answer by its own misfit: its weight is
    taken against min_share of both sides' together (here 0.01 / 0.1 of its own)."""
    sb = SlowBias(1e9, min_share=0.1)
    feed(sb, 990, 10)
    k = math.degrees(MISFIT * sum(abs(b) for b in B_ROWS) / sum(b * b for b in B_ROWS))
    port_only, stbd_only = 2.0 + k, 2.0 - k
    assert math.degrees(sb.solve()[0]) == pytest.approx((port_only + 0.1 * stbd_only) / 1.1, abs=1e-6)


def test_memory_forgets_an_old_side():
    """With a short memory the sides' weights follow the recent past."""
    sb = SlowBias(50.0)
    feed(sb, 1000, 0)
    sb_only = math.degrees(sb.solve()[0])
    feed(sb, 0, 1000)
    # the port rows have decayed by (1 - 1/50)^1000: the starboard side alone now
    stbd_only = 2.0 - (sb_only - 2.0)
    assert math.degrees(sb.solve()[0]) == pytest.approx(stbd_only, abs=1e-3)
