"""The positioning world's rules: target pose, fitness, camera, demonstrator and trial generators."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from led_ros.tasks.positioning.world import (
    BLUE,
    RED,
    PositioningConfig,
    camera_view,
    demonstrator_destination,
    demonstrator_speeds,
    make_post_trials,
    make_trials,
    pose_offsets,
    positioning_fitness,
    target_pose,
    turning_angle_deg,
    wheel_speeds_from_theta,
)

CFG = PositioningConfig()
R, RR, RB = CFG.robot_radius, CFG.red_radius, CFG.blue_radius
SECTOR = math.radians(30.0)


# --- target pose and fitness -------------------------------------------------------------------


def test_target_is_behind_red_touching_it_and_facing_blue():
    # Blue above red: the target is below red at robot + red radius, heading up (+y).
    tx, ty, th = target_pose(0.0, 0.0, 0.0, 1.0, R, RR)
    assert (tx, ty) == pytest.approx((0.0, -(0.085 + 0.06)), abs=1e-15)
    assert th == pytest.approx(math.pi / 2)
    # Oblique: blue up-right of red; the target is down-left, heading 45 degrees.
    tx, ty, th = target_pose(1.0, 2.0, 2.0, 3.0, R, RR)
    off = 0.145 / math.sqrt(2.0)
    assert (tx, ty) == pytest.approx((1.0 - off, 2.0 - off), abs=1e-15)
    assert th == pytest.approx(math.pi / 4)
    # A robot there touches red with its front: red's centre is straight ahead at R + r.
    assert math.hypot(1.0 - tx, 2.0 - ty) == pytest.approx(R + RR)


def fit(x, y, th, x0=0.0, y0=-1.145, fixed=False, scale=1.0):
    """Fitness with red at the origin and blue at (0, 1): target (0, -0.145), heading pi/2."""
    return positioning_fitness(x, y, th, x0, y0, 0.0, 0.0, 0.0, 1.0, R, RR, fixed, scale)


def test_fitness_is_one_at_the_target_and_falls_with_each_offset():
    ty = -0.145
    assert fit(0.0, ty, math.pi / 2) == pytest.approx(1.0)
    # The start is 1 m from the target, so 0.1 m left over is dP = 0.1.
    assert fit(0.1, ty, math.pi / 2) == pytest.approx(0.9)
    assert fit(0.0, ty - 0.25, math.pi / 2) == pytest.approx(0.75)
    # Heading 90 degrees off either way: dO = 0.5.
    assert fit(0.0, ty, 0.0) == pytest.approx(0.5)
    assert fit(0.0, ty, math.pi) == pytest.approx(0.5)
    # Both offsets multiply.
    assert fit(0.1, ty, math.pi / 2 + math.pi / 4) == pytest.approx(0.9 * 0.75)
    # Monotone in each offset.
    values = [fit(d, ty, math.pi / 2) for d in np.linspace(0, 1, 11)]
    assert np.all(np.diff(values) < 0)
    values = [fit(0.0, ty, math.pi / 2 + a) for a in np.linspace(0, math.pi, 11)]
    assert np.all(np.diff(values) < 0)


def test_offsets_are_normalised_to_the_unit_interval():
    ty = -0.145
    for x, y, th in ((0.0, ty, math.pi / 2), (3.0, -4.0, -math.pi / 2), (0.3, ty, 7.0), (0.0, ty, -2.5)):
        d_p, d_o = pose_offsets(x, y, th, 0.0, -1.145, 0.0, 0.0, 0.0, 1.0, R, RR, False, 1.0)
        assert 0.0 <= d_p <= 1.0 and 0.0 <= d_o <= 1.0
    # Farther than at the start: dP is clipped at 1 and the fitness is 0, whatever the heading.
    assert fit(0.0, -3.0, math.pi / 2) == 0.0
    # Facing away from blue: dO = 1.
    offsets = pose_offsets(0.0, ty, -math.pi / 2, 0.0, -1.145, 0.0, 0.0, 0.0, 1.0, R, RR, False, 1.0)
    assert offsets[1] == pytest.approx(1.0)
    # Heading is compared modulo 2 pi.
    assert fit(0.0, ty, math.pi / 2 + 2 * math.pi) == pytest.approx(1.0)
    # A robot that never moves scores 0 under the default normalisation...
    assert fit(0.0, -1.145, math.pi / 2) == 0.0
    # ... but not under a fixed scale: 1 m left over of a 1.5 m scale.
    assert fit(0.0, -1.145, math.pi / 2, fixed=True, scale=1.5) == pytest.approx(1 - 1 / 1.5)


# --- camera ------------------------------------------------------------------------------------


def view(x, y, th, red, blue, camera_range=0.0):
    out = np.full(32, -1.0)
    camera_view(x, y, math.cos(th), math.sin(th), red[0], red[1], blue[0], blue[1], RR, RB, 12, 0.0,
                camera_range, out, 8)
    assert np.all(out[:8] == -1.0)  # nothing written before ``first``
    return out[8:20], out[20:32]


def width(r, d):
    return 2 * math.asin(r / d) / SECTOR


def test_a_cylinder_straight_ahead_fills_the_centre_of_sector_0():
    red, blue = view(0.0, 0.0, 0.0, (1.0, 0.0), (-3.0, 0.0))
    assert red[0] == pytest.approx(width(RR, 1.0), rel=1e-12)
    assert np.all(red[1:] == 0.0)
    # Blue straight behind: sector 6, smaller with distance.
    assert blue[6] == pytest.approx(width(RB, 3.0), rel=1e-12)
    assert np.count_nonzero(blue) == 1
    # Apparent size falls with distance.
    far, _ = view(0.0, 0.0, 0.0, (2.0, 0.0), (-3.0, 0.0))
    assert far[0] == pytest.approx(width(RR, 2.0)) and far[0] < red[0]


def test_sectors_turn_with_the_robot_counter_clockwise():
    # Heading up (+y); red to the robot's left (-x) is at +90 degrees: sector 3; blue to its right: 9.
    red, blue = view(0.0, 0.0, math.pi / 2, (-1.0, 0.0), (1.0, 0.0))
    assert np.flatnonzero(red).tolist() == [3] and np.flatnonzero(blue).tolist() == [9]


def test_a_cylinder_straddling_two_sectors_is_split_between_them():
    d = 1.0
    h = math.asin(RR / d)
    for bearing_deg, pair in ((15.0, (0, 1)), (14.0, (0, 1)), (-15.0, (11, 0)), (-165.0, (6, 7)), (195.0, (6, 7))):
        b = math.radians(bearing_deg)
        red, _blue = view(0.0, 0.0, 0.0, (d * math.cos(b), d * math.sin(b)), (0.0, 4.0))
        # Sector j spans [30 j - 15, 30 j + 15) degrees.
        boundary = math.radians(30 * pair[1] - 15)
        rel = (b - boundary + math.pi) % (2 * math.pi) - math.pi  # centre relative to the boundary
        below = (min(rel + h, 0.0) - (rel - h)) / SECTOR  # part in the lower sector
        assert red[pair[0]] == pytest.approx(below, abs=1e-12)
        assert red[pair[1]] == pytest.approx(width(RR, d) - below, abs=1e-12)
        assert red.sum() == pytest.approx(width(RR, d), abs=1e-12)
        assert np.count_nonzero(red) == 2


def test_a_cylinder_hidden_behind_the_other_reports_nothing():
    # Red at 1 m (half-width 3.44 deg) fully hides blue at 2 m (2.44 deg) on the same bearing.
    red, blue = view(0.0, 0.0, 0.0, (1.0, 0.0), (2.0, 0.0))
    assert np.all(blue == 0.0)
    assert red[0] == pytest.approx(width(RR, 1.0))
    # Blue in front hides red behind it.
    red, blue = view(0.0, 0.0, 0.0, (2.0, 0.0), (1.0, 0.0))
    assert np.all(red == 0.0) and blue[0] == pytest.approx(width(RB, 1.0))
    # At the target pose red (at 14.5 cm) hides blue entirely: the robot sees no blue there.
    red, blue = view(0.0, -0.145, math.pi / 2, (0.0, 0.0), (0.0, 0.75))
    assert np.all(blue == 0.0)


def test_partial_occlusion_leaves_the_farther_ones_visible_part():
    # Blue at 2 m, slightly to the left of red at 1 m: its right part is hidden.
    bb = math.radians(3.0)
    blue_xy = (2 * math.cos(bb), 2 * math.sin(bb))
    red, blue = view(0.0, 0.0, 0.0, (1.0, 0.0), blue_xy)
    h_red, h_blue = math.asin(RR / 1.0), math.asin(RB / 2.0)
    visible = (bb + h_blue) - max(bb - h_blue, h_red)
    assert 0 < visible < 2 * h_blue
    assert blue.sum() == pytest.approx(visible / SECTOR, abs=1e-12)
    assert red.sum() == pytest.approx(width(RR, 1.0), abs=1e-12)


def test_a_narrower_cylinder_in_front_splits_the_farther_one_in_two():
    # Red at 2 m (1.72 deg) in front of blue at 2.75 m (1.77 deg): two slivers of blue remain.
    red, blue = view(0.0, 0.0, 0.0, (2.0, 0.0), (2.75, 0.0))
    w_red, w_blue = width(RR, 2.0), width(RB, 2.75)
    assert w_blue > w_red
    assert red.sum() == pytest.approx(w_red, abs=1e-12)
    assert blue.sum() == pytest.approx(w_blue - w_red, abs=1e-12)


def test_camera_range_hides_far_cylinders():
    red, blue = view(0.0, 0.0, 0.0, (1.0, 0.0), (-3.0, 0.0), camera_range=2.0)
    assert red[0] > 0 and np.all(blue == 0.0)


# --- demonstrator ------------------------------------------------------------------------------


def destination(x, y, th=0.0, **readings):
    """The destination with red at the origin and blue at (0, 1)."""
    rule = PositioningConfig(**readings).demonstrator_rule
    return demonstrator_destination(x, y, th, 0.0, 0.0, 0.0, 1.0, rule)


def test_destination_is_on_the_red_blue_line_beyond_red_at_k_times_the_offset():
    # Red at the origin, blue above it; the robot 0.4 m off the line: destination 1.0 m below red.
    assert destination(0.4, -1.0) == pytest.approx((0.0, -1.0))
    assert destination(-0.4, 3.0) == pytest.approx((0.0, -1.0))
    # On the line the destination is red itself.
    assert destination(0.0, -2.0) == pytest.approx((0.0, 0.0))
    # Oblique line: the destination lies on it, on red's side away from blue.
    dx, dy = demonstrator_destination(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, PositioningConfig().demonstrator_rule)
    assert dx == pytest.approx(dy) and dx < 0
    assert math.hypot(dx, dy) == pytest.approx(2.5 * 1.0 / math.sqrt(2.0))


def test_destination_toward_blue_lies_between_red_and_blue():
    # alpha read as the direction from red to blue: the same 1.0 m, on blue's side of red.
    assert destination(0.4, -1.0, demonstrator_side="toward-blue") == pytest.approx((0.0, 1.0))
    assert destination(0.0, -2.0, demonstrator_side="toward-blue") == pytest.approx((0.0, 0.0))


def test_destination_from_the_segment_measures_beyond_red_from_red_itself():
    # Beyond red the segment's nearest point is red: d_l = |(0.4, -1)| = 1.077, the destination 2.69 m below red.
    assert destination(0.4, -1.0, demonstrator_line="segment") == pytest.approx((0.0, -2.5 * math.hypot(0.4, 1.0)))
    # Level with the segment (between red and blue) the two readings agree.
    assert destination(0.4, 0.5, demonstrator_line="segment") == pytest.approx(destination(0.4, 0.5))
    # Beyond blue, blue is the nearest point: d_l = |(0.3, 1.4) - (0, 1)| = 0.5.
    assert destination(0.3, 1.4, demonstrator_line="segment") == pytest.approx((0.0, -1.25))


def test_destination_with_alpha_relative_to_the_heading():
    # unit(red - blue) points down (-90 deg); facing up (+90) alpha = -180 deg: the destination is to red's left.
    assert destination(0.4, -1.0, math.pi / 2, demonstrator_alpha_frame="robot") == pytest.approx((-1.0, 0.0))
    # Facing down, alpha = 0: to red's right.
    assert destination(0.4, -1.0, -math.pi / 2, demonstrator_alpha_frame="robot") == pytest.approx((1.0, 0.0))
    # Facing along -90 + 90 = 0 deg (+x): alpha = -90, the default's direction.
    assert destination(0.4, -1.0, 0.0, demonstrator_alpha_frame="robot") == pytest.approx(destination(0.4, -1.0))


def test_the_demonstrator_rule_carries_every_reading():
    default = PositioningConfig().demonstrator_rule
    assert default == (2.5, 0.27, -0.27, True, 1.0, False, False)
    rule = PositioningConfig(demonstrator_k=2.0, demonstrator_vmin=0.0, demonstrator_theta="right-positive",
                             demonstrator_side="toward-blue", demonstrator_alpha_frame="robot",
                             demonstrator_line="segment").demonstrator_rule
    assert rule == (2.0, 0.27, 0.0, False, -1.0, True, True)


def test_position_scales_of_each_normalisation():
    assert PositioningConfig().position_norm_scale == 0.05  # the calibration's choice
    assert PositioningConfig(position_norm="initial").position_norm_scale == 0.0
    assert PositioningConfig(position_norm="fixed", position_scale=0.29).position_norm_scale == 0.29
    assert PositioningConfig(position_norm="arena").position_norm_scale == 5.0


def test_printed_wheel_formulas_at_landmark_angles():
    v = 0.27
    assert wheel_speeds_from_theta(0.0, v, -v) == pytest.approx((v / 2, v / 2))
    assert wheel_speeds_from_theta(90.0, v, -v) == pytest.approx((0.0, v / 2))
    assert wheel_speeds_from_theta(-90.0, v, -v) == pytest.approx((v / 2, 0.0))
    assert wheel_speeds_from_theta(180.0, v, -v) == pytest.approx((-v / 2, v / 2))
    assert wheel_speeds_from_theta(-180.0, v, -v) == pytest.approx((v / 2, -v / 2))
    # v_min = 0: the printed formulas are no longer mirror images.  The left wheel runs down to 0 at
    # theta = 180 (a quarter of vmax at 90); the right wheel's formula, vmax/2 q - vmin/2 (1 + q),
    # still reverses: -vmax/4 at -90 and -vmax/2 at -180.
    assert wheel_speeds_from_theta(180.0, v, 0.0) == pytest.approx((0.0, v / 2))
    assert wheel_speeds_from_theta(90.0, v, 0.0) == pytest.approx((v / 4, v / 2))
    assert wheel_speeds_from_theta(-90.0, v, 0.0) == pytest.approx((v / 2, -v / 4))
    assert wheel_speeds_from_theta(-180.0, v, 0.0) == pytest.approx((v / 2, -v / 2))
    # Mirror symmetry: swapping the wheels is negating theta.
    for theta in np.linspace(-180, 180, 37):
        left, right = wheel_speeds_from_theta(theta, v, -v)
        assert wheel_speeds_from_theta(-theta, v, -v) == pytest.approx((right, left))


def demo(x, y, th, theta_convention="left-positive"):
    left = theta_convention == "left-positive"
    rule = PositioningConfig(demonstrator_theta=theta_convention).demonstrator_rule
    assert rule.left_positive == left
    return demonstrator_speeds(x, y, th, 0.0, 0.0, 0.0, 1.0, rule)


def test_demonstrator_steers_towards_its_destination():
    # Robot at (0.4, -1): destination (0, -1), i.e. in the -x direction.
    straight = demo(0.4, -1.0, math.pi)
    assert straight == pytest.approx((0.135, 0.135))
    # Facing +y, the destination (-x) is on the left: the right wheel is faster (turn left).
    left_turn = demo(0.4, -1.0, math.pi / 2)
    assert left_turn[1] > left_turn[0]
    # Facing -y, the destination is on the right: the left wheel is faster (turn right).
    right_turn = demo(0.4, -1.0, -math.pi / 2)
    assert right_turn[0] > right_turn[1]
    # The turning angle is counter-clockwise in the default convention, clockwise in the literal one.
    assert turning_angle_deg(0.4, -1.0, math.pi / 2, 0.0, -1.0, True) == pytest.approx(90.0)
    assert turning_angle_deg(0.4, -1.0, math.pi / 2, 0.0, -1.0, False) == pytest.approx(-90.0)
    # The literal reading turns away from the destination.
    literal = demo(0.4, -1.0, math.pi / 2, "right-positive")
    assert literal[0] > literal[1]


# --- trials ------------------------------------------------------------------------------------


def inside(p, rect):
    return rect[0] <= p[0] <= rect[2] and rect[1] <= p[1] <= rect[3]


def test_areas_follow_figure_4():
    red, robot = CFG.red_areas, CFG.robot_areas
    blue = np.array(CFG.blue_position)

    def centres(a: np.ndarray) -> np.ndarray:
        return (a[:, :2] + a[:, 2:]) / 2

    np.testing.assert_allclose(np.hypot(*(centres(red) - blue).T), 0.75)
    np.testing.assert_allclose(np.hypot(*(centres(robot) - blue).T), 1.5)
    # Blue on top, the red row in the middle, the robot row at the bottom; left to right.
    assert red[:, 3].max() < blue[1] and robot[:, 3].max() < red[:, 1].min()
    assert np.all(np.diff(centres(red)[:, 0]) > 0) and np.all(np.diff(centres(robot)[:, 0]) > 0)
    # Rectangles of a row do not overlap.
    for areas in (red, robot):
        assert np.all(areas[1:, 0] > areas[:-1, 2])


def test_trials_respect_the_areas_and_cover_all_nine_pairs():
    trials = make_trials(CFG, 7, 27)
    assert trials.cylinders.shape == (27, 2, 2) and trials.start.shape == (27, 3)
    np.testing.assert_array_equal(trials.pair, np.arange(27) % 9)
    assert sorted(make_trials(CFG, 3, 9).pair.tolist()) == list(range(9))
    for t in range(27):
        p = trials.pair[t]
        assert inside(trials.cylinders[t, RED], CFG.red_areas[p // 3])
        assert inside(trials.start[t, :2], CFG.robot_areas[p % 3])
        np.testing.assert_array_equal(trials.cylinders[t, BLUE], CFG.blue_position)
        assert -math.pi <= trials.start[t, 2] < math.pi
    # Placements are random inside the areas, headings spread over the circle.
    assert len(np.unique(trials.start[:, 0])) == 27
    assert np.ptp(trials.start[:, 2]) > math.pi


def test_trials_follow_the_seeding_contract():
    many = make_trials(CFG, (4, 1, 2), 12)
    few = make_trials(CFG, (4, 1, 2), 5)
    for name in ("cylinders", "start", "noise_key", "seeds", "pair"):
        np.testing.assert_array_equal(getattr(few, name), getattr(many, name)[:5])
    tail = make_trials(CFG, (4, 1, 2), 4, first=8)
    np.testing.assert_array_equal(tail.start, many.start[8:12])
    np.testing.assert_array_equal(tail.pair, np.arange(8, 12) % 9)
    np.testing.assert_array_equal(many.seeds[3], [4, 1, 2, 3])
    assert not np.allclose(make_trials(CFG, (4, 1, 3), 5).start, few.start)
    # Trial k comes from SeedSequence(key + [k]) alone: the first draw is red's x in its area.
    rng = np.random.default_rng(np.random.SeedSequence([4, 1, 2, 7]))
    area = CFG.red_areas[(7 % 9) // 3]
    np.testing.assert_allclose(many.cylinders[7, RED], rng.uniform(area[:2], area[2:]))


def test_post_evaluation_varies_the_distance_systematically():
    post = make_post_trials(CFG, 0)
    assert len(post) == 180
    distances = np.linspace(0.625, 3.0, 20)
    np.testing.assert_allclose(distances[1] - distances[0], 0.125)
    np.testing.assert_allclose(post.robot_blue_distance, np.repeat(distances, 9), atol=1e-12)
    np.testing.assert_array_equal(post.pair, np.arange(180) % 9)
    gap = np.hypot(*(post.start[:, :2] - post.red).T) - R - RR
    assert gap.min() >= CFG.post_min_gap
    size = CFG.arena_size
    assert post.start[:, :2].min() >= R and post.start[:, :2].max() <= size - R
    for t in range(180):
        assert inside(post.red[t], CFG.red_areas[post.pair[t] // 3])
        bearing = math.degrees(math.atan2(*(post.start[t, 1::-1] - post.blue[t][::-1])))
        assert abs(bearing - CFG.robot_area_bearings_deg[post.pair[t] % 3]) <= CFG.post_bearing_jitter_deg + 1e-9
    again = make_post_trials(CFG, 0, 20, first=40)
    np.testing.assert_array_equal(again.start, post.start[40:60])


def test_bad_configs_are_rejected():
    for change, match in (({"robot_radius": 0.0}, "robot_radius"), ({"demonstrator_theta": "up"}, "demonstrator_theta"),
                          ({"position_norm": "x"}, "position_norm"), ({"sensor_noise": 2.0}, "sensor_noise"),
                          ({"robot_distance": 4.5}, "robot areas"), ({"ir_group_size": 5}, "multiple"),
                          ({"demonstrator_vmax": 0.5}, "range"), ({"demonstrator_side": "left"}, "demonstrator_side"),
                          ({"demonstrator_alpha_frame": "x"}, "alpha_frame"),
                          ({"demonstrator_line": "ray"}, "demonstrator_line")):
        with pytest.raises(ValueError, match=match):
            dataclasses.replace(CFG, **change).validate()
    CFG.validate()
    assert CFG.network_inputs == 32 and CFG.n_pairs == 9
