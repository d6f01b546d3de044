"""The avoidance task (Floreano & Mondada 1994), a third task that lives in its folder only.

Its fitness and demonstrator by hand; both engines against each other; training in every
condition; the sim, demonstrator and policy nodes; a recording and its plot; a campaign's report.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before rclpy.init (rcl reads it there)

from led_ros.config import RunConfig, load_run_config
from led_ros.core.controller import Controller, load_controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.core.training import train
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.tasks import get_task
from led_ros.tasks.avoidance.world import AvoidanceConfig, demonstrator_speeds, step_fitness
from led_ros.worlds.arena import make_trials

SPEC = get_task("avoidance")
SHAPE = NetworkShape(6, 6, 2)
VMAX = AvoidanceConfig().max_wheel_speed


@pytest.mark.parametrize("v_l,v_r,ir_max,signed,expected", [
    (VMAX, VMAX, 0.0, True, 1.0),  # full speed ahead, nothing near: the best step
    (-VMAX, -VMAX, 0.0, True, -1.0),  # full speed backwards: V < 0 when signed...
    (-VMAX, -VMAX, 0.0, False, 1.0),  # ...and the best step when V is the mean of |speeds|
    (VMAX, -VMAX, 0.0, True, 0.0),  # spinning on the spot: V = 0
    (VMAX, -VMAX, 0.0, False, 0.0),  # |V| = 1, but dv / 2 = 1: 1 - sqrt(1) = 0
    (VMAX, VMAX, 0.75, True, 0.25),  # (1 - i)
    (VMAX, 0.5 * VMAX, 0.0, True, 0.75 * (1 - math.sqrt(0.25))),  # V = 0.75, dv / 2 = 0.25
])
def test_step_fitness_is_floreano_and_mondadas(v_l, v_r, ir_max, signed, expected):
    assert step_fitness(v_l, v_r, ir_max, VMAX, signed) == pytest.approx(expected, abs=1e-15)


def test_demonstrator_turns_away_and_left_when_both_sides_are_active():
    left, right = np.array([0, 1, 2]), np.array([3, 4, 5])
    free = demonstrator_speeds(np.zeros(6), left, right, 1.0, 0.1, VMAX)
    assert free == (VMAX, VMAX)
    # An obstacle on the right (sensors 3-5) slows the left wheel: the robot turns left, away.
    ir = np.array([0.0, 0.0, 0.0, 0.3, 0.6, 0.9])
    assert demonstrator_speeds(ir, left, right, 1.0, 0.1, VMAX) == pytest.approx((VMAX * 0.4, VMAX))
    # ... and twice as hard with gain 2, down to full speed backwards at most.
    assert demonstrator_speeds(ir, left, right, 2.0, 0.1, VMAX) == pytest.approx((VMAX * -0.2, VMAX))
    assert demonstrator_speeds(np.ones(6) * [0, 0, 0, 1, 1, 1], left, right, 2.0, 0.1, VMAX)[0] == -VMAX
    # Both sides active: turn left, the left wheel slowed by the stronger side.
    ir = np.array([0.9, 0.9, 0.9, 0.3, 0.3, 0.3])
    assert demonstrator_speeds(ir, left, right, 1.0, 0.1, VMAX) == pytest.approx((VMAX * 0.1, VMAX))


@pytest.mark.parametrize("change,message", [
    ({"fitness_speed": "forward"}, "fitness_speed must be one of signed, absolute"),
    ({"demonstrator_gain": 0.0}, "demonstrator_gain must be in (0, 2]"),
    ({"demonstrator_left_sensors": (0, 6)}, "demonstrator_left_sensors must index the 6 IR sensors"),
    ({"demonstrator_right_sensors": ()}, "demonstrator_right_sensors must name at least one"),
])
def test_bad_worlds_are_refused(change, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("]", r"\]")):
        dataclasses.replace(AvoidanceConfig(), **change).validate()


@pytest.fixture(scope="module")
def short():
    world = AvoidanceConfig(trial_steps=300)
    return world, make_trials(world, 11, 6), SPEC.fast_engine(world, SHAPE)


@pytest.fixture(scope="module")
def population():
    params = np.random.default_rng(5).standard_normal((5, SHAPE.n_params))
    params[:, -2:] += 1.5  # forward-biased, so that they reach walls and cylinders
    return params


def test_the_fitness_is_the_mean_of_the_steps_terms(short):
    """Recomputed from a rollout's own record (the readings the robot acted on and the speeds it
    applied), step by step: the hooks see each step's readings and speeds."""
    world, trials, engine = short
    for params in (None, np.random.default_rng(2).standard_normal(SHAPE.n_params)):
        rollout = engine.rollout(params, trials)
        for t in range(len(trials)):
            terms = [step_fitness(v[0], v[1], float(ir.max()), world.max_wheel_speed, True)
                     for ir, v in zip(rollout.ir[t], rollout.speeds[t])]
            assert rollout.fitness[t] == pytest.approx(np.mean(terms), abs=1e-12)
    assert np.ptp(rollout.ir) > 0.5  # obstacles were met
    # The absolute reading scores a backing robot as well as a forward one.
    backwards = np.zeros(SHAPE.n_params)
    backwards[-2:] = -20.0  # output biases: both wheels at full speed backwards
    absolute = SPEC.fast_engine(dataclasses.replace(world, fitness_speed="absolute"), SHAPE)
    signed_fitness = engine.rollout(backwards, trials).fitness
    absolute_fitness = absolute.rollout(backwards, trials).fitness
    assert (signed_fitness < 0).all() and np.array_equal(absolute_fitness, -signed_fitness)


def test_the_lanes_are_the_scalar_kernel_to_the_bit(short, population):
    world, trials, engine = short
    fitness = engine.evaluate(population, trials)
    for p, params in enumerate(population):
        np.testing.assert_array_equal(fitness[p], engine.rollout(params, trials).fitness)
    threaded = SPEC.fast_engine(world, SHAPE, threads=2)
    np.testing.assert_array_equal(threaded.evaluate(population, trials), fitness)
    np.testing.assert_array_equal(engine.evaluate_demonstrator(trials), engine.rollout(None, trials).fitness)


def test_both_engines_agree(short, population):
    """The pymunk engine, from the same world definition: poses to 1e-9 m and fitness to 1e-9
    (what remains is rounding in the IR sums; measured ~1e-15)."""
    world, trials, engine = short
    slow = SPEC.pymunk_engine_class()(world)
    for params in (None, population[0], population[3]):
        fast = engine.rollout(params, trials)
        policy = None if params is None else NetworkPolicy(SHAPE, params)
        for k in range(3):
            episode = slow.run_episode(policy, trials, k)
            np.testing.assert_allclose(episode.poses, fast.poses[k], atol=1e-9)
            assert episode.fitness == pytest.approx(fast.fitness[k], abs=1e-9)
    assert engine.evaluate_demonstrator(trials).mean() > engine.evaluate(population, trials).mean(axis=1).max()


@pytest.mark.parametrize("condition", ["e", "d-offline", "d-online", "ed"])
def test_every_condition_trains(tmp_path, condition):
    config = load_run_config(None, {"task": "avoidance", "condition": condition, "seed": 3, "iterations": 3,
                                    "world.trial_steps": 200, "world.trials_per_evaluation": 4,
                                    "selection.trials": 4, "selection.candidates": 2,
                                    "xnes.initial_candidates": 4})
    summary = train(config, tmp_path / "run", log=lambda _line: None)
    controller = load_controller(tmp_path / "run" / "best.npz")
    assert controller.task == "avoidance" and controller.shape == SHAPE
    rows = (tmp_path / "run" / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 3
    # The saved best is the selection's: its fitness is the one summary reports, on its trials.
    assert -1.0 <= summary["best_fitness"] <= 1.0
    if condition.startswith("d-"):
        # D learns the demonstrator: the teaching error falls over the iterations.
        mse = [float(r.split(",")[4]) for r in rows[1:]]
        assert mse[-1] < mse[0]


def test_a_campaign_of_the_task_reports_it(tmp_path):
    """``reproduce --tasks avoidance`` on a tiny budget: every condition, the task's table and
    figures, and no claim of the paper (it has none on this task)."""
    from led_ros.reproduce.campaign import Budget, plan, run_campaign
    from led_ros.reproduce.postevaluation import cached_demonstrator
    from led_ros.reproduce.report import write_report

    budget = Budget(replications=2, iterations=2, random_post_trials=10, selection_trials=3,
                    initial_candidates=3)
    jobs = plan(budget, ["avoidance"])
    assert sorted({j.condition for j in jobs}) == ["d-offline", "d-online", "e", "ed"] and len(jobs) == 8
    results = run_campaign(jobs, budget, tmp_path, workers=1, log=lambda _line: None)
    demo = cached_demonstrator(tmp_path / "demonstrator-avoidance.json", "avoidance", 2, 10)
    invocations = [{"command": "led-ros reproduce --tasks avoidance", "trained": 8, "wall_seconds": 90.0}]
    report = write_report(results, {"avoidance": demo}, tmp_path, invocations, quick=True).read_text()
    assert "## Obstacle avoidance (Floreano & Mondada 1994)" in report
    assert "## Claims of the paper" not in report
    assert "`led-ros reproduce --tasks avoidance` 1.5 min (8 runs trained)" in report
    for figure in ("boxplot_avoidance.png", "learning_avoidance.png", "trajectories_avoidance.png"):
        assert (tmp_path / "figures" / figure).stat().st_size > 1000
    assert "lateralisation" in results[0]["post"]


def test_a_recording_of_the_task_plots(tmp_path, run_cli):
    bag = tmp_path / "bag"
    done = run_cli("evaluate", "--task", "avoidance", "--controller", "demonstrator", "--trials", "2", "--record", bag,
                   timeout=300)
    assert done.returncode == 0, done.stderr
    plotted = run_cli("plot-bag", bag, "--out", tmp_path / "bag.png", timeout=300)
    assert plotted.returncode == 0, plotted.stderr
    assert (tmp_path / "bag.png").stat().st_size > 1000


# --- The node graph -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def context():
    import rclpy
    from rclpy.context import Context

    from domains import domain_id

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id("avoidance"))
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def graph(context):
    from ros_graph import Graph

    g = Graph(context, "test_avoidance")
    yield g
    g.close()


def graph_reference(world: AvoidanceConfig, trials, command) -> float:
    """The pymunk engine driven as the graph drives it: IR through float32, wheels -> Twist ->
    wheels; the trial's fitness."""
    from led_ros import messages as m

    engine = SPEC.pymunk_engine_class()(world)
    obs = engine.reset(trials, 0)
    for _ in range(world.trial_steps):
        v, w = m.wheels_to_twist(*command(obs.astype(np.float32).astype(np.float64)), world.axle)
        obs, _, _, truncated, _ = engine.step(m.twist_to_wheels(v, w, world.axle, world.max_wheel_speed))
        if truncated:
            break
    return float(engine.fitness)


@pytest.mark.graph
def test_sim_and_demonstrator_nodes_run_the_task(graph):
    from led_ros.nodes.demonstrator import DemonstratorNode
    from led_ros.nodes.sim import SimNode

    seed, index, steps = 4, 1, 200
    world = AvoidanceConfig(trial_steps=steps)
    sim = graph.add(SimNode, task="avoidance", trial_seed=seed, trial_index=index, trial_steps=steps,
                    autostart=False, resend_period=0.0)
    graph.add(DemonstratorNode, task="avoidance", drive=True)
    graph.connected(sim)
    state, result, _ = graph.episode()
    assert (result["task"], result["trial"], result["steps"], result["reason"]) == ("avoidance", index, steps,
                                                                                   "truncated")
    policy = SPEC.demonstrator_policy(world)
    assert result["fitness"] == graph_reference(world, make_trials(world, seed, 1, index), policy)
    own = SPEC.fast_engine(world, SHAPE).evaluate_demonstrator(make_trials(world, seed, index + 1))[index]
    assert result["fitness"] == pytest.approx(own, abs=1e-4)  # the float32 IR of the graph
    assert state["task"] == "avoidance" and len(state["observation"]) == 6


@pytest.mark.graph
def test_policy_node_runs_a_controller_of_the_task(graph, tmp_path):
    from led_ros.nodes.policy import PolicyNode
    from led_ros.nodes.sim import SimNode

    params = np.random.default_rng(8).standard_normal(SHAPE.n_params)
    params[-2:] += 1.0
    path = tmp_path / "net.npz"
    save_controller(path, Controller(params, SHAPE, "avoidance", "e", 0, 0.0, RunConfig(task="avoidance").resolved()))
    seed, steps = 6, 200
    world = AvoidanceConfig(trial_steps=steps)
    sim = graph.add(SimNode, task="avoidance", trial_seed=seed, trial_index=0, trial_steps=steps, autostart=False,
                    resend_period=0.0)
    graph.add(PolicyNode, controller=str(path))
    graph.connected(sim)
    _, result, _ = graph.episode()
    network = NetworkPolicy(SHAPE, params)
    expected = graph_reference(world, make_trials(world, seed, 1, 0),
                               lambda ir: tuple(network.wheel_speeds(ir, world.max_wheel_speed)))
    assert (result["fitness"], result["steps"]) == (expected, steps)
