"""CMA-ES from pycma under the optimizer protocol (led_ros.core.cma), and the protocol's registry."""

from __future__ import annotations

import os
from pathlib import Path

import cma
import numpy as np
import pytest

from led_ros.config import load_run_config
from led_ros.core.cma import CMA, _Normals
from led_ros.core.optimizer import OPTIMIZER_NAMES, SpecialRank, get_optimizer, ranking
from led_ros.core.xnes import XNES
from led_ros.errors import UsageError

P = 7


def config(**cma_options):
    return load_run_config(None, {"optimizer": "cma", "cma": cma_options})


def made(seed: int = 1, rank: SpecialRank = SpecialRank.ALWAYS_SECOND, extra_rows: int = 0, **options) -> CMA:
    return CMA(np.full(P, 0.5), config(**options), np.random.default_rng(seed), rank, extra_rows)


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum(x**2, axis=1)


def test_the_registry_makes_each_optimizer():
    assert OPTIMIZER_NAMES == ("xnes", "cma")
    assert get_optimizer("cma") is CMA
    assert get_optimizer("xnes") == XNES.from_config
    with pytest.raises(KeyError, match="valid optimizers: xnes, cma"):
        get_optimizer("pso")


def test_an_unknown_optimizer_is_refused_in_one_line():
    with pytest.raises(UsageError, match=r"^unknown optimizer 'pso'; valid choices: xnes, cma$"):
        load_run_config(None, {"optimizer": "pso"})
    with pytest.raises(UsageError, match="cma.sigma0 must be > 0"):
        config(sigma0=0.0)
    with pytest.raises(UsageError, match="cma.popsize must be 0"):
        config(popsize=1)


def test_defaults_are_pycmas_own():
    """popsize: pycma's default for the same dimension (with nothing injected); sigma0 1."""
    es = cma.CMAEvolutionStrategy(np.zeros(212), 1.0, {"verbose": -9, "verb_log": 0, "seed": np.nan})
    optimizer = CMA(np.zeros(212), config(), np.random.default_rng(0), SpecialRank.ALWAYS_SECOND, 0)
    assert optimizer.popsize == es.popsize == 20
    with pytest.raises(ValueError, match=r"draws 10 rows a generation \(10 new ones and 0 injected\)"):
        made(extra_rows=1).ask()  # E&D's "extra" population has room for its injected S_d, which it needs
    assert float(optimizer._es.sigma) == 1.0


def test_without_injection_it_is_pycmas_own_cycle():
    """Ranks in place of fitness values change nothing pycma does: the same samples and means as
    pycma told the (negated) fitness, generation after generation."""
    rng = np.random.default_rng(3)
    es = cma.CMAEvolutionStrategy(np.full(P, 0.5), 1.0, {"seed": np.nan, "randn": _Normals(rng), "verbose": -9,
                                                         "verb_log": 0, "popsize": made().popsize})
    ours = made(seed=3)
    for _ in range(6):
        theirs = es.ask()
        mine = ours.ask()
        np.testing.assert_array_equal(mine, np.array(theirs))
        es.tell(theirs, sphere(np.array(theirs)).tolist())
        ours.tell(-sphere(mine))
        np.testing.assert_array_equal(ours.mean, es.mean)
    assert ours.generation == 6


@pytest.mark.parametrize("rank, fitness, place", [
    (SpecialRank.ALWAYS_SECOND, 1e9, 1), (SpecialRank.ALWAYS_SECOND, -1e9, 1),
    (SpecialRank.SECOND_UNLESS_FIRST, 1e9, 0), (SpecialRank.SECOND_UNLESS_FIRST, -1e9, 1)])
def test_an_injected_sample_is_the_last_row_and_ranked_by_the_rule(monkeypatch, rank, fitness, place):
    optimizer = made(rank=rank, extra_rows=1)
    x = np.linspace(-1.0, 1.0, P)
    optimizer.inject(x)
    rows = optimizer.ask()
    assert rows.shape == (optimizer.popsize + 1, P)
    np.testing.assert_array_equal(rows[-1], x)  # exactly the sample given (pycma's force=True)
    told = []
    real_tell = cma.CMAEvolutionStrategy.tell
    monkeypatch.setattr(cma.CMAEvolutionStrategy, "tell",
                        lambda es, solutions, values: told.append((solutions, values)) or real_tell(es, solutions,
                                                                                                     values))
    f = np.append(np.arange(optimizer.popsize, dtype=float), fitness)
    optimizer.tell(f)
    (solutions, values), = told
    np.testing.assert_array_equal(solutions[0], x)  # pycma's own order: the injected solution first
    assert values[0] == place  # pycma minimises: rank 0 is the best
    assert sorted(values) == list(range(optimizer.popsize + 1))
    assert values[1:] == sorted(values[1:], reverse=True)  # the random rows by fitness, best last here


def test_replace_asks_one_row_fewer():
    """E&D's "replace": the injected sample takes one random sample's place in a pycma population."""
    optimizer = made()
    optimizer.inject(np.zeros(P))
    assert optimizer.ask(optimizer.popsize - 1).shape == (optimizer.popsize, P)
    with pytest.raises(ValueError, match="draws 9 rows a generation"):
        made().ask(5)


def test_ranking_ties_go_to_the_earlier_sample():
    np.testing.assert_array_equal(ranking(np.array([1.0, 2.0, 2.0]), None, SpecialRank.ALWAYS_SECOND), [1, 2, 0])
    np.testing.assert_array_equal(ranking(np.array([1.0, 2.0]), 2.0, SpecialRank.SECOND_UNLESS_FIRST), [1, 2, 0])


def test_a_checkpoint_resumes_bit_identically(tmp_path):
    """Through an npz read without pickle support for arrays, as a run's checkpoint is."""
    original = made(seed=5, extra_rows=1)
    for k in range(3):
        original.inject(np.full(P, k / 3))
        original.tell(-sphere(original.ask()))
    np.savez(tmp_path / "state.npz", **original.state_dict())
    restored = made(seed=99, extra_rows=1)
    with np.load(tmp_path / "state.npz", allow_pickle=False) as state:
        restored.load_state_dict(state)
    for _ in range(3):
        for optimizer in (original, restored):
            optimizer.inject(np.zeros(P))
        a, b = original.ask(), restored.ask()
        np.testing.assert_array_equal(a, b)
        original.tell(-sphere(a))
        restored.tell(-sphere(b))
    np.testing.assert_array_equal(original.mean, restored.mean)
    original.inject(np.zeros(P))
    original.ask()
    with pytest.raises(RuntimeError, match="between generations"):
        original.state_dict()


def test_it_leaves_numpys_global_generator_and_the_working_directory_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.random.seed(11)
    before = np.random.get_state()[1].copy()
    optimizer = made()
    for _ in range(3):
        optimizer.tell(-sphere(optimizer.ask()))
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    assert os.listdir(tmp_path) == []  # pycma's outcmaes/ logs are off
    assert Path.cwd() == tmp_path


def test_bad_calls_are_refused():
    optimizer = made()
    with pytest.raises(RuntimeError, match="preceding ask"):
        optimizer.tell(np.zeros(optimizer.popsize))
    with pytest.raises(ValueError, match="inject"):
        optimizer.inject(np.zeros(P + 1))
    optimizer.ask()
    with pytest.raises(ValueError, match="finite fitnesses"):
        optimizer.tell(np.full(optimizer.popsize, np.nan))
