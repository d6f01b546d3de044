"""The Gymnasium face of every task (``led_ros.gym``): Gymnasium's checker, and parity with the engines.

One parametrised suite over the registry, as Gymnasium's own test of its registered environments
runs ``check_env`` on each.  Parity: a controller driven through the environment, one step at a
time, earns as its return the fitness that the fast engine's ``evaluate`` gives the same
controller on the same trial, to the bit, in as many steps; and what the pymunk engine gives,
within the engines' parity tolerance (test/test_engine_parity.py, test/test_positioning_parity.py).
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from conftest import GRADED_POSITIONING
from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.core.netkernels import forward_into
from led_ros.core.network import NetworkShape
from led_ros.gym import ENV_IDS, TaskEnv, TaskVectorEnv
from led_ros.tasks import TASK_NAMES, get_task
from led_ros.worlds.drive import output_to_speed

SEED = 7  # the trial set (SEED,): what `led-ros evaluate --seed 7` scores
TRIALS = 3
# Positioning scored against the starting distance, so that N(0, 1) networks score above 0 (with
# the calibrated 5 cm scale they all score 0, and a return of 0 would tell nothing).
GRADED = {"positioning": GRADED_POSITIONING}

Policy = Callable[[np.ndarray, Any], np.ndarray]


def graded_world(task: str) -> Any:
    return dataclasses.replace(get_task(task).world(), **GRADED.get(task, {}))


def network_policy(shape: NetworkShape, params: np.ndarray, vmax: float) -> Policy:
    """The wheel speeds a network of ``shape`` commands, computed as the fast engine computes them."""
    hidden, out = np.empty(shape.n_hidden), np.empty(2)
    nonzero = np.empty(shape.n_inputs, dtype=np.int64)

    def act(obs: np.ndarray, env: Any) -> np.ndarray:
        forward_into(params, obs, hidden, out, nonzero)
        return np.array([output_to_speed(out[0], vmax), output_to_speed(out[1], vmax)])

    return act


def demonstrator(obs: np.ndarray, env: Any) -> np.ndarray:
    return env.unwrapped.demonstrator_action()


def run_episode(env: Any, act: Policy, trial: int) -> tuple[float, int, bool, list[np.ndarray]]:
    """(return, steps, terminated, the actions taken) of trial ``trial`` of the set (SEED,)."""
    obs, _ = env.reset(seed=SEED, options={"trial": trial})
    total, actions = 0.0, []
    while True:
        actions.append(act(obs, env))
        obs, reward, terminated, truncated, _ = env.step(actions[-1])
        total += reward
        if terminated or truncated:
            assert terminated != truncated
            return total, len(actions), terminated, actions


@pytest.mark.parametrize("task", TASK_NAMES)
def test_every_task_passes_gymnasiums_checker(task: str) -> None:
    env = gymnasium.make(ENV_IDS[task])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning of the checker fails the test, as in Gymnasium's own
        check_env(env.unwrapped)
    assert env.observation_space.shape == (get_task(task).world().network_inputs,)
    vmax = get_task(task).world().max_wheel_speed
    np.testing.assert_array_equal(env.action_space.high, [vmax, vmax])
    np.testing.assert_array_equal(env.action_space.low, [-vmax, -vmax])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_networks_score_through_the_env_what_evaluate_gives(task: str) -> None:
    spec, world = get_task(task), graded_world(task)
    shape = NetworkShape(world.network_inputs, 6, 2)
    params = np.random.default_rng(SEED).standard_normal((2, shape.n_params))
    fitness, steps = spec.fast_engine(world, shape).evaluate_with_steps(params, spec.make_trials(world, SEED, TRIALS))
    assert fitness.std() > 0  # the returns below tell the trials and networks apart
    env = gymnasium.make(ENV_IDS[task], world=world)
    for p in range(len(params)):
        for k in range(TRIALS):
            total, n, _, _ = run_episode(env, network_policy(shape, params[p], world.max_wheel_speed), k)
            assert (total, n) == (fitness[p, k], steps[p, k]), (p, k)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_demonstrator_scores_through_the_env_what_evaluate_gives(task: str) -> None:
    """The expert's actions (``demonstrator_action``) are the demonstrator's at every state."""
    spec, world = get_task(task), get_task(task).world()
    trials = spec.make_trials(world, SEED, TRIALS)
    engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
    fitness, rollout = engine.evaluate_demonstrator(trials), engine.rollout(None, trials)
    env = gymnasium.make(ENV_IDS[task])
    for k in range(TRIALS):
        total, n, terminated, actions = run_episode(env, demonstrator, k)
        assert total == fitness[k] > 0
        np.testing.assert_array_equal(actions, rollout.teaching[k, :n])
        assert terminated == bool(getattr(rollout, "terminated", np.zeros(TRIALS, bool))[k])


def test_a_trained_controller_scores_through_the_env_what_evaluate_gives(trained_controller: Path) -> None:
    loaded = load_controller(trained_controller)
    world = from_dict(RunConfig, loaded.config).world
    spec = get_task(loaded.task)
    fitness = spec.fast_engine(world, loaded.shape).evaluate(loaded.params[None], spec.make_trials(world, SEED, 4))[0]
    env = gymnasium.make(ENV_IDS[loaded.task], world=world)
    returns = [run_episode(env, network_policy(loaded.shape, loaded.params, world.max_wheel_speed), k)[0]
               for k in range(4)]
    assert returns == fitness.tolist()
    # The paper's fitness of a controller is the mean over an evaluation's trials: of the returns.
    assert np.mean(returns) == fitness.mean()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_returns_agree_with_the_pymunk_engine(task: str) -> None:
    spec, world = get_task(task), graded_world(task)
    shape = NetworkShape(world.network_inputs, 6, 2)
    params = np.random.default_rng(SEED).standard_normal(shape.n_params)
    trials = spec.make_trials(world, SEED, TRIALS)
    pymunk_engine = spec.pymunk_engine_class()(world)
    env = gymnasium.make(ENV_IDS[task], world=world)
    for policy, (p, s) in ((network_policy(shape, params, world.max_wheel_speed), (params, shape)),
                           (demonstrator, (None, None))):
        returns = [run_episode(env, policy, k)[0] for k in range(TRIALS)]
        # 1e-9: the engines' parity bound on a fitness (positioning's, of poses 1e-9 apart)
        np.testing.assert_allclose(returns, pymunk_engine.evaluate(p, s, trials), rtol=0.0, atol=1e-9)


def test_reset_follows_the_trial_contract() -> None:
    """Positioning's first observation (its camera sees red and blue) tells its trials apart."""
    env = TaskEnv("positioning")
    spec, world = get_task("positioning"), get_task("positioning").world()
    engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
    readings = engine.rollout(None, spec.make_trials(world, SEED, 3)).ir[:, 0]
    assert len({row.tobytes() for row in readings}) == 3
    obs, info = env.reset(seed=SEED)
    assert info["trial"] == 0
    np.testing.assert_array_equal(obs, readings[0])
    for k in (1, 2):  # without a seed, the set's next trial
        obs, info = env.reset()
        assert info["trial"] == k
        np.testing.assert_array_equal(obs, readings[k])
    np.testing.assert_array_equal(env.reset(seed=SEED, options={"trial": 1})[0], readings[1])
    np.testing.assert_array_equal(env.reset(options={"trial": 2})[0], readings[2])  # the same set


@pytest.mark.parametrize("options", [{"trial": -1}, {"trial": 1.5}, {"trial": True}, {"trials": 2}])
def test_bad_reset_options_are_refused(options: dict) -> None:
    with pytest.raises(ValueError, match="trial"):
        TaskEnv("exploration").reset(seed=1, options=options)


def test_bad_actions_and_steps_out_of_turn_are_refused() -> None:
    env = TaskEnv("exploration", world=dataclasses.replace(get_task("exploration").world(), trial_steps=2))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=1)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    env.step(np.zeros(2))
    assert env.step(np.zeros(2))[3]  # truncated at trial_steps
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_vector_env_runs_the_set_trial_after_trial(task: str) -> None:
    """N robots on trials 0..N-1; each ended trial is followed, at the next step (next-step
    autoreset: reward 0), by the set's next trial, and every return is evaluate's fitness."""
    spec = get_task(task)
    world = dataclasses.replace(spec.world(), trial_steps=150)  # short, so positioning's end both ways
    n, trials = 4, spec.make_trials(world, SEED, 8)
    engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
    fitness = engine.evaluate_demonstrator(trials)
    env = gymnasium.make_vec(ENV_IDS[task], num_envs=n, vectorization_mode="vector_entry_point", world=world)
    assert isinstance(env.unwrapped, TaskVectorEnv)
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=SEED)
    np.testing.assert_array_equal(info["trial"], np.arange(n))
    returns, done, finished = np.zeros(n), np.zeros(n, dtype=bool), {}
    ends = set()
    while not set(range(8)) <= finished.keys():
        trial = info["trial"].copy()
        obs, rewards, terminated, truncated, info = env.step(info["demonstrator_action"])
        assert obs.shape == (n, world.network_inputs) and env.observation_space.contains(obs)
        assert np.all(rewards[done] == 0.0) and np.all(info["trial"][done] > trial[done])
        returns = np.where(done, 0.0, returns + rewards)
        done = terminated | truncated
        for j in np.flatnonzero(done):
            finished[int(trial[j])] = returns[j]
            ends.add(bool(terminated[j]))
    assert [finished[k] for k in range(8)] == fitness.tolist()
    if task == "positioning":
        assert ends == {True, False}  # touching red, and time running out


@pytest.mark.parametrize("task", TASK_NAMES)
def test_returns_are_the_fitness_to_the_bit_over_many_trials(task: str) -> None:
    """256 demonstrator episodes at once.  Summing the increments of the fitness instead (F_t -
    F_t-1, not F_t minus the return so far) missed the last bit in 7 of positioning's 256."""
    spec, world, n = get_task(task), get_task(task).world(), 256
    engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
    fitness = engine.evaluate_demonstrator(spec.make_trials(world, 3, n))
    env = TaskVectorEnv(n, task)
    _, info = env.reset(seed=3)
    returns, live = np.zeros(n), np.ones(n, dtype=bool)
    while live.any():
        _, rewards, terminated, truncated, info = env.step(info["demonstrator_action"])
        returns = np.where(live, returns + rewards, returns)
        live &= ~(terminated | truncated)
    np.testing.assert_array_equal(returns, fitness)


def test_importing_nothing_but_gymnasium_finds_the_envs_by_module() -> None:
    """Gymnasium 1.x loads no plugins: ``module:id`` imports led_ros.gym, which registers the ids."""
    code = ("import gymnasium, sys; env = gymnasium.make('led_ros.gym:led_ros/Exploration-v0'); "
            "print(sorted(i for i in gymnasium.registry if i.startswith('led_ros/')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[0] == str(sorted(ENV_IDS.values()))
    assert ENV_IDS == {name: f"led_ros/{name.capitalize()}-v0" for name in TASK_NAMES}


def test_the_examples_of_docs_gym_run() -> None:
    """docs/gym.md's Python blocks, run as written: the demonstrator's episode, and a vector step."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "gym.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```$", text, re.M | re.S)
    assert len(blocks) == 2
    spec, world = get_task("exploration"), get_task("exploration").world()
    expected = spec.fast_engine(world, NetworkShape(6, 6, 2)).evaluate_demonstrator(spec.make_trials(world, 1, 1))
    scope: dict[str, Any] = {}
    exec(compile(blocks[0], "docs/gym.md", "exec"), scope)
    assert scope["total"] == scope["info"]["fitness"] == expected[0]
    exec(compile(blocks[1], "docs/gym.md", "exec"), scope)
    assert scope["rewards"].shape == (64,) and scope["obs"].shape == (64, 32)
