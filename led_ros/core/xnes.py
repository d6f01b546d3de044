"""Exponential Natural Evolution Strategies (xNES) as an ask/tell optimizer.

xNES was introduced by Glasmachers, Schaul, Yi, Wierstra and Schmidhuber,
"Exponential Natural Evolution Strategies", GECCO 2010. This module does *not*
implement the canonical algorithm of that paper; it follows Algorithm 1 of
Pagliuca and Nolfi, "Integrating learning by experience and demonstration in
autonomous robots", Adaptive Behavior 23(5), 2015, because that is the variant
the learning-by-experience-and-demonstration (E&D) conditions were run with:

* ``lambda = 4 + floor(3 ln p)`` samples per generation;
* utilities ``u_k = max(0, ln(lambda/2 + 1) - ln k)`` normalised to sum to 1,
  without the canonical ``-1/lambda`` offset (equation 4);
* the search distribution is ``z = ind + expm(covMat) @ s`` with
  ``s ~ N(0, I)`` and ``covMat`` starting at zero;
* ``ind += eta_ind * expm(covMat) @ sum_k u_k s_k`` and
  ``covMat += eta_cov * sum_k u_k (s_k s_k^T - I)``: the covariance update is
  *additive in log space*, unlike the multiplicative
  ``A <- A expm(eta/2 G)`` of Glasmachers et al.;
* ``eta_cov`` comes in two named variants, see :class:`EtaCov`;
* the utilities come in two named variants, see :class:`Utility`: equation 4
  as printed, or with the canonical ``-1/lambda`` offset as a sensitivity reading.

E&D adds one backprop-trained sample per generation: :meth:`XNES.inject` takes it,
and :meth:`XNES.tell` ranks it according to :class:`SpecialRank` (the protocol of
``led_ros.core.optimizer``, which this class implements as ``"xnes"``).

Fitness is maximised everywhere. Hyperparameters (:class:`XNESParams`) are kept
apart from the evolving state (:class:`XNESState`), as in pycma and evosax, and
:meth:`XNES.state_dict` gives a pickle-free checkpoint that resumes
bit-identically.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, NamedTuple, TypeVar

import numpy as np

from led_ros.core.optimizer import SpecialRank, ranking

if TYPE_CHECKING:
    from led_ros.config import RunConfig

__all__ = [
    "OPTIMIZER",
    "EtaCov",
    "SpecialRank",
    "TellResult",
    "Utility",
    "XNES",
    "XNESParams",
    "XNESState",
    "default_eta_cov",
    "default_popsize",
    "expm_symmetric",
    "initial_individual",
    "utilities",
]


class EtaCov(str, Enum):
    """Named choices for the covariance learning rate.

    PAPER: ``0.5 * max(0.25, 1/lambda)`` as printed in Pagliuca & Nolfi (2015);
        equals 0.125 for every ``lambda >= 4``, i.e. always.
    AUTHORS_CODE: ``0.5 * min(0.25, 1/p)``, the rate in the authors' released
        code, which shrinks with the number of parameters ``p``.
    """

    PAPER = "paper"
    AUTHORS_CODE = "authors-code"


class Utility(str, Enum):
    """Named choices for the rank utilities.

    PAPER: equation 4 of Pagliuca & Nolfi (2015), non-negative, summing to 1.
    BASELINE: the same minus ``1/lambda`` (Glasmachers et al. 2010, pybrain),
        summing to 0: the worse half of the samples then pushes the centre away.
    """

    PAPER = "paper"
    BASELINE = "baseline"


_E = TypeVar("_E", bound=Enum)


def _parse_enum(enum_cls: type[_E], value: _E | str, what: str) -> _E:
    try:
        return enum_cls(value)
    except ValueError:
        valid = ", ".join(repr(m.value) for m in enum_cls)
        raise ValueError(f"invalid {what} {value!r}; valid choices: {valid}") from None


def default_popsize(n_params: int) -> int:
    """``lambda = 4 + floor(3 ln p)``: 16 for p=56, 20 for p=212."""
    if n_params < 1:
        raise ValueError(f"n_params must be >= 1, got {n_params}")
    return 4 + math.floor(3.0 * math.log(n_params))


def default_eta_cov(variant: EtaCov | str, n_params: int, popsize: int) -> float:
    """Covariance learning rate of a named :class:`EtaCov` variant."""
    variant = _parse_enum(EtaCov, variant, "eta_cov variant")
    if variant is EtaCov.PAPER:
        return 0.5 * max(0.25, 1.0 / popsize)
    return 0.5 * min(0.25, 1.0 / n_params)


def utilities(n: int, variant: Utility | str = Utility.PAPER) -> np.ndarray:
    """Rank-based utilities of equation 4 of Pagliuca & Nolfi (2015).

    Returns shape (n,): entry ``k-1`` is the utility of rank ``k`` (best
    first). PAPER: non-negative, sums to 1, and zero for ``k >= n/2 + 1``.
    BASELINE: the same minus ``1/n``, summing to 0.
    """
    variant = _parse_enum(Utility, variant, "utility variant")
    if n < 1:
        raise ValueError(f"need at least one sample to compute utilities, got n={n}")
    k = np.arange(1, n + 1, dtype=np.float64)
    raw = np.maximum(0.0, math.log(n / 2.0 + 1.0) - np.log(k))
    u: np.ndarray = raw / raw.sum()
    return u - 1.0 / n if variant is Utility.BASELINE else u


def expm_symmetric(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(expm(c), expm(-c))`` for a symmetric (p, p) matrix ``c``.

    Uses the eigendecomposition ``c = V diag(w) V^T``, which is exact for
    symmetric matrices and gives the inverse for free.
    """
    w, v = np.linalg.eigh(c)
    return _from_eigen(w, v), _from_eigen(-w, v)


def _from_eigen(w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``V diag(exp(w)) V^T``: ``expm`` of the symmetric matrix with eigenpairs ``(w, V)``."""
    product: np.ndarray = (v * np.exp(w)) @ v.T
    return product


@dataclass(frozen=True)
class XNESParams:
    """Hyperparameters; constant during a run.

    popsize: number of random samples :meth:`XNES.ask` returns by default.
    eta_ind: learning rate of the centre ``ind``.
    eta_cov: learning rate of ``covMat``; 0 freezes the search distribution's
        shape and scale.
    special_rank: :class:`SpecialRank` rule for the special sample.
    utility: :class:`Utility` variant of the rank utilities.
    """

    popsize: int
    eta_ind: float
    eta_cov: float
    special_rank: SpecialRank = SpecialRank.ALWAYS_SECOND
    utility: Utility = Utility.PAPER

    def __post_init__(self) -> None:
        if isinstance(self.popsize, bool) or int(self.popsize) != self.popsize or self.popsize < 1:
            raise ValueError(f"popsize must be a positive integer, got {self.popsize!r}")
        if not (math.isfinite(self.eta_ind) and self.eta_ind > 0.0):
            raise ValueError(f"eta_ind must be finite and > 0, got {self.eta_ind!r}")
        if not (math.isfinite(self.eta_cov) and self.eta_cov >= 0.0):
            raise ValueError(f"eta_cov must be finite and >= 0, got {self.eta_cov!r}")
        # frozen dataclass: normalise the string option to the enum in place
        object.__setattr__(
            self, "special_rank", _parse_enum(SpecialRank, self.special_rank, "special_rank")
        )
        object.__setattr__(self, "utility", _parse_enum(Utility, self.utility, "utility"))

    @classmethod
    def default(
        cls,
        n_params: int,
        eta_cov: EtaCov | str | float = EtaCov.PAPER,
        special_rank: SpecialRank | str = SpecialRank.ALWAYS_SECOND,
        eta_ind: float = 1.0,
        utility: Utility | str = Utility.PAPER,
    ) -> XNESParams:
        """Paper defaults for ``n_params`` parameters.

        ``eta_cov`` is a named :class:`EtaCov` variant or an explicit float.
        """
        popsize = default_popsize(n_params)
        if isinstance(eta_cov, str):
            rate = default_eta_cov(eta_cov, n_params, popsize)
        else:
            rate = float(eta_cov)
        return cls(popsize=popsize, eta_ind=eta_ind, eta_cov=rate,
                   special_rank=_parse_enum(SpecialRank, special_rank, "special_rank"),
                   utility=_parse_enum(Utility, utility, "utility"))


class TellResult(NamedTuple):
    """What one :meth:`XNES.tell` did.

    Sample indices ``0..n-1`` are the asked rows of the last :meth:`XNES.ask`;
    index ``n`` is the injected sample, when one was given.

    order: (n_total,) int, sample indices best first (``order[0]`` has rank 1).
    utilities: (n_total,) float, utility each sample received, by sample index.
    s_special: (p,) variation vector of the injected sample, or None.
    best_fitness: highest fitness among all ranked samples.
    """

    order: np.ndarray
    utilities: np.ndarray
    s_special: np.ndarray | None
    best_fitness: float


@dataclass
class XNESState:
    """Everything an xNES run changes, apart from the random generator.

    ind: (p,) centre of the search distribution.
    cov: (p, p) symmetric ``covMat``; samples are ``ind + expm(cov) @ s``.
    generation: number of completed :meth:`XNES.tell` calls.
    pending_s: (n, p) standard-normal draws of the last :meth:`XNES.ask`
        not yet told, or None.
    injected: (p,) the sample :meth:`XNES.inject` gave for the next ask and
        tell, or None.
    """

    ind: np.ndarray
    cov: np.ndarray
    generation: int = 0
    pending_s: np.ndarray | None = None
    injected: np.ndarray | None = None


def _as_finite_fitnesses(fitnesses: object, n: int, what: str) -> np.ndarray:
    f = np.asarray(fitnesses, dtype=np.float64)
    if f.shape != (n,):
        raise ValueError(f"{what}: expected shape ({n},), got {f.shape}")
    bad = np.flatnonzero(~np.isfinite(f))
    if bad.size:
        raise ValueError(
            f"{what}: non-finite fitness at indices {bad.tolist()}: {f[bad].tolist()}"
        )
    return f


class XNES:
    """Ask/tell xNES (Pagliuca & Nolfi 2015, Algorithm 1); maximises fitness.

    One generation is ``z = opt.ask()`` (or ``opt.ask(n)``), evaluating the
    rows of ``z``, then ``opt.tell(f)`` with their fitnesses. E&D first calls
    ``opt.inject(x)`` with its special sample, which ``ask`` then returns as
    its last row. For E&D's "replace" protocol the caller asks for
    ``popsize - 1`` samples; for "extra" it asks ``popsize``. Asking again
    before telling discards the previous, untold samples.
    """

    def __init__(self, x0: np.ndarray, params: XNESParams, rng: np.random.Generator) -> None:
        """x0: (p,) initial centre. rng: a PCG64-backed numpy Generator."""
        ind = np.array(x0, dtype=np.float64)
        if ind.ndim != 1 or ind.size < 1:
            raise ValueError(f"x0 must be a non-empty 1-D array, got shape {ind.shape}")
        if not np.all(np.isfinite(ind)):
            raise ValueError("x0 contains non-finite values")
        if not isinstance(rng.bit_generator, np.random.PCG64):
            # state_dict serialises the PCG64 state as JSON; other generators differ
            raise ValueError(
                f"rng must use the PCG64 bit generator, got {type(rng.bit_generator).__name__}"
            )
        p = ind.size
        self._params = params
        self._rng = rng
        self._state = XNESState(ind=ind, cov=np.zeros((p, p)))
        self._refresh_expm()

    @classmethod
    def from_config(cls, x0: np.ndarray, config: RunConfig, rng: np.random.Generator, rank: SpecialRank,
                    extra_rows: int) -> XNES:
        """The optimizer of ``config``'s ``xnes`` section (``led_ros.core.optimizer.OptimizerClass``):
        xNES draws each generation afresh, so ``extra_rows`` changes nothing."""
        options = config.xnes
        params = XNESParams.default(x0.size, eta_cov=options.eta_cov, special_rank=rank, eta_ind=options.eta_ind,
                                    utility=options.utility)
        if options.popsize:
            params = dataclasses.replace(params, popsize=options.popsize)
        return cls(x0, params, rng)

    def _refresh_expm(self) -> None:
        # One eigendecomposition per generation.  expm(-covMat), a p x p product as dear as
        # expm(covMat), is made only when asked for: E&D's special sample needs it, E never does.
        self._eigen = np.linalg.eigh(self._state.cov)
        self._expm = _from_eigen(*self._eigen)
        self._expm_inv_made: np.ndarray | None = None

    @property
    def _expm_inv(self) -> np.ndarray:
        if self._expm_inv_made is None:
            w, v = self._eigen
            self._expm_inv_made = _from_eigen(-w, v)
        return self._expm_inv_made

    @property
    def params(self) -> XNESParams:
        return self._params

    @property
    def popsize(self) -> int:
        return self._params.popsize

    @property
    def n_params(self) -> int:
        return self._state.ind.size

    @property
    def mean(self) -> np.ndarray:
        """(p,) copy of the centre ``ind``."""
        return self._state.ind.copy()

    @property
    def cov(self) -> np.ndarray:
        """(p, p) copy of ``covMat`` (the log of the sampling matrix)."""
        return self._state.cov.copy()

    @property
    def expm_cov(self) -> np.ndarray:
        """(p, p) copy of ``expm(covMat)``."""
        return self._expm.copy()

    @property
    def expm_cov_inv(self) -> np.ndarray:
        """(p, p) copy of ``expm(covMat)^-1 = expm(-covMat)``."""
        return self._expm_inv.copy()

    @property
    def generation(self) -> int:
        return self._state.generation

    def inject(self, x: np.ndarray) -> None:
        """Give a sample made outside xNES: the next :meth:`ask` returns it as its
        last row, and the next :meth:`tell` ranks it by ``params.special_rank``."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n_params,):
            raise ValueError(f"inject(x): expected shape ({self.n_params},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("inject(x): x contains non-finite values")
        self._state.injected = x.copy()

    def ask(self, n: int | None = None) -> np.ndarray:
        """Draw ``n`` samples (default ``params.popsize``), then the injected one:
        shape (n, p), or (n + 1, p) after :meth:`inject`."""
        if n is None:
            n = self._params.popsize
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"ask(n): n must be a positive integer, got {n!r}")
        s = self._rng.standard_normal((int(n), self.n_params))
        self._state.pending_s = s
        # row k is ind + expm(covMat) @ s_k
        samples: np.ndarray = self._state.ind + s @ self._expm.T
        if self._state.injected is not None:
            samples = np.vstack([samples, self._state.injected])
        return samples

    def tell(self, fitnesses: np.ndarray) -> TellResult:
        """Update from the fitnesses (higher is better) of every row of the last
        :meth:`ask`; an injected row is ranked by ``params.special_rank`` and the
        utilities are computed for all ``n + 1`` samples.
        """
        st = self._state
        if st.pending_s is None:
            raise RuntimeError("tell() needs a preceding ask(); each ask() can be told only once")
        s = st.pending_s
        n, p = s.shape
        injected = st.injected
        f = _as_finite_fitnesses(fitnesses, n + (injected is not None), "tell(fitnesses)")
        s_special: np.ndarray | None = None
        if injected is None:
            order = ranking(f, None, self._params.special_rank)
        else:
            order = ranking(f[:n], float(f[n]), self._params.special_rank)
            # the s for which ind + expm(covMat) @ s == x
            s_special = self._expm_inv @ (injected - st.ind)
            s = np.vstack([s, s_special])
        best_fitness = float(f.max())

        u = utilities(order.size, self._params.utility)
        s_ranked = s[order]
        grad_ind = u @ s_ranked
        grad_cov = (s_ranked.T * u) @ s_ranked - u.sum() * np.eye(p)
        # round-off can make the product slightly asymmetric; eigh needs symmetry
        grad_cov = 0.5 * (grad_cov + grad_cov.T)

        st.ind = st.ind + self._params.eta_ind * (self._expm @ grad_ind)
        st.cov = st.cov + self._params.eta_cov * grad_cov
        st.generation += 1
        st.pending_s = None
        st.injected = None
        self._refresh_expm()

        u_by_sample = np.empty_like(u)
        u_by_sample[order] = u
        return TellResult(
            order=order, utilities=u_by_sample, s_special=s_special, best_fitness=best_fitness
        )

    def state_dict(self) -> dict[str, np.ndarray]:
        """Checkpoint as plain arrays, loadable with ``np.load(allow_pickle=False)``.

        Keys: ``ind`` (p,), ``cov`` (p, p), ``generation`` () int64,
        ``pending_s`` (n, p) with n=0 when nothing is pending, ``injected``
        (k, p) with k=0 when nothing is injected, and ``rng_state`` () unicode
        holding the JSON of the PCG64 state.
        """
        st = self._state
        pending = st.pending_s if st.pending_s is not None else np.empty((0, self.n_params))
        injected = st.injected[None] if st.injected is not None else np.empty((0, self.n_params))
        return {
            "ind": st.ind.copy(),
            "cov": st.cov.copy(),
            "generation": np.array(st.generation, dtype=np.int64),
            "pending_s": pending.copy(),
            "injected": injected.copy(),
            "rng_state": np.array(json.dumps(self._rng.bit_generator.state)),
        }

    def load_state_dict(self, d: Mapping[str, np.ndarray]) -> None:
        """Continue from :meth:`state_dict` output (or an ``np.load`` of it): the
        samples and updates that follow are bit-identical to continuing the
        original. A checkpoint written before ``injected`` existed has none.
        """
        missing = {"ind", "cov", "generation", "pending_s", "rng_state"} - set(d.keys())
        if missing:
            raise ValueError(f"state dict is missing keys: {sorted(missing)}")
        ind = np.asarray(d["ind"], dtype=np.float64)
        p = ind.size
        cov = np.asarray(d["cov"], dtype=np.float64)
        pending = np.asarray(d["pending_s"], dtype=np.float64)
        injected = np.asarray(d.get("injected", np.empty((0, p))), dtype=np.float64)
        if ind.ndim != 1 or cov.shape != (p, p):
            raise ValueError(f"state dict: ind {ind.shape} and cov {cov.shape} are inconsistent")
        if pending.ndim != 2 or pending.shape[1] != p:
            raise ValueError(f"state dict: pending_s has shape {pending.shape}, expected (n, {p})")
        if injected.ndim != 2 or injected.shape[0] > 1 or injected.shape[1] != p:
            raise ValueError(f"state dict: injected has shape {injected.shape}, expected (0 or 1, {p})")
        self._rng.bit_generator.state = json.loads(str(np.asarray(d["rng_state"]).item()))
        self._state = XNESState(
            ind=ind.copy(),
            cov=cov.copy(),
            generation=int(np.asarray(d["generation"]).item()),
            pending_s=pending.copy() if pending.shape[0] > 0 else None,
            injected=injected[0].copy() if injected.shape[0] else None,
        )
        self._refresh_expm()


def initial_individual(
    evaluate: Callable[[np.ndarray], np.ndarray],
    n_params: int,
    rng: np.random.Generator,
    n_candidates: int = 100,
) -> tuple[np.ndarray, float, int]:
    """Best of ``n_candidates`` vectors drawn from N(0, I), as in the paper.

    ``evaluate`` maps an (n, p) array to (n,) fitnesses (higher is better)
    and is called once with all candidates. Returns ``(x0 (p,), fitness of
    x0, number of evaluations used)``; ties go to the earliest candidate.
    """
    if n_params < 1 or n_candidates < 1:
        raise ValueError(
            f"need n_params >= 1 and n_candidates >= 1, got {n_params}, {n_candidates}"
        )
    candidates = rng.standard_normal((n_candidates, n_params))
    f = _as_finite_fitnesses(evaluate(candidates), n_candidates, "initial_individual evaluate()")
    best = int(np.argmax(f))
    return candidates[best].copy(), float(f[best]), n_candidates


OPTIMIZER = XNES.from_config
