"""The exploration world definition: trials, IR model, demonstrator, noise and cells."""

from __future__ import annotations

import math

import numpy as np
import pytest

from led_ros.tasks.exploration.world import ExplorationConfig, cell_index, demonstrator_speeds
from led_ros.worlds.arena import make_trials
from led_ros.worlds.ir import CYLINDER, WALL, IRModel, ir_contribution
from led_ros.worlds.noise import noise_uniform

CONFIG = ExplorationConfig()
MODEL = IRModel()
TABLE = MODEL.strength_table()
STEP = MODEL.table_step_mm / 1000.0


def reading(kind: int, distance_mm: float, angle_deg: float = 0.0) -> float:
    exponent = MODEL.wall_exponent if kind == WALL else MODEL.cylinder_exponent
    raw = ir_contribution(TABLE, STEP, kind, distance_mm / 1000.0, math.cos(math.radians(angle_deg)), exponent)
    return min(raw, 1.0)


def width_above(kind: int, distance_mm: float, level: float = 0.3) -> float:
    """Degrees of orientation over which a sensor reads above ``level``."""
    angles = np.arange(-90.0, 90.0, 0.1)
    return 0.1 * sum(reading(kind, distance_mm, a) > level for a in angles)


class TestTrials:
    def test_same_seed_same_trials_and_prefix_property(self):
        a = make_trials(CONFIG, 7, 10)
        b = make_trials(CONFIG, 7, 25)
        for field in ("cylinders", "start", "noise_key"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field)[:10])
        later = make_trials(CONFIG, 7, 5, first=10)
        np.testing.assert_array_equal(later.start, b.start[10:15])

    def test_keys_of_different_length_are_different_sets(self):
        assert not np.array_equal(make_trials(CONFIG, 7, 3).start, make_trials(CONFIG, (7, 1, 0), 3).start)
        assert not np.array_equal(make_trials(CONFIG, 7, 3).start, make_trials(CONFIG, 8, 3).start)

    def test_placements_are_valid(self):
        trials = make_trials(CONFIG, 3, 200)
        rc, rr, size = CONFIG.cylinder_radius, CONFIG.robot_radius, CONFIG.arena_size
        c = trials.cylinders
        assert c.shape == (200, 5, 2)
        assert np.all((c >= rc) & (c <= size - rc))
        pair = np.linalg.norm(c[:, :, None] - c[:, None], axis=-1) + np.eye(5) * 10
        assert pair.min() >= 2 * rc
        robot = trials.start[:, None, :2]
        assert np.linalg.norm(c - robot, axis=-1).min() >= rr + rc
        assert np.all((trials.start[:, :2] >= rr) & (trials.start[:, :2] <= size - rr))
        assert np.all(np.abs(trials.start[:, 2]) <= math.pi)
        # Headings and positions are spread out, not degenerate.
        assert trials.start[:, 2].std() > 1.5 and trials.start[:, 0].std() > 0.2

    def test_a_world_too_crowded_to_place_is_an_error_not_a_hang(self):
        import dataclasses

        crowded = dataclasses.replace(CONFIG, n_cylinders=400, cylinder_radius=0.04)
        with pytest.raises(ValueError, match="cannot place 400 cylinders"):
            make_trials(crowded, 1, 1)

    def test_invalid_count(self):
        with pytest.raises(ValueError, match="number of trials"):
            make_trials(CONFIG, 1, 0)


class TestIRModel:
    @pytest.mark.parametrize("distance, expected", [(15, 1.0), (21, 0.80), (25, 0.47), (29, 0.28), (33, 0.12)])
    def test_wall_response_facing(self, distance, expected):
        # The real Khepera's sampled table (docs/choices.md), sensor facing the wall.
        assert reading(WALL, distance) == pytest.approx(expected, abs=1e-9)

    @pytest.mark.parametrize("distance, expected", [(13, 1.0), (17, 0.78), (21, 0.43), (25, 0.27), (29, 0.09)])
    def test_cylinder_response_facing(self, distance, expected):
        assert reading(CYLINDER, distance) == pytest.approx(expected, abs=1e-9)

    def test_range_limits(self):
        assert reading(WALL, 40) == 0.0 and reading(WALL, 45) == 0.0
        assert reading(CYLINDER, 33) == 0.0 and reading(CYLINDER, 60) == 0.0
        assert reading(WALL, 5, 95) == 0.0  # behind the sensor's plane

    def test_angular_widths_match_the_real_robot(self):
        # docs/choices.md: >0.3 over ~100 deg at 9 mm from a wall, 50-60 deg at 21 mm; for a small
        # cylinder ~60 deg at 9 mm and 30-40 deg at 17 mm.  1 degree of slack for the sampling.
        assert width_above(WALL, 9) == pytest.approx(100, abs=3)
        assert 49 <= width_above(WALL, 21) <= 61
        assert width_above(CYLINDER, 9) == pytest.approx(60, abs=2)
        assert 29 <= width_above(CYLINDER, 17) <= 41

    def test_response_decreases_with_distance_and_angle(self):
        d = np.arange(0, 45, 0.25)
        for kind in (WALL, CYLINDER):
            values = [reading(kind, x) for x in d]
            assert np.all(np.diff(values) <= 1e-12)
            angles = [reading(kind, 25, a) for a in range(0, 90, 5)]
            assert np.all(np.diff(angles) <= 1e-12)

    def test_knots_off_the_grid_are_rejected(self):
        with pytest.raises(ValueError, match="grid"):
            IRModel(wall_knots_mm=((0.0, 1.0), (10.3, 0.0))).strength_table()


class TestDemonstrator:
    LEFT = np.array(CONFIG.demonstrator_left_sensors)
    RIGHT = np.array(CONFIG.demonstrator_right_sensors)
    VMAX = CONFIG.max_wheel_speed

    def speeds(self, ir):
        return demonstrator_speeds(np.array(ir, dtype=float), self.LEFT, self.RIGHT, 0.1, self.VMAX)

    def test_straight_at_top_speed_when_nothing_is_sensed(self):
        assert self.speeds([0, 0, 0, 0, 0, 0]) == (self.VMAX, self.VMAX)

    def test_obstacle_on_the_right_slows_the_left_wheel(self):
        left, right = self.speeds([0, 0, 0, 0, 0.4, 0.6])
        assert right == self.VMAX
        assert left == pytest.approx(self.VMAX * (1 - 0.5))  # turns left, away from it

    def test_obstacle_on_the_left_slows_the_right_wheel(self):
        left, right = self.speeds([0.8, 0.2, 0, 0, 0, 0])
        assert left == self.VMAX
        assert right == pytest.approx(self.VMAX * 0.5)

    def test_both_sides_active_turns_left(self):
        left, right = self.speeds([0.9, 0.9, 0, 0, 0.3, 0.5])
        assert right == self.VMAX and left == pytest.approx(self.VMAX * (1 - 0.9))
        left, right = self.speeds([0.3, 0.5, 0, 0, 0.9, 0.9])
        assert right == self.VMAX and left == pytest.approx(self.VMAX * (1 - 0.9))

    def test_front_sensors_are_not_used(self):
        assert self.speeds([0, 0, 1, 1, 0, 0]) == (self.VMAX, self.VMAX)

    def test_speeds_never_reverse(self):
        rng = np.random.default_rng(0)
        for ir in rng.uniform(0, 1, (500, 6)):
            left, right = self.speeds(ir)
            assert 0 <= left <= self.VMAX and 0 <= right <= self.VMAX


def test_noise_is_uniform_deterministic_and_keyed():
    key = np.uint64(123456789)
    draws = np.array([noise_uniform(key, t, c) for t in range(2000) for c in range(8)])
    assert draws.min() >= -1 and draws.max() < 1
    assert abs(draws.mean()) < 0.02 and draws.std() == pytest.approx(1 / math.sqrt(3), rel=0.02)
    assert noise_uniform(key, 5, 2) == noise_uniform(key, 5, 2)
    assert noise_uniform(key, 5, 2) != noise_uniform(np.uint64(1), 5, 2)
    assert noise_uniform(key, 5, 2) != noise_uniform(key, 6, 2)


def test_cell_index_covers_the_grid():
    assert cell_index(0.0, 0.0, 1.0, 10) == 0
    assert cell_index(0.999, 0.999, 1.0, 10) == 99
    assert cell_index(0.15, 0.25, 1.0, 10) == 21
    assert cell_index(1.0, 1.0, 1.0, 10) == 99  # the far wall belongs to the last cell


def test_config_validation_names_the_value():
    import dataclasses

    with pytest.raises(ValueError, match="robot_radius"):
        dataclasses.replace(CONFIG, robot_radius=0.0).validate()
    with pytest.raises(ValueError, match="sensor_noise"):
        dataclasses.replace(CONFIG, sensor_noise=2.0).validate()
    with pytest.raises(ValueError, match="demonstrator_left_sensors"):
        dataclasses.replace(CONFIG, demonstrator_left_sensors=(0, 9)).validate()


@pytest.mark.parametrize("engine", ["fast", "pymunk"])
def test_ir_sums_every_object_then_saturates_at_one(engine):
    """The rule of docs/choices.md, in each engine (issue 33: only the parity test caught a change):
    a sensor reads min(1, the sum of what each object adds), not the larger of the two, nor each
    object clipped on its own and then added; facing a wall up close it reads exactly 1."""
    from led_ros.core.network import NetworkShape
    from led_ros.tasks.exploration.fast_engine import FastExplorationEngine
    from led_ros.tasks.exploration.pymunk_engine import PymunkExplorationEngine

    ir = (FastExplorationEngine(CONFIG, NetworkShape(6, 6, 2)) if engine == "fast"
          else PymunkExplorationEngine(CONFIG)).ir_readings
    r, rc, size = CONFIG.robot_radius, CONFIG.cylinder_radius, CONFIG.arena_size
    away = np.full((1, CONFIG.n_cylinders, 2), -10.0)  # no cylinder within reach

    def readings(wall_gap: float, cylinder_gap: float, degrees: float) -> tuple[np.ndarray, ...]:
        """A robot ``wall_gap`` from the right wall, facing it, with a cylinder ``cylinder_gap``
        away at ``degrees`` to its left: the wall alone, the cylinder alone (placed alike around a
        robot in the open), and both."""
        offset = (r + rc + cylinder_gap) * np.array([math.cos(math.radians(degrees)), math.sin(math.radians(degrees))])
        by_wall, in_open = np.array([size - r - wall_gap, 0.5, 0.0]), np.array([0.5, 0.5, 0.0])
        with_cylinder, open_cylinder = away.copy(), away.copy()
        with_cylinder[0, 0], open_cylinder[0, 0] = by_wall[:2] + offset, in_open[:2] + offset
        return ir(by_wall[None], away)[0], ir(in_open[None], open_cylinder)[0], ir(by_wall[None], with_cylinder)[0]

    # A sensor that each object alone leaves below 1 and the two push past it; then one that the
    # two together leave below 1 (the case is checked to be what it is meant to be).
    for (wall_gap, cylinder_gap, degrees), together_over_one in [((0.014, 0.006, 66), True),
                                                                  ((0.020, 0.012, 60), False)]:
        wall, cylinder, both = readings(wall_gap, cylinder_gap, degrees)
        alone_below = (wall > 0.1) & (wall < 0.95) & (cylinder > 0.1) & (cylinder < 0.95)
        case = alone_below & ((wall + cylinder > 1.2) if together_over_one else (wall + cylinder < 0.95))
        assert case.any(), (wall, cylinder)
        np.testing.assert_allclose(both, np.minimum(wall + cylinder, 1.0), rtol=0.0, atol=1e-9)
        assert np.all(both[case] == 1.0) if together_over_one else np.all(both[case] > wall[case] + 0.1)
    # Facing a wall 5 mm away: the strength is far above 1 there, and the reading is exactly 1.
    close = ir(np.array([[size - r - 0.005, 0.5, 0.0]]), away)[0]
    assert close.max() == 1.0 and np.all(close <= 1.0)
