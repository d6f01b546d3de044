"""The four learning conditions of Pagliuca & Nolfi (2015), over the same task interface.

* ``e``: learning by experience, xNES on the task's fitness (Algorithm 1), or any optimizer of
  ``led_ros.core.optimizer.REGISTRY`` that ``optimizer`` names.
* ``d-offline``: backprop on the (sensors, action) pairs the demonstrator experiences while it drives.
* ``d-online``: the learner drives; at every step the demonstrator, virtually placed at the
  learner's pose, gives the teaching input.
* ``ed``: xNES plus a special sample S_d each iteration, made by training ind on the demonstration
  for as many trials as an evaluation (``ed.accumulation`` says how); S_d is ranked second
  (Algorithm 2).
* ``d-then-e``: the sequential combination the paper's introduction argues against: D for the
  first ``d_then_e.split`` of the iterations, then xNES started from D's network.

With ``demonstration.recording`` set (``led-ros train --demonstrations``), d-offline and E&D's special
sample learn from the (sensors, command) pairs of a recording instead of the built-in demonstrator
(``led_ros.bags.rollouts.demonstration_pairs``): each iteration makes one pass over all of them,
d-offline with per-pattern backprop (``train_patterns``), E&D with the batch weight change of the
numpy reference (``backprop_batch``) per recorded episode, accumulated as ``ed.accumulation`` says
(``sequential`` trains the copy pattern by pattern over the recording; ``sequential-batch`` applies
each episode's mean change before the next).  Without it nothing changes.

Every condition advances one iteration at a time on fresh trials keyed by (seed, 1, iteration), so
all samples of an iteration meet the same trials, and keeps everything it needs to resume in
``state_dict``.  Budgets are the paper's: 500 iterations of 25 trials, which gives D its 1.875e7
steps of backprop.
"""

from __future__ import annotations

import abc
import json
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from led_ros.config import RunConfig
from led_ros.core.network import backprop_batch, mean_squared_error
from led_ros.core.optimizer import OPTIMIZER_NAMES, Optimizer, SpecialRank, finite_samples, get_optimizer
from led_ros.core.patterns import Driver, train_patterns
from led_ros.core.registry import CONDITIONS, condition_spec
from led_ros.core.xnes import initial_individual
from led_ros.tasks import Task

if TYPE_CHECKING:
    from led_ros.bags.rollouts import Demonstrations

__all__ = ["Condition", "IterationRecord", "make_condition", "results_fingerprint", "TRAIN_STREAM",
           "SELECTION_STREAM"]

# Seed streams: trial set keys are (seed, stream, ...) and generator keys (seed, stream).
INITIAL_STREAM, TRAIN_STREAM, SELECTION_STREAM, OPTIMIZER_STREAM, INIT_PARAMS_STREAM = range(5)


class IterationRecord(NamedTuple):
    """One iteration's line of the training log.

    best, mean: fitness of the iteration's best sample and mean over its samples (for D, both are
    the fitness of the network after the iteration's learning, on that iteration's trials);
    special: S_d's fitness (E&D, else NaN); demo_mse: mean squared teaching error per output
    (D and E&D, else NaN); eval_steps, demo_steps: cumulative robot-steps simulated for fitness
    evaluation and for demonstration learning.
    """

    iteration: int
    best: float
    mean: float
    special: float
    demo_mse: float
    eval_steps: int
    demo_steps: int


def recorded_demonstrations(config: RunConfig, task: Task) -> Demonstrations | None:
    """The recording's pairs (``led_ros.bags.rollouts.Demonstrations``), or None without one."""
    if not config.demonstration.recording:
        return None
    from led_ros.bags.rollouts import demonstration_pairs

    return demonstration_pairs(config.demonstration.recording, config.task, task.world,
                               pairing=config.demonstration.pairing,
                               allow_few_pairs=config.demonstration.allow_few_pairs)


class Condition(abc.ABC):
    """A learning algorithm, advanced one iteration at a time."""

    def __init__(self, config: RunConfig, task: Task) -> None:
        self.config = config
        self.task = task
        self.eval_steps = 0
        self.demo_steps = 0
        self.notes: tuple[str, ...] = ()  # lines for the run's log (what a recording provided)
        self.warnings: tuple[str, ...] = ()  # lines no quiet log hides (a recording recovered)

    def trials(self, iteration: int) -> Any:
        return self.task.trials((self.config.seed, TRAIN_STREAM, iteration), self.task.trials_per_evaluation)

    def evaluate(self, params: np.ndarray, trials: Any) -> np.ndarray:
        """Mean fitness (P,) of params (P, n) over the trials, counting the steps."""
        fitness, steps = self.task.engine.evaluate_with_steps(params, trials)
        self.eval_steps += int(steps.sum())
        mean: np.ndarray = fitness.mean(axis=1)
        return mean

    @abc.abstractmethod
    def start(self) -> None:
        """Initialise (this may evaluate: the steps count in the budget)."""

    @abc.abstractmethod
    def iterate(self, iteration: int) -> tuple[IterationRecord, np.ndarray]:
        """Run iteration ``iteration`` (1-based); return its record and its best parameters."""

    @abc.abstractmethod
    def final(self) -> np.ndarray:
        """The parameters the algorithm ends on (the xNES centre, or D's network)."""

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"eval_steps": np.array(self.eval_steps), "demo_steps": np.array(self.demo_steps)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.eval_steps = int(state["eval_steps"])
        self.demo_steps = int(state["demo_steps"])

    def _record(self, iteration: int, best: float, mean: float, special: float = float("nan"),
                demo_mse: float = float("nan")) -> IterationRecord:
        return IterationRecord(iteration, float(best), float(mean), float(special), float(demo_mse),
                               self.eval_steps, self.demo_steps)


class Experience(Condition):
    """E: the optimizer on fitness (xNES by default), started from the best of 100 random vectors."""

    extra_rows = 0  # rows each generation holds beyond the optimizer's popsize (E&D's "extra" S_d)

    def __init__(self, config: RunConfig, task: Task) -> None:
        super().__init__(config, task)
        self.make_optimizer = get_optimizer(config.optimizer)
        self.optimizer: Optimizer | None = None

    def _started(self) -> Optimizer:
        """The optimizer, which start(), start_from() or load_state_dict() makes."""
        if self.optimizer is None:
            raise RuntimeError(f"{type(self).__name__} has not started")
        return self.optimizer

    def _made(self, x0: np.ndarray, rng: np.random.Generator | None = None) -> Optimizer:
        """The configured optimizer at ``x0``, drawing from ``rng`` (default: the optimizer's stream)."""
        if rng is None:
            rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, OPTIMIZER_STREAM]))
        return self.make_optimizer(x0, self.config, rng, SpecialRank(self.config.ed.special_rank), self.extra_rows)

    def start(self) -> None:
        # The random candidates and then the search draw from one generator, as Algorithm 1's.
        rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, OPTIMIZER_STREAM]))
        initial = self.task.trials((self.config.seed, INITIAL_STREAM), self.task.trials_per_evaluation)
        x0, _, _ = initial_individual(lambda x: self.evaluate(x, initial), self.task.shape.n_params, rng,
                                      self.config.xnes.initial_candidates)
        self.optimizer = self._made(x0, rng)

    def start_from(self, x0: np.ndarray) -> None:
        """Start the search at ``x0`` instead of the best of the random candidates (d-then-e)."""
        self.optimizer = self._made(x0)

    def iterate(self, iteration: int) -> tuple[IterationRecord, np.ndarray]:
        trials = self.trials(iteration)
        optimizer = self._started()
        samples = finite_samples(optimizer.ask(), iteration)
        fitness = self.evaluate(samples, trials)
        optimizer.tell(fitness)
        best = int(np.argmax(fitness))
        return self._record(iteration, fitness[best], fitness.mean()), samples[best]

    def final(self) -> np.ndarray:
        return self._started().mean.copy()

    def state_dict(self) -> dict[str, np.ndarray]:
        state = super().state_dict()
        prefix = f"{self.config.optimizer}/"
        state.update({prefix + k: v for k, v in self._started().state_dict().items()})
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        super().load_state_dict(state)
        prefix = f"{self.config.optimizer}/"
        optimizer = self._made(np.zeros(self.task.shape.n_params))
        optimizer.load_state_dict({k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)})
        self.optimizer = optimizer


class ExperienceAndDemonstration(Experience):
    """E&D: xNES whose every iteration also ranks the special sample S_d second (Algorithm 2)."""

    def __init__(self, config: RunConfig, task: Task) -> None:
        super().__init__(config, task)
        # S_d beside popsize random samples ("extra"), or in the place of one ("replace")
        self.extra_rows = 1 if config.ed.special == "extra" else 0
        self.recorded = recorded_demonstrations(config, task)
        if self.recorded is not None:
            self.notes, self.warnings = self.recorded.notes, self.recorded.warnings

    def special_sample(self, trials: Any) -> tuple[np.ndarray, float]:
        """S_d for the current centre, and the mean squared teaching error of its backprop pass.

        ``trials``: those of the backprop pass (``backprop_trials``).
        """
        ed = self.config.ed
        if self.recorded is not None:
            return self._recorded_special_sample()
        driver = Driver.DEMONSTRATOR if ed.demonstration == "offline" else Driver.NETWORK
        ind = self._started().mean
        engine = self.task.engine
        if ed.accumulation == "sequential":  # a copy of ind trained exactly as D trains
            result = engine.train_online(ind, trials, ed.learning_rate, driver)
            self.demo_steps += int(result.steps.sum())
            return result.params, result.mse
        if ed.accumulation == "sequential-batch":  # each trial's mean change applied before the next
            copy, sq_error, steps = ind.copy(), 0.0, 0
            for t in range(len(trials)):
                result = engine.batch_updates(copy, trials.subset(slice(t, t + 1)), ed.learning_rate, driver)
                copy = copy + result.params[0] / result.steps[0]
                sq_error += result.mse * int(result.steps[0])
                steps += int(result.steps[0])
            self.demo_steps += steps
            return copy, sq_error / steps
        result = engine.batch_updates(ind, trials, ed.learning_rate, driver)
        self.demo_steps += int(result.steps.sum())
        return ind + _accumulate(ed.accumulation, list(result.params), result.steps.tolist()), result.mse

    def _recorded_special_sample(self) -> tuple[np.ndarray, float]:
        """S_d from the recording: each recorded episode plays a trial's part."""
        ed, shape, rec = self.config.ed, self.task.shape, self.recorded
        assert rec is not None  # special_sample calls this only with a recording
        ind = self._started().mean
        self.demo_steps += rec.n
        if ed.accumulation == "sequential":
            return train_patterns(ind, rec.all_inputs, rec.all_targets, ed.learning_rate, shape)
        if ed.accumulation == "sequential-batch":
            copy = ind.copy()
            for x, y in zip(rec.inputs, rec.targets):
                copy = copy + backprop_batch(shape, copy, x, y, ed.learning_rate) / len(x)
            return copy, mean_squared_error(shape, ind, rec.all_inputs, rec.all_targets)
        changes = [backprop_batch(shape, ind, x, y, ed.learning_rate) for x, y in zip(rec.inputs, rec.targets)]
        w = _accumulate(ed.accumulation, changes, [len(x) for x in rec.inputs])
        return ind + w, mean_squared_error(shape, ind, rec.all_inputs, rec.all_targets)

    def backprop_trials(self, iteration: int, evaluation: Any = None) -> Any:
        """The iteration's evaluation trials (``evaluation``, if the caller has them: building a
        set again costs more than a millisecond), or the first ``ed.trials`` of the same set."""
        n = self.config.ed.trials
        if not n or n == self.task.trials_per_evaluation:
            return self.trials(iteration) if evaluation is None else evaluation
        return self.task.trials((self.config.seed, TRAIN_STREAM, iteration), n)

    def iterate(self, iteration: int) -> tuple[IterationRecord, np.ndarray]:
        trials = self.trials(iteration)
        special, mse = self.special_sample(self.backprop_trials(iteration, trials))
        optimizer = self._started()
        optimizer.inject(finite_samples(special, iteration))  # the last row of the next ask, ranked by ed.special_rank
        everyone = finite_samples(optimizer.ask(optimizer.popsize - (1 - self.extra_rows)), iteration)
        fitness = self.evaluate(everyone, trials)
        optimizer.tell(fitness)
        best = int(np.argmax(fitness))
        return self._record(iteration, fitness[best], fitness.mean(), fitness[-1], mse), everyone[best]


def _accumulate(accumulation: str, changes: list[np.ndarray], counts: list[int]) -> np.ndarray:
    """w from per-trial summed weight changes computed at ind, each over ``counts[t]`` patterns."""
    if accumulation == "trial-mean":
        return np.asarray(sum(c / n for c, n in zip(changes, counts)))  # asarray: the sum itself, an array
    if accumulation == "sum":
        return np.asarray(sum(changes))
    mean: np.ndarray = np.asarray(sum(changes)) / sum(counts)  # "mean"
    return mean


class Demonstration(Condition):
    """D: per-pattern backprop (learning rate 0.2) on the demonstrator's teaching inputs.

    The network starts from one N(0, 1) vector ("initially set randomly").  After each iteration's
    learning it is evaluated on the same trials, for the learning curve and for choosing the best.
    """

    def __init__(self, config: RunConfig, task: Task, online: bool) -> None:
        super().__init__(config, task)
        self.driver = Driver.NETWORK if online else Driver.DEMONSTRATOR
        self.params = np.empty(0)
        self.recorded = recorded_demonstrations(config, task)
        if self.recorded is not None:
            self.notes, self.warnings = self.recorded.notes, self.recorded.warnings

    def start(self) -> None:
        rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, INIT_PARAMS_STREAM]))
        self.params = rng.standard_normal(self.task.shape.n_params)

    def iterate(self, iteration: int) -> tuple[IterationRecord, np.ndarray]:
        trials = self.trials(iteration)
        if self.recorded is not None:  # one pass over the recording's pairs, in recorded order
            self.params, mse = train_patterns(self.params, self.recorded.all_inputs, self.recorded.all_targets,
                                              self.config.demonstration.learning_rate, self.task.shape)
            self.demo_steps += self.recorded.n
            fitness = self.evaluate(self.params[None], trials)[0]
            return self._record(iteration, fitness, fitness, demo_mse=mse), self.params.copy()
        result = self.task.engine.train_online(self.params, trials, self.config.demonstration.learning_rate,
                                               self.driver)
        self.demo_steps += int(result.steps.sum())
        self.params = result.params
        fitness = self.evaluate(self.params[None], trials)[0]
        return self._record(iteration, fitness, fitness, demo_mse=result.mse), self.params.copy()

    def final(self) -> np.ndarray:
        return self.params.copy()

    def state_dict(self) -> dict[str, np.ndarray]:
        state = super().state_dict()
        state["params"] = self.params.copy()
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        super().load_state_dict(state)
        self.params = np.array(state["params"], dtype=np.float64)


class DemonstrationThenExperience(Experience):
    """d-then-e: D for the first ``d_then_e.split`` of the iterations, then xNES from D's network.

    The D phase is exactly a D run of that many iterations (same seed streams, so its networks are
    bit-identical to the D condition's); the xNES phase starts at D's last network with covMat at
    zero, as Algorithm 1 starts, and skips the 100 random candidates.  Budgets follow the paper's
    own equivalence of D's 1.875e7 steps with E's 500 iterations: half the iterations of each.
    """

    def __init__(self, config: RunConfig, task: Task) -> None:
        super().__init__(config, task)
        self.phase_d = Demonstration(config, task, online=config.d_then_e.demonstration == "online")
        self.d_iterations = min(config.iterations - 1, max(1, round(config.d_then_e.split * config.iterations)))

    def start(self) -> None:
        self.phase_d.start()

    def iterate(self, iteration: int) -> tuple[IterationRecord, np.ndarray]:
        if iteration <= self.d_iterations:
            record, best = self.phase_d.iterate(iteration)
            self.eval_steps, self.demo_steps = self.phase_d.eval_steps, self.phase_d.demo_steps
            return record, best
        if self.optimizer is None:
            self.start_from(self.phase_d.final())
        return super().iterate(iteration)

    def final(self) -> np.ndarray:
        return self.phase_d.final() if self.optimizer is None else super().final()

    def state_dict(self) -> dict[str, np.ndarray]:
        if self.optimizer is not None:
            return super().state_dict()
        state = self.phase_d.state_dict()
        state["d_phase"] = np.array(True)
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        if "d_phase" in state:
            self.phase_d.load_state_dict(state)
            Condition.load_state_dict(self, state)
        else:
            super().load_state_dict(state)


def make_condition(config: RunConfig, task: Task) -> Condition:
    """The condition a run configuration names (``led_ros.core.registry``)."""
    condition: Condition = condition_spec(config.condition).make(config, task)
    return condition


# What some condition does not read: the optimizer, every optimizer's section, and the sections
# the conditions read (the others, such as the task's and the seed, are every condition's).
_OPTIONAL = ("optimizer", *OPTIMIZER_NAMES,
             *sorted({part for spec in CONDITIONS.values() for part in spec.reads} - {"search", *OPTIMIZER_NAMES}))


def results_fingerprint(config: RunConfig) -> str:
    """The run configuration as canonical JSON, without what cannot change the run's results.

    ``threads`` is left out (results do not depend on it, so a run may resume with other threads),
    as are ``demonstration.allow_few_pairs`` and the parts the condition never reads
    (``ConditionSpec.reads``), whatever they say or default to (D reads no optimizer; E's start
    reads ``xnes.initial_candidates`` whatever the optimizer).  Two configurations with the same
    results fingerprint train the same run (a study runs it once).
    """
    resolved = config.resolved()
    resolved.pop("threads")
    resolved["demonstration"].pop("allow_few_pairs")  # it lets a run start, never changes one
    read = set(condition_spec(config.condition).reads)
    if "search" in read:
        read |= {"optimizer", config.optimizer}
    for part in _OPTIONAL:
        if part not in read:
            resolved.pop(part)
    return json.dumps(resolved, sort_keys=True)
