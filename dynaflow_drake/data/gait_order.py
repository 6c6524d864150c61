"""Whether a trajectory keeps a gait's footfall order: the legs' cyclic touchdown order of a reference (e.g. the
rotary gallop RR -> RL -> FL -> FR of the retargeted dog clip) and the longest run of touchdowns that follows it.

Touchdowns are (frame, leg) pairs (mocap_diagnostics.touchdowns). Legs that touch down in the same frame may come
in either order. A stride is one touchdown of each leg, so a run of n touchdowns in order is n / 4 strides.
"""

from __future__ import annotations

from collections import Counter
from itertools import groupby

from dynaflow_drake.robot.config import LEGS


def cyclic_order(touchdowns: list[tuple[int, str]]) -> tuple[str, ...] | None:
    """The legs' cyclic order that most consecutive touchdowns follow (starting at the first touchdown's leg), or
    None when the touchdowns do not visit every leg in one cycle of the most frequent successors."""
    legs = [leg for _, leg in touchdowns]
    successor = {}
    for leg in LEGS:
        after = Counter(b for a, b in zip(legs, legs[1:]) if a == leg and b != leg)
        if not after:
            return None
        successor[leg] = after.most_common(1)[0][0]
    order = [legs[0]]
    while successor[order[-1]] not in order:
        order.append(successor[order[-1]])
    return tuple(order) if len(order) == len(LEGS) and successor[order[-1]] == order[0] else None


def longest_run_in_order(touchdowns: list[tuple[int, str]], order: tuple[str, ...]) -> int:
    """The most consecutive touchdowns that follow the cyclic `order` (same-frame touchdowns in any order)."""
    position = {leg: i for i, leg in enumerate(order)}
    best = run = 0
    expected = None  # the index in `order` of the next leg the run needs
    for _, group in groupby(touchdowns, key=lambda td: td[0]):
        legs = {leg for _, leg in group}
        start = _consecutive_start(legs, position, len(order))
        if start is None:  # e.g. two touchdowns of one leg in a row, or legs that skip one
            best, run, expected = max(best, run), 0, None
            continue
        if expected is not None and start != expected:
            best, run = max(best, run), 0
        run += len(legs)
        expected = (start + len(legs)) % len(order)
    return max(best, run)


def _consecutive_start(legs: set[str], position: dict[str, int], n: int) -> int | None:
    """The index in the cyclic order where `legs` form a consecutive block, or None."""
    for start in (position[leg] for leg in legs):
        if {(start + k) % n for k in range(len(legs))} == {position[leg] for leg in legs}:
            return start
    return None


def strides_in_order(touchdowns: list[tuple[int, str]], order: tuple[str, ...] | None) -> float:
    """The longest run of touchdowns in `order`, in strides (4 touchdowns each); 0 without an order."""
    return longest_run_in_order(touchdowns, order) / len(order) if order else 0.0
