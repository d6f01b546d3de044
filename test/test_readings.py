"""The readings of the paper's open choices (issue 9), each on a small case computed independently.

The oracle is the numpy reference network (``led_ros.core.network``) fed with the patterns of a
recorded demonstrator rollout: with the demonstrator driving (offline), what the backprop pass
sees does not depend on the network, so the expected S_d of every ``ed.accumulation`` can be
computed here without the engine's learning kernels.  The wiring tests pin who drives, who
teaches and how S_d reaches the xNES update, so that a reading that never reaches xNES cannot
pass for a result.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import GRADED_POSITIONING, tiny
from led_ros.config import load_run_config
from led_ros.core import conditions as conditions_module
from led_ros.core.conditions import Demonstration, make_condition
from led_ros.core.network import backprop_batch, backprop_online, mean_squared_error
from led_ros.core.patterns import Driver
from led_ros.core.training import train
from led_ros.core.xnes import XNES, XNESParams, utilities
from led_ros.errors import UsageError
from led_ros.tasks import make_task, tasks_wrapped

LR = 0.2


def tiny_ed(task: str = "exploration", **overrides):
    data = tiny(condition="ed", task=task, **overrides)
    if task == "positioning":
        data["world"] = {**GRADED_POSITIONING, "trial_steps": 60, "trials_per_evaluation": 3}
    return load_run_config(None, data)


def started(config):
    task = make_task(config)
    condition = make_condition(config, task)
    condition.start()
    return task, condition


def demonstrator_patterns(task, trials):
    """Per trial, the (inputs, targets) the demonstrator experiences while it drives."""
    rollout = task.engine.rollout(None, trials)
    vmax = task.world.max_wheel_speed
    return [(rollout.ir[t], 0.5 * (rollout.teaching[t] / vmax + 1.0)) for t in range(len(trials))]


# --- reading 1 to 3: how S_d is made (ed.accumulation) -----------------------------------------

@pytest.mark.parametrize("accumulation", ["trial-mean", "sum", "mean", "sequential", "sequential-batch"])
def test_special_sample_matches_the_numpy_reference(accumulation):
    task, ed = started(tiny_ed(ed={"accumulation": accumulation}))
    trials = ed.backprop_trials(1)
    ind = ed.optimizer.mean.copy()
    patterns = demonstrator_patterns(task, trials)
    shape = task.shape
    n_patterns = sum(len(x) for x, _ in patterns)
    if accumulation == "sequential":  # one copy, pattern by pattern, across the trials in order
        expected, sq = ind.copy(), 0.0
        for x, y in patterns:
            for k in range(len(x)):  # the error of each pattern just before its own update
                sq += 2 * mean_squared_error(shape, expected, x[k:k + 1], y[k:k + 1])
                expected = backprop_online(shape, expected, x[k:k + 1], y[k:k + 1], LR)
        expected_mse = sq / (2 * n_patterns)
    elif accumulation == "sequential-batch":  # each trial's mean change applied before the next
        expected, sq = ind.copy(), 0.0
        for x, y in patterns:
            sq += mean_squared_error(shape, expected, x, y) * len(x)
            expected = expected + backprop_batch(shape, expected, x, y, LR) / len(x)
        expected_mse = sq / n_patterns
    else:  # every change computed at ind
        changes = [backprop_batch(shape, ind, x, y, LR) for x, y in patterns]
        n = [len(x) for x, _ in patterns]
        w = {"trial-mean": sum(c / k for c, k in zip(changes, n)), "sum": sum(changes),
             "mean": sum(changes) / sum(n)}[accumulation]
        expected = ind + w  # plus: S_d moves toward the demonstration
        expected_mse = sum(mean_squared_error(shape, ind, x, y) * len(x) for x, y in patterns) / n_patterns
    special, mse = ed.special_sample(trials)
    np.testing.assert_allclose(special, expected, rtol=0, atol=1e-9)
    assert mse == pytest.approx(expected_mse, rel=1e-9)
    assert not np.allclose(special, ind)
    assert ed.demo_steps == n_patterns
    ed.special_sample(trials)
    assert ed.demo_steps == 2 * n_patterns  # the steps add up over iterations


def test_readings_differ_from_each_other():
    """Every reading is a different S_d: none silently falls back to another."""
    made = {}
    for accumulation in ("trial-mean", "sum", "mean", "sequential", "sequential-batch"):
        _, ed = started(tiny_ed(ed={"accumulation": accumulation}))
        made[accumulation] = ed.special_sample(ed.backprop_trials(1))[0]
    names = list(made)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not np.allclose(made[a], made[b]), (a, b)


def test_sequential_batch_passes_one_trial_at_a_time():
    config = tiny_ed(ed={"accumulation": "sequential-batch"})
    task, spy = spied(config)
    ed = make_condition(config, task)
    ed.start()
    ed.special_sample(ed.backprop_trials(1))
    lengths = [len(call[1][1]) for call in spy.calls if call[0] == "batch_updates"]
    assert lengths == [1, 1, 1]


def test_sequential_batch_equals_trial_mean_for_one_trial():
    """With one trial the two batch readings are the same update (with three they differ, above)."""
    one = {}
    for accumulation in ("trial-mean", "sequential-batch"):
        _, ed = started(tiny_ed(ed={"accumulation": accumulation, "trials": 1}))
        one[accumulation] = ed.special_sample(ed.backprop_trials(1))[0]
    np.testing.assert_array_equal(one["trial-mean"], one["sequential-batch"])


@pytest.mark.parametrize("demonstration, driver", [("offline", Driver.DEMONSTRATOR), ("online", Driver.NETWORK)])
@pytest.mark.parametrize("task_name", ["exploration", "positioning"])
def test_sequential_is_d_training_of_a_copy_with_the_right_driver(task_name, demonstration, driver):
    task, ed = started(tiny_ed(task_name, ed={"accumulation": "sequential", "demonstration": demonstration}))
    trials = ed.backprop_trials(1)
    ind = ed.optimizer.mean.copy()
    special, mse = ed.special_sample(trials)
    learned = task.engine.train_online(ind, trials, LR, driver)
    other = task.engine.train_online(ind, trials, LR, Driver.NETWORK if driver == Driver.DEMONSTRATOR
                                     else Driver.DEMONSTRATOR)
    np.testing.assert_array_equal(special, learned.params)
    assert mse == learned.mse
    assert not np.allclose(special, other.params)
    np.testing.assert_array_equal(ed.optimizer.mean, ind)  # the centre itself is not trained


@pytest.mark.parametrize("accumulation", ["sequential", "sequential-batch", "trial-mean"])
def test_e_and_ds_learning_rate_is_its_own_not_ds(accumulation):
    """ed.learning_rate and demonstration.learning_rate share the paper's 0.2: set apart, S_d is
    made at ed's, for every reading (issue 33: a twin knob swapped was caught by nothing)."""
    rates = {"ed": {"accumulation": accumulation, "learning_rate": 0.3}, "demonstration": {"learning_rate": 0.05}}
    _, ed = started(tiny_ed(**rates))
    special, _ = ed.special_sample(ed.backprop_trials(1))
    _, same = started(tiny_ed(ed={"accumulation": accumulation, "learning_rate": 0.3},
                              demonstration={"learning_rate": 0.7}))
    np.testing.assert_array_equal(special, same.special_sample(same.backprop_trials(1))[0])  # D's rate plays no part
    _, other = started(tiny_ed(ed={"accumulation": accumulation, "learning_rate": 0.05}))
    assert not np.allclose(special, other.special_sample(other.backprop_trials(1))[0])


@pytest.mark.parametrize("condition", ["d-offline", "d-online"])
def test_ds_learning_rate_is_its_own_not_e_and_ds(condition):
    def trained(demonstration_rate: float, ed_rate: float) -> np.ndarray:
        _, d = started(load_run_config(None, tiny(condition=condition,
                                                  demonstration={"learning_rate": demonstration_rate},
                                                  ed={"learning_rate": ed_rate})))
        d.iterate(1)
        return d.params

    np.testing.assert_array_equal(trained(0.05, 0.3), trained(0.05, 0.9))
    assert not np.allclose(trained(0.05, 0.3), trained(0.3, 0.3))


def test_ed_trials_sets_the_backprop_pass_length():
    """ed.trials extends the iteration's trial set: the same first trials, then more of the set."""
    config = tiny_ed(ed={"trials": 5})
    task, ed = started(config)
    evaluation, backprop = ed.trials(1), ed.backprop_trials(1)
    assert len(evaluation) == 3 and len(backprop) == 5
    np.testing.assert_array_equal(backprop.start[:3], evaluation.start)
    np.testing.assert_array_equal(backprop.cylinders[:3], evaluation.cylinders)
    before = ed.demo_steps
    ed.iterate(1)
    assert ed.demo_steps - before == 5 * config.world.trial_steps
    assert len(ed.backprop_trials(1, evaluation)) == 5  # a longer pass builds its own set
    _, default = started(tiny_ed())
    assert len(default.backprop_trials(1)) == 3
    own = default.trials(1)
    assert default.backprop_trials(1, own) is own  # the same set: the one the caller built, not a rebuild


# --- reading 3: the utilities -------------------------------------------------------------------

def test_baseline_utilities_by_hand():
    a, b = math.log(3.0), math.log(3.0) - math.log(2.0)  # ln(4/2 + 1) - ln k for k = 1, 2; zero after
    paper = [a / (a + b), b / (a + b), 0.0, 0.0]
    np.testing.assert_allclose(utilities(4), paper, rtol=0, atol=1e-15)
    np.testing.assert_allclose(utilities(4, "baseline"), [u - 0.25 for u in paper], rtol=0, atol=1e-15)
    assert abs(utilities(17, "baseline").sum()) < 1e-15
    with pytest.raises(ValueError, match="utility"):
        utilities(4, "canonical")


@pytest.mark.parametrize("variant", ["paper", "baseline"])
def test_tell_uses_the_configured_utilities(variant):
    """One 1-D xNES step by hand: ind' = ind + sum_k u_k s_(k) (expm(0) = 1), cov' = eta sum u (s^2 - 1)."""
    params = XNESParams(popsize=4, eta_ind=1.0, eta_cov=0.1, utility=variant)
    opt = XNES(np.array([0.5]), params, np.random.default_rng(3))
    samples = opt.ask()
    s = samples[:, 0] - 0.5
    fitness = np.array([1.0, 4.0, 2.0, 3.0])  # ranks: sample 1, 3, 2, 0
    ranked = s[[1, 3, 2, 0]]
    u = utilities(4, variant)
    opt.tell(fitness)
    assert opt.mean[0] == pytest.approx(0.5 + u @ ranked, abs=1e-14)
    assert opt.cov[0, 0] == pytest.approx(0.1 * (u @ (ranked ** 2 - 1.0)), abs=1e-14)


def test_utility_reaches_the_condition():
    config = load_run_config(None, tiny(condition="e", xnes={"initial_candidates": 8, "utility": "baseline"}))
    _, e = started(config)
    assert e.optimizer.params.utility.value == "baseline"


# --- the wiring: who drives, who teaches, and how S_d reaches the update ------------------------

class Spy:
    """An engine that delegates to the real one and records every call."""

    def __init__(self, engine):
        self.engine = engine
        self.calls: list[tuple[str, tuple, dict]] = []

    def __getattr__(self, name):
        attribute = getattr(self.engine, name)
        if not callable(attribute):
            return attribute

        def recorded(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return attribute(*args, **kwargs)

        return recorded


def spied(config):
    task = make_task(config)
    spy = Spy(task.engine)
    return dataclasses.replace(task, engine=spy), spy


@pytest.mark.parametrize("condition, driver", [("d-offline", Driver.DEMONSTRATOR), ("d-online", Driver.NETWORK)])
def test_d_conditions_drive_as_named(condition, driver):
    """d-online: the learner drives while it learns; d-offline: the demonstrator drives."""
    config = load_run_config(None, tiny(condition=condition))
    task, spy = spied(config)
    d = make_condition(config, task)
    d.start()
    params0 = d.params.copy()
    d.iterate(1)
    learned = [c for c in spy.calls if c[0] == "train_online"]
    assert len(learned) == 1 and learned[0][1][3] == driver
    np.testing.assert_array_equal(d.params, task.engine.engine.train_online(params0, d.trials(1), LR, driver).params)


@pytest.mark.parametrize("task_name", ["exploration", "positioning"])
def test_train_online_honours_its_driver(task_name):
    """With a learning rate far below a parameter's ulp nothing is learned, so the episode is the
    driver's own: the network's fitness with NETWORK, the demonstrator's with DEMONSTRATOR."""
    config = tiny_ed(task_name)
    task = make_task(config)
    trials = task.trials((1, 1, 1), 3)
    params = np.random.default_rng(0).standard_normal(task.shape.n_params)
    network = task.engine.train_online(params, trials, 1e-300, Driver.NETWORK)
    demonstrator = task.engine.train_online(params, trials, 1e-300, Driver.DEMONSTRATOR)
    np.testing.assert_array_equal(network.fitness, task.engine.evaluate(params[None], trials)[0])
    np.testing.assert_array_equal(demonstrator.fitness, task.engine.evaluate_demonstrator(trials))
    assert not np.array_equal(network.fitness, demonstrator.fitness)


@pytest.mark.parametrize("accumulation", ["trial-mean", "sequential", "sequential-batch"])
@pytest.mark.parametrize("special", ["extra", "replace"])
def test_special_sample_reaches_tell_ranked_second(monkeypatch, accumulation, special):
    """E&D tells xNES its S_d (not E's plain update), and S_d takes rank 2 with the right sign."""
    config = tiny_ed(ed={"accumulation": accumulation, "special": special})
    _, ed = started(config)
    told = []
    real_tell = XNES.tell
    real_inject = XNES.inject
    injected = []

    def tell(self, fitnesses):
        result = real_tell(self, fitnesses)
        told.append((np.array(fitnesses), result))
        return result

    monkeypatch.setattr(XNES, "tell", tell)
    monkeypatch.setattr(XNES, "inject", lambda self, x: injected.append(np.array(x)) or real_inject(self, x))
    expected_special, _ = ed.special_sample(ed.backprop_trials(1))
    ed.iterate(1)
    (fitnesses, result), = told
    (special_sample,) = injected
    np.testing.assert_array_equal(special_sample, expected_special)
    n = len(fitnesses) - 1  # the asked samples; the injected S_d is told last
    assert n == ed.optimizer.popsize - (special == "replace")
    assert result.order[1] == n  # the special sample's index, at rank 2
    assert result.utilities[n] == pytest.approx(utilities(n + 1)[1])
    assert result.s_special is not None


@pytest.mark.parametrize("special_rank", ["always-second", "second-unless-first"])
def test_special_sample_is_told_and_recorded_with_its_own_fitness(monkeypatch, special_rank):
    """S_d's fitness is its own evaluation: in the record, and in tell (which may rank it first).

    Positioning, whose fitness is continuous, so no random sample ties with S_d by chance."""
    config = tiny_ed("positioning", ed={"accumulation": "sequential", "special_rank": special_rank})
    task, ed = started(config)
    special, _ = ed.special_sample(ed.backprop_trials(1))
    own = float(task.engine.evaluate(special[None], ed.trials(1)).mean())
    told = []
    real_tell = XNES.tell
    monkeypatch.setattr(XNES, "tell", lambda self, f: told.append(np.array(f)) or real_tell(self, f))
    record, _ = ed.iterate(1)
    (fitnesses,) = told
    assert record.special == own == fitnesses[-1]  # the injected row is told last
    assert record.special not in fitnesses[:-1]  # a random sample's fitness is not taken for S_d's
    assert record.best == max(fitnesses)


def test_fitness_is_the_mean_over_trials():
    config = load_run_config(None, tiny(condition="e"))
    task = make_task(config)

    class Fixed:
        def evaluate_with_steps(self, params, trials):
            return np.array([[1.0, 2.0, 9.0], [4.0, 4.0, 4.0]]), np.full((2, 3), 7)

    e = make_condition(config, dataclasses.replace(task, engine=Fixed()))
    np.testing.assert_array_equal(e.evaluate(np.zeros((2, task.shape.n_params)), None), [4.0, 4.0])
    assert e.eval_steps == 42


@pytest.mark.parametrize("condition", ["e", "ed", "d-online", "d-then-e"])
def test_selection_candidates_include_the_final_network(tmp_path, condition):
    """The held-out selection scores the top training samples and the final centre (or D's net)."""
    config = load_run_config(None, tiny(condition=condition, iterations=4))
    spies = []

    def wrap(task):
        wrapped = dataclasses.replace(task, engine=Spy(task.engine))
        spies.append(wrapped.engine)
        return wrapped

    finals = []
    real_final = {cls: cls.final for cls in (conditions_module.Experience, Demonstration,
                                             conditions_module.DemonstrationThenExperience)}
    with tasks_wrapped(wrap):
        with pytest.MonkeyPatch.context() as patch:
            for cls, method in real_final.items():
                patch.setattr(cls, "final", lambda self, _m=method: finals.append(_m(self)) or finals[-1])
            train(config, tmp_path / "run", log=lambda _line: None)
    selection = [c for c in spies[0].calls if c[0] == "evaluate_with_steps"][-1]
    candidates, trials = selection[1]
    assert len(trials) == config.selection.trials
    assert len(candidates) == min(config.selection.candidates, config.iterations) + 1
    np.testing.assert_array_equal(candidates[-1], finals[-1])


# --- d-then-e ------------------------------------------------------------------------------------

@pytest.mark.parametrize("demonstration, d_condition", [("offline", "d-offline"), ("online", "d-online")])
def test_d_then_e_is_d_then_xnes_from_ds_network(demonstration, d_condition):
    iterations = 6
    base = tiny(iterations=iterations, d_then_e={"split": 0.5, "demonstration": demonstration})
    config = load_run_config(None, {**base, "condition": "d-then-e"})
    task = make_task(config)
    both = make_condition(config, task)
    both.start()
    d = make_condition(load_run_config(None, {**base, "condition": d_condition}), task)
    d.start()
    assert both.d_iterations == 3
    for iteration in range(1, 4):
        record_both, best_both = both.iterate(iteration)
        record_d, best_d = d.iterate(iteration)
        assert record_both == record_d
        np.testing.assert_array_equal(best_both, best_d)
    assert both.optimizer is None
    both.iterate(4)
    record, _ = both.iterate(5)
    assert both.optimizer is not None and both.optimizer.generation == 2
    assert record.demo_steps == d.demo_steps  # no demonstration in the xNES phase
    assert record.eval_steps > d.eval_steps
    # The xNES phase began at D's network: its first samples were drawn around it.
    restarted = make_condition(config, task)
    restarted.start_from(d.final())
    np.testing.assert_array_equal(restarted.optimizer.mean, d.final())


@pytest.mark.parametrize("split, iterations, expected", [(0.5, 6, 3), (0.99, 4, 3), (0.1, 4, 1), (0.6, 2, 1)])
def test_d_then_e_phase_lengths(split, iterations, expected):
    config = load_run_config(None, tiny(condition="d-then-e", iterations=iterations, d_then_e={"split": split}))
    assert make_condition(config, make_task(config)).d_iterations == expected


def test_d_then_e_final_is_ds_network_until_xnes_starts():
    config = load_run_config(None, tiny(condition="d-then-e", iterations=4))
    both = make_condition(config, make_task(config))
    both.start()
    both.iterate(1)
    np.testing.assert_array_equal(both.final(), both.phase_d.params)
    both.iterate(2)
    both.iterate(3)
    np.testing.assert_array_equal(both.final(), both.optimizer.mean)


class Stop(Exception):
    pass


@pytest.mark.parametrize("stop_after", [1, 4])  # in the D phase, and in the xNES phase
def test_d_then_e_resumes_bit_identical_in_either_phase(tmp_path, stop_after):
    config = load_run_config(None, tiny(condition="d-then-e", iterations=6))
    quiet = lambda _line: None  # noqa: E731
    train(config, tmp_path / "whole", log=quiet)

    def stop(record, _params):
        if record.iteration == stop_after:
            raise Stop

    with pytest.raises(Stop):
        train(config, tmp_path / "resumed", log=quiet, on_iteration=stop)
    train(config, tmp_path / "resumed", log=quiet)
    for name in ("progress.csv", "best.npz"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "resumed" / name).read_bytes(), name


def test_d_then_e_split_is_validated():
    with pytest.raises(UsageError, match="d_then_e.split"):
        load_run_config(None, tiny(condition="d-then-e", d_then_e={"split": 1.0}))
    with pytest.raises(UsageError, match="iterations >= 2"):
        load_run_config(None, tiny(condition="d-then-e", iterations=1))
    with pytest.raises(UsageError, match="ed.accumulation"):
        load_run_config(None, tiny(ed={"accumulation": "sequentially"}))
    with pytest.raises(UsageError, match="xnes.utility"):
        load_run_config(None, tiny(xnes={"utility": "canonical"}))
    with pytest.raises(UsageError, match="ed.trials"):
        load_run_config(None, tiny(ed={"trials": -1}))


# --- E&D from a recording: each recorded episode plays a trial's part --------------------------

@pytest.mark.parametrize("accumulation", ["trial-mean", "sum", "mean", "sequential", "sequential-batch"])
def test_recorded_special_sample_matches_the_numpy_reference(monkeypatch, accumulation):
    from led_ros.bags.rollouts import Demonstrations

    config = tiny_ed(ed={"accumulation": accumulation, "learning_rate": 0.3})
    task, ed = started(config)
    rng = np.random.default_rng(8)
    episodes = [(rng.uniform(0, 1, (n, 6)), rng.uniform(0, 1, (n, 2))) for n in (7, 3, 5)]
    ed.recorded = Demonstrations("synthetic", tuple(x for x, _ in episodes), tuple(y for _, y in episodes), ())
    ind, shape, lr = ed.optimizer.mean.copy(), task.shape, 0.3
    if accumulation == "sequential":
        expected = ind.copy()
        for x, y in episodes:
            expected = backprop_online(shape, expected, x, y, lr)
    elif accumulation == "sequential-batch":
        expected = ind.copy()
        for x, y in episodes:
            expected = expected + backprop_batch(shape, expected, x, y, lr) / len(x)
    else:
        changes = [backprop_batch(shape, ind, x, y, lr) for x, y in episodes]
        expected = ind + {"trial-mean": sum(c / len(x) for c, (x, _) in zip(changes, episodes)),
                          "sum": sum(changes), "mean": sum(changes) / 15}[accumulation]
    special, mse = ed.special_sample(ed.backprop_trials(1))
    np.testing.assert_allclose(special, expected, rtol=0, atol=1e-12)
    all_x, all_y = np.concatenate([x for x, _ in episodes]), np.concatenate([y for _, y in episodes])
    if accumulation != "sequential":  # the error of ind on the recording (sequential: of each pattern as met)
        assert mse == pytest.approx(mean_squared_error(shape, ind, all_x, all_y), rel=1e-12)
    assert ed.demo_steps == 15


def test_recording_reaches_the_conditions(monkeypatch, tmp_path):
    """demonstration.recording is read with the run's task and world, for d-offline and E&D."""
    import led_ros.bags.rollouts as rollouts

    pairs = rollouts.Demonstrations("rec", (np.zeros((2, 6)),), (np.zeros((2, 2)),), ("2 pairs from rec",))
    calls = []
    monkeypatch.setattr(rollouts, "demonstration_pairs", lambda *args, **_kwargs: calls.append(args) or pairs)
    for condition in ("d-offline", "ed"):
        config = load_run_config(None, tiny(condition=condition, demonstration={"recording": str(tmp_path)}))
        task = make_task(config)
        made = make_condition(config, task)
        assert made.recorded is pairs and made.notes == ("2 pairs from rec",)
        assert calls[-1] == (str(tmp_path), "exploration", task.world)


# --- xNES settings reach the optimizer -----------------------------------------------------------

def started_search(config):
    """The optimizer of a condition that searches, started at the origin."""
    condition = make_condition(config, make_task(config))
    condition.start_from(np.zeros(condition.task.shape.n_params))
    return condition.optimizer


@pytest.mark.parametrize("condition", ["e", "ed", "d-then-e"])
def test_xnes_settings_reach_the_optimizer(condition):
    from led_ros.core.xnes import default_eta_cov

    config = load_run_config(None, tiny(condition=condition, xnes={"initial_candidates": 8, "eta_cov": "paper",
                                                                   "eta_ind": 0.7, "popsize": 9,
                                                                   "utility": "baseline"}))
    params = started_search(config).params
    assert (params.popsize, params.eta_ind, params.utility.value) == (9, 0.7, "baseline")
    assert params.eta_cov == default_eta_cov("paper", 56, 16) == 0.125
    shipped = load_run_config(None, tiny(condition=condition, xnes={"initial_candidates": 8}))
    params = started_search(shipped).params
    assert params.popsize == 16 and params.eta_cov == pytest.approx(0.5 / 56)  # authors-code: 0.5 min(1/4, 1/p)


@pytest.mark.parametrize("condition", ["e", "ed"])
def test_an_iterations_best_is_its_fittest_sample(monkeypatch, condition):
    """The record's best, and the parameters archived for selection, are the fittest of the samples
    told to xNES (S_d included), not any other one."""
    config = load_run_config(None, tiny(condition=condition, task="positioning",
                                        world={"trial_steps": 60, "trials_per_evaluation": 3}))
    _, cond = started(config)
    told = []
    real_tell = XNES.tell
    monkeypatch.setattr(XNES, "tell", lambda self, f: told.append(np.array(f)) or real_tell(self, f))
    samples_seen = []
    real_ask = XNES.ask
    monkeypatch.setattr(XNES, "ask", lambda self, n=None: samples_seen.append(real_ask(self, n)) or samples_seen[-1])
    for iteration in (1, 2):
        record, best = cond.iterate(iteration)
        values, everyone = told[-1], samples_seen[-1]  # S_d (ed) is the last row of both
        assert len(values) == len(everyone) == 20 + (condition == "ed")  # positioning: lambda 20
        assert record.best == values.max() and record.mean == pytest.approx(values.mean())
        np.testing.assert_array_equal(best, everyone[int(np.argmax(values))])
