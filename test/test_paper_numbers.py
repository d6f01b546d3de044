"""Every number the paper states, pinned: one row per number, quoting the sentence it checks, and
reading the value the full campaign actually uses (its budget, its configuration of each job, its
post-evaluation), not a module constant alone (issue 33)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from led_ros.core.xnes import default_popsize
from led_ros.reproduce.campaign import FULL, Job, job_config
from led_ros.reproduce.postevaluation import RANDOM_POST_TRIALS
from led_ros.tasks import get_task, make_task
from led_ros.tasks.positioning.world import make_post_trials


def config(task: str, condition: str = "ed") -> Any:
    """The configuration of a job of the full campaign."""
    return job_config(Job(task, condition, 1), FULL)


def levels(task: str, claim_start: str) -> set[float]:
    return {t.level for t in get_task(task).report.claims if t.claim.startswith(claim_start) and t.paper_level}


def post_trials() -> Any:
    world = config("positioning").world
    return make_post_trials(world, 1000)


ROWS: list[tuple[str, Callable[[], Any], Any]] = [
    ("arena of 1.0x1.0 m", lambda: config("exploration").world.arena_size, 1.0),
    ("five cylinders with a diameter of 2.5 cm", lambda: (config("exploration").world.n_cylinders,
                                                         2 * config("exploration").world.cylinder_radius), (5, 0.025)),
    ("100 cells of 10x10 cm", lambda: (config("exploration").world.grid_cells ** 2,
                                       config("exploration").world.arena_size / config("exploration").world.grid_cells),
     (100, 0.1)),
    ("evaluated during 25 trials, each lasting 75 s", lambda: (config("exploration").world.trials_per_evaluation,
                                                              config("exploration").world.trial_steps
                                                              * config("exploration").world.dt), (25, 75.0)),
    ("the motor neurons ... normalized in the range [-10.4, 10.4] cm/s",
     lambda: config("exploration").world.max_wheel_speed, 0.104),
    ("six sensory neurons ..., six internal neurons, and two motor neurons: 48 weights and 8 biases",
     lambda: (make_task(config("exploration")).shape.n_inputs, make_task(config("exploration")).shape.n_hidden,
              make_task(config("exploration")).shape.n_params), (6, 6, 56)),
    ("32 sensory neurons, six internal neurons and two motor neurons ... The 212 connection weights and biases",
     lambda: (make_task(config("positioning")).shape.n_inputs, make_task(config("positioning")).shape.n_params),
     (32, 212)),
    ("lambda = 4 + floor(3 log(p))", lambda: (default_popsize(56), default_popsize(212)), (16, 20)),
    ("the best over 100 parameters' sets", lambda: config("exploration").xnes.initial_candidates, 100),
    ("eta_ind = 1.0", lambda: (config("exploration").xnes.eta_ind, config("positioning").xnes.eta_ind), (1.0, 1.0)),
    ("for 500 iterations", lambda: (config("exploration").iterations, config("positioning").iterations), (500, 500)),
    ("a learning rate of 0.2 was used", lambda: (config("exploration", "d-offline").demonstration.learning_rate,
                                                config("positioning", "d-online").demonstration.learning_rate,
                                                config("exploration").ed.learning_rate,
                                                config("positioning").ed.learning_rate), (0.2, 0.2, 0.2, 0.2)),
    ("1.875x10^7 time steps of 50 ms", lambda: config("exploration", "d-offline").iterations
     * config("exploration").world.trials_per_evaluation * config("exploration").world.trial_steps, 1.875e7),
    ("post-evaluating the best 10 robots ... for 500 trials", lambda: (FULL.random_post_trials, RANDOM_POST_TRIALS),
     (500, 500)),
    ("we ran 10 replications", lambda: FULL.replications, 10),
    ("an arena of 5.0x5.0 m", lambda: config("positioning").world.arena_size, 5.0),
    ("a red and a blue cylinder with a diameter of 12 and 17 cm", lambda: (2 * config("positioning").world.red_radius,
                                                                         2 * config("positioning").world.blue_radius),
     (0.12, 0.17)),
    ("24 infrared sensors ... eight groups of three adjacent infrared sensors",
     lambda: (config("positioning").world.n_ir, config("positioning").world.n_groups), (24, 8)),
    ("12 30°-sectors", lambda: config("positioning").world.camera_sectors, 12),
    ("normalized in the range [-27, 27] cm/s", lambda: config("positioning").world.max_wheel_speed, 0.27),
    ("nine trials each lasting up to 50 s", lambda: (config("positioning").world.trials_per_evaluation,
                                                     config("positioning").world.trial_steps
                                                     * config("positioning").world.dt), (9, 50.0)),
    ("the back-propagation training has been also carried out for nine trials",
     lambda: config("positioning").ed.trials or config("positioning").world.trials_per_evaluation, 9),
    ("K is a constant set to 2.5", lambda: config("positioning").world.demonstrator_k, 2.5),
    ("approximately 0.75 and 1.5 m from the blue cylinder", lambda: (config("positioning").world.red_distance,
                                                                     config("positioning").world.robot_distance),
     (0.75, 1.5)),
    (("180 trials ... the distance between the robot and the blue cylinder was systematically varied in the range "
      "[62.5, 300] cm"), lambda: (len(post_trials()), round(float(post_trials().robot_blue_distance.min()), 9),
                               round(float(post_trials().robot_blue_distance.max()), 9)), (180, 0.625, 3.0)),
    ("outperform both ... (Mann-Whitney test, df = 10, p<.01)", lambda: levels("exploration", "E&D beats E and D"),
     {0.01}),
    ("E&D ... outperform the robots trained in the E and D conditions (Mann-Whitney test, df=10, p<.01)",
     lambda: levels("positioning", "E&D beats E and D"), {0.01}),
    ("The robots trained in the E condition outperform the robot trained in the D condition (... p<.05)",
     lambda: levels("positioning", "E beats D"), {0.05}),
    ("The best E&D robots outperform the hand-designed demonstrator robot as well (... p<.01)",
     lambda: levels("positioning", "E&D is above the demonstrator"), {0.01}),
    ("The difference between E and D conditions is also statistically significant (... p<.01)",
     lambda: levels("positioning", "E and D differ at the end of training"), {0.01}),
]


@pytest.mark.parametrize("quote, actual, expected", ROWS, ids=[row[0][:60] for row in ROWS])
def test_the_papers_number(quote: str, actual: Callable[[], Any], expected: Any) -> None:
    value = actual()
    if isinstance(expected, float):
        assert math.isclose(value, expected, rel_tol=1e-12), quote
    elif isinstance(expected, tuple) and any(isinstance(v, float) for v in expected):
        np.testing.assert_allclose(value, expected, rtol=1e-12, err_msg=quote)
    else:
        assert value == expected, quote


def test_the_systematic_distances_are_twenty_steps_of_12_5_cm():
    distances = np.unique(np.round(post_trials().robot_blue_distance, 9))
    np.testing.assert_allclose(distances, np.arange(20) * 0.125 + 0.625)
    assert np.all(np.bincount(post_trials().pair) == 20)  # each of the 9 area pairs at every distance
