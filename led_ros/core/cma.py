"""CMA-ES (Hansen and Ostermeier 2001) from pycma, as the optimizer ``"cma"``.

pycma's own ask/tell/inject do the work; this adapter only fits them to
``led_ros.core.optimizer``'s protocol:

* pycma minimises; the protocol maximises.  pycma reads fitness only through its ranking (the
  recombination weights and the active update), so ``tell`` hands it the rank of each row, with
  an injected row placed by the rank rule (``ranking``) as xNES places S_d;
* pycma returns an injected solution as the first row of its next ask, and the protocol as the
  last, so the rows are turned round between the two;
* the samples come from the run's own numpy Generator (pycma's ``randn`` option), and pycma's
  ``seed`` option is NaN, so pycma never seeds or reads numpy's global generator;
* no files and no output (``verbose`` -9, ``verb_log`` 0): a run directory holds only led_ros's
  files.

The population and the step size are pycma's documented defaults, except ``sigma0``, which pycma
asks the caller for: 1, so the first generation samples N(x0, I) as xNES's does (expm(0) = I).
``popsize`` is pycma's default, 4 + floor(3 ln p) (the paper's lambda for xNES too), plus the
rows injected beyond it (E&D's "extra" S_d).
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping

import cma
import numpy as np
from cma.utilities import utils as cma_utils

from led_ros.config import RunConfig
from led_ros.core.optimizer import SpecialRank, ranking
from led_ros.core.xnes import default_popsize

__all__ = ["OPTIMIZER", "CMA"]


class _Normals:
    """pycma's ``randn`` option: standard normals from a numpy Generator (picklable, so a
    checkpoint of the strategy holds its generator's state)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, rows: int, columns: int) -> np.ndarray:
        return self.rng.standard_normal((rows, columns))


class CMA:
    """pycma's ``CMAEvolutionStrategy`` under the optimizer protocol; maximises fitness."""

    def __init__(self, x0: np.ndarray, config: RunConfig, rng: np.random.Generator, rank: SpecialRank,
                 extra_rows: int) -> None:
        options = config.cma
        x0 = np.array(x0, dtype=np.float64)
        self._rank = rank
        self._extra_rows = extra_rows
        settings = {"seed": np.nan, "randn": _Normals(rng), "verbose": -9, "verb_log": 0, "verb_disp": 0}
        self._popsize = options.popsize or default_popsize(x0.size)
        self._es = cma.CMAEvolutionStrategy(x0, options.sigma0, {**settings, "popsize": self._popsize + extra_rows})
        self._injected: np.ndarray | None = None
        self._asked: list[np.ndarray] | None = None

    @property
    def popsize(self) -> int:
        return self._popsize

    @property
    def mean(self) -> np.ndarray:
        mean: np.ndarray = np.array(self._es.mean, dtype=np.float64)
        return mean

    @property
    def generation(self) -> int:
        return int(self._es.countiter)

    def inject(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        if x.shape != self._es.mean.shape or not np.all(np.isfinite(x)):
            raise ValueError(f"inject(x): expected a finite array of shape {self._es.mean.shape}, got {x.shape}")
        self._injected = x.copy()

    def ask(self, n: int | None = None) -> np.ndarray:
        """``n`` new samples (default ``popsize``), then the injected one.  pycma's population is
        fixed when it is made, so ``n`` must keep each generation's rows at that size."""
        injected = 0 if self._injected is None else 1
        rows = (self._popsize if n is None else n) + injected
        if rows != self._es.popsize:
            raise ValueError(f"ask({n}): this CMA-ES draws {self._es.popsize} rows a generation "
                             f"({self._es.popsize - injected} new ones and {injected} injected)")
        if self._injected is not None:
            self._es.inject([self._injected], force=True)
        asked = self._es.ask()
        self._asked = asked
        # pycma's injected row comes first; the protocol's comes last
        ordered = asked[injected:] + asked[:injected]
        return np.array(ordered, dtype=np.float64)

    def tell(self, fitness: np.ndarray) -> None:
        if self._asked is None:
            raise RuntimeError("tell() needs a preceding ask(); each ask() can be told only once")
        f = np.asarray(fitness, dtype=np.float64)
        if f.shape != (len(self._asked),) or not np.all(np.isfinite(f)):
            raise ValueError(f"tell(fitness): expected {len(self._asked)} finite fitnesses, got {f.tolist()}")
        injected = self._injected is not None
        n = f.size - injected
        order = ranking(f[:n], float(f[n]) if injected else None, self._rank)
        ranks = np.empty(f.size)
        ranks[order] = np.arange(f.size)  # pycma minimises: rank 0 is the best
        if injected:  # back to pycma's row order, the injected row first
            ranks = np.concatenate([ranks[n:], ranks[:n]])
        self._es.tell(self._asked, ranks.tolist())
        self._asked, self._injected = None, None

    def state_dict(self) -> dict[str, np.ndarray]:
        """The strategy's attributes, its generator's included, pickled into a byte array (pycma's
        state has no plain-array form), but for its wall clock and logger (``_CLOCKS``), which would
        make two equal runs' checkpoints differ.  Only between generations, as a run checkpoints."""
        if self._asked is not None or self._injected is not None:
            raise RuntimeError("a CMA-ES checkpoint is taken between generations")
        state = {k: v for k, v in vars(self._es).items() if k not in _CLOCKS}
        return {"strategy": np.frombuffer(pickle.dumps(state), dtype=np.uint8)}

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Continue a ``state_dict`` (a checkpoint is one of led_ros's own run files), keeping this
        strategy's own clock and logger."""
        vars(self._es).update(pickle.loads(np.asarray(state["strategy"], dtype=np.uint8).tobytes()))
        if not hasattr(self._es, "timer"):  # pycma starts its clock in its first ask, which this one has not had
            self._es.timer = cma_utils.ElapsedWCTime()


# The strategy's elapsed wall time (read only by pycma's "timeout" option) and its data logger
# (which logs nothing: verb_log is 0).
_CLOCKS = ("timer", "logger")


OPTIMIZER = CMA
