"""The footfall-order check of the gallop (data.gait_order) and its place in `mocap compare`'s summaries."""

import numpy as np

from dynaflow_drake.data.gait_order import cyclic_order, longest_run_in_order, strides_in_order
from dynaflow_drake.data.mocap_compare import compare

GALLOP = ("RR", "RL", "FL", "FR")


def _touchdowns(legs, start=0, gap=3):
    return [(start + gap * i, leg) for i, leg in enumerate(legs)]


def test_cyclic_order_of_a_rotary_gallop():
    td = _touchdowns("RR RL FL FR RR RL FL FR RR RL FR FL".split())  # the clip's last stride swaps the front feet
    assert cyclic_order(td) == GALLOP
    assert longest_run_in_order(td, GALLOP) == 10 and strides_in_order(td, GALLOP) == 2.5


def test_no_order_without_every_leg():
    assert cyclic_order(_touchdowns("RR RL RR RL".split())) is None
    assert strides_in_order(_touchdowns("RR RL".split()), None) == 0.0


def test_a_stumble_breaks_the_run_and_the_longest_counts():
    td = _touchdowns("FL FL RR RL FL FR RR RL FL FR RR FL".split())
    assert longest_run_in_order(td, GALLOP) == 9  # RR RL FL FR RR RL FL FR RR; then FL after RR is out of order


def test_same_frame_touchdowns_may_come_in_either_order():
    td = [(0, "RR"), (0, "RL"), (5, "FR"), (5, "FL"), (9, "RR")]  # FL and FR together, listed FR first
    assert longest_run_in_order(td, GALLOP) == 5
    assert longest_run_in_order([(0, "RR"), (0, "FL")], GALLOP) == 0  # not neighbours in the order


def test_compare_reports_time_up_strides_and_flight(cfg, home):
    standing = np.tile(home, (30, 1))
    fallen = standing.copy()
    fallen[20:, 2] = 0.1  # below the tracking criterion from frame 20
    s, _ = compare(cfg, {"clip": standing, "run": fallen})
    assert s["clip"]["up_s"] == 29 * cfg.control_dt and s["run"]["up_s"] == 20 * cfg.control_dt
    assert s["clip"]["gait"] == {"reference_order": None, "strides_in_order": 0.0, "flight_phases": 0}
    flying = standing.copy()
    flying[[5, 6, 12], 2] += 0.1  # two flight phases (frames 5-6 and 12)
    assert compare(cfg, {"a": flying})[0]["a"]["gait"]["flight_phases"] == 2
