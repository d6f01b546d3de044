"""The deadline scale: shared cores (CI, several xdist workers) and the machine's load both stretch it."""

from __future__ import annotations

import pytest

from deadlines import machine_scale


def test_an_idle_machine_of_our_own_keeps_the_base_deadlines():
    assert machine_scale({}, load=0.0) == 1.0


def test_the_load_stretches_deadlines_without_ci_or_xdist():
    # colcon test: one worker, CI unset, at a load average of 5 on 2 cores.
    assert machine_scale({}, load=5 / 2) == pytest.approx(3.5)
    assert machine_scale({"PYTEST_XDIST_WORKER_COUNT": "1"}, load=1.0) == pytest.approx(2.0)


def test_shared_cores_scale_by_three_or_by_the_load_if_it_is_higher():
    assert machine_scale({"CI": "true"}, load=0.0) == 3.0
    assert machine_scale({"PYTEST_XDIST_WORKER_COUNT": "2"}, load=0.5) == 3.0
    assert machine_scale({"CI": "true"}, load=4.0) == pytest.approx(5.0)


def test_the_variable_overrides_both():
    assert machine_scale({"LED_ROS_TEST_DEADLINE_SCALE": "1.5", "CI": "true"}, load=4.0) == 1.5
