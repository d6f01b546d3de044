"""The optimizer protocol that E, E&D and d-then-e are written against, and its registry.

An optimizer follows pycma's ask/tell/inject cycle, maximising fitness:

* ``inject(x)``: a solution made outside the optimizer (E&D's backprop-trained S_d); the next
  ``ask`` returns it as its last row, and the next ``tell`` ranks it by the rank rule the
  condition chose (``SpecialRank``), whatever its fitness says, as Algorithm 2 ranks S_d;
* ``ask(n)``: ``n`` new samples (default ``popsize``), then the injected rows;
* ``tell(fitness)``: the fitness of every row of the last ``ask``;
* ``state_dict()`` / ``load_state_dict()``: a checkpoint of plain arrays that resumes bit-identically.

``REGISTRY`` names each optimizer's module, one line each; the module's ``OPTIMIZER`` makes one
(``OptimizerClass``), and ``RunConfig``'s section of the same name holds its options.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from enum import Enum
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from led_ros.config import RunConfig

__all__ = ["OPTIMIZER_NAMES", "REGISTRY", "Optimizer", "OptimizerClass", "SearchDiverged", "SpecialRank",
           "finite_samples", "get_optimizer", "ranking"]

# name: the module whose OPTIMIZER implements it.  A new optimizer is a module and one line here.
REGISTRY: dict[str, str] = {
    "xnes": "led_ros.core.xnes",
    "cma": "led_ros.core.cma",
}
OPTIMIZER_NAMES = tuple(REGISTRY)


class SpecialRank(str, Enum):
    """How an injected (demonstration-trained) sample is ranked.

    ALWAYS_SECOND: rank 2 regardless of its fitness (the paper's wording).
    SECOND_UNLESS_FIRST: rank 1 if its fitness is strictly greater than that
        of every random sample, rank 2 otherwise.
    """

    ALWAYS_SECOND = "always-second"
    SECOND_UNLESS_FIRST = "second-unless-first"


class SearchDiverged(ArithmeticError):
    """The search distribution stopped being finite (xNES's covariance exponential overflowed, say):
    the run ends at the last iteration before it, as a result of its configuration, not an error."""


def finite_samples(samples: np.ndarray, iteration: int) -> np.ndarray:
    """``samples`` (an ``ask``'s rows), or SearchDiverged if any is not finite."""
    if not np.all(np.isfinite(samples)):
        raise SearchDiverged(f"the search diverged at iteration {iteration}: its samples are not finite")
    return samples


def ranking(fitness: np.ndarray, injected: float | None, rule: SpecialRank) -> np.ndarray:
    """Sample indices best first: the ``n`` asked samples by fitness (a stable sort, so among equal
    fitnesses the earlier sample ranks higher), and index ``n``, the injected sample, placed by
    ``rule``.  With one asked sample and ALWAYS_SECOND, that sample keeps rank 1."""
    order = np.argsort(-fitness, kind="stable")
    if injected is None:
        return order
    first = rule is SpecialRank.SECOND_UNLESS_FIRST and injected > float(fitness[order[0]])
    return np.insert(order, 0 if first else 1, fitness.size)


class Optimizer(Protocol):
    """What a condition asks of a search distribution (see the module's docstring)."""

    @property
    def popsize(self) -> int:
        """The number of new samples ``ask`` draws by default."""

    @property
    def mean(self) -> np.ndarray:
        """(p,) copy of the distribution's centre: what the search ends on."""

    @property
    def generation(self) -> int:
        """The number of completed ``tell`` calls."""

    def inject(self, x: np.ndarray) -> None: ...

    def ask(self, n: int | None = None) -> np.ndarray: ...

    def tell(self, fitness: np.ndarray) -> object: ...

    def state_dict(self) -> dict[str, np.ndarray]: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


class OptimizerClass(Protocol):
    """A registered optimizer's maker: how a condition gets one."""

    def __call__(self, x0: np.ndarray, config: RunConfig, rng: np.random.Generator, rank: SpecialRank,
                 extra_rows: int) -> Optimizer:
        """An optimizer centred on ``x0``, with its options from ``config``'s section of its name and
        its randomness from ``rng``; ``rank`` places injected samples, and each generation holds
        ``extra_rows`` injected rows beyond ``popsize`` (E&D's "extra" S_d: 1)."""


def get_optimizer(name: str) -> OptimizerClass:
    """The registered optimizer ``name``; KeyError naming the optimizers for an unknown one."""
    if name not in REGISTRY:
        raise KeyError(f"unknown optimizer {name!r}; valid optimizers: {', '.join(OPTIMIZER_NAMES)}")
    optimizer: OptimizerClass = importlib.import_module(REGISTRY[name]).OPTIMIZER
    return optimizer
