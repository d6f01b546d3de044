"""Tests for the Pagliuca & Nolfi (2015) xNES variant (led_ros.core.xnes)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from led_ros.core.xnes import (
    XNES,
    EtaCov,
    SpecialRank,
    TellResult,
    XNESParams,
    default_eta_cov,
    default_popsize,
    expm_symmetric,
    initial_individual,
    utilities,
)


class QueuedNormals:
    """Stands in for np.random.Generator so tests can inject the draws s_k."""

    bit_generator = np.random.PCG64(0)  # only to pass XNES's PCG64 check

    def __init__(self, *draws: np.ndarray) -> None:
        self._draws = [np.asarray(d, dtype=np.float64) for d in draws]

    def standard_normal(self, size: tuple[int, int]) -> np.ndarray:
        draw = self._draws.pop(0)
        assert draw.shape == size
        return draw.copy()


class IsotropicXNES(XNES):
    """Same algorithm with only a scalar step size learnt.

    Projecting covMat onto (tr(covMat)/p) I after each tell is, since covMat
    stays a multiple of I and updates are additive, exactly the update
    covMat += eta_cov * (tr(G)/p) I: step-size adaptation without shape.
    """

    def tell(self, fitnesses: np.ndarray) -> TellResult:
        result = super().tell(fitnesses)
        c = self._state.cov
        self._state.cov = (np.trace(c) / c.shape[0]) * np.eye(c.shape[0])
        self._refresh_expm()
        return result


def sphere(x: np.ndarray) -> np.ndarray:
    """(n, p) -> (n,), to be minimised."""
    return np.sum(x**2, axis=1)


def rotated_ellipsoid(d: int, condition: float, seed: int) -> np.ndarray:
    """(d, d) Hessian R^T diag(w) R with cond = condition and a random rotation R."""
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    rot = q * np.sign(np.diag(r))  # sign fix makes q Haar-distributed
    w = condition ** (np.arange(d) / (d - 1))
    return rot.T @ np.diag(w) @ rot


def quadratic(h: np.ndarray):
    return lambda x: np.einsum("ni,ij,nj->n", x, h, x)


def run(opt: XNES, f, generations: int) -> XNES:
    """Minimise f by maximising -f for a fixed number of generations."""
    for _ in range(generations):
        z = opt.ask()
        opt.tell(-f(z))
    return opt


def start(f, n_params: int, eta_cov: str | float, seed: int, cls: type[XNES] = XNES) -> XNES:
    rng = np.random.default_rng(seed)
    x0, _, _ = initial_individual(lambda x: -f(x), n_params, rng)
    return cls(x0, XNESParams.default(n_params, eta_cov=eta_cov), rng)


def f_mean(opt: XNES, f) -> float:
    return float(f(opt.mean[None])[0])


# 1. population size and learning rates


@pytest.mark.parametrize(("p", "lam"), [(56, 16), (212, 20), (1, 4), (10, 10)])
def test_popsize(p: int, lam: int) -> None:
    assert default_popsize(p) == lam
    assert XNESParams.default(p).popsize == lam


def test_eta_cov_variants() -> None:
    assert XNESParams.default(56).eta_cov == 0.125  # paper is the default
    assert XNESParams.default(56, eta_cov="paper").eta_cov == 0.125
    assert XNESParams.default(212, eta_cov=EtaCov.PAPER).eta_cov == 0.125
    assert XNESParams.default(56, eta_cov="authors-code").eta_cov == 0.5 / 56
    assert XNESParams.default(212, eta_cov=EtaCov.AUTHORS_CODE).eta_cov == 0.5 / 212
    # formulas at the corners where max/min switch branch
    assert default_eta_cov("paper", n_params=1, popsize=2) == 0.5 * 0.5
    assert default_eta_cov("authors-code", n_params=2, popsize=5) == 0.5 * 0.25
    assert XNESParams.default(56, eta_cov=0.01).eta_cov == 0.01
    params = XNESParams.default(56)
    assert params.eta_ind == 1.0
    assert params.special_rank is SpecialRank.ALWAYS_SECOND


# 2. utilities


def test_utilities_n4_by_hand() -> None:
    raw = np.array([math.log(3) - math.log(1), math.log(3) - math.log(2), 0.0, 0.0])
    np.testing.assert_allclose(utilities(4), raw / raw.sum(), rtol=0, atol=1e-15)


def test_baseline_utilities_n4_by_hand() -> None:
    """``xnes.utility: baseline``: equation 4 minus 1/lambda, so the worse half pulls away from
    itself (issue 33: this was tested only through the readings)."""
    raw = np.array([math.log(3) - math.log(1), math.log(3) - math.log(2), 0.0, 0.0])
    u = utilities(4, "baseline")
    np.testing.assert_allclose(u, raw / raw.sum() - 0.25, rtol=0, atol=1e-15)
    assert math.isclose(u.sum(), 0.0, abs_tol=1e-15) and u[2] == u[3] == -0.25


@pytest.mark.parametrize("n", [1, 2, 3, 4, 9, 16, 17, 20])
def test_utilities_properties(n: int) -> None:
    u = utilities(n)
    assert u.shape == (n,)
    assert math.isclose(u.sum(), 1.0, rel_tol=0, abs_tol=1e-14)
    assert np.all(np.diff(u) <= 0)  # best first
    k = np.arange(1, n + 1)
    assert np.all(u[k >= n / 2 + 1] == 0.0)
    assert np.all(u[k < n / 2 + 1] > 0.0)


# 3. update algebra on a hand-computed case


def test_update_algebra_by_hand() -> None:
    eta_cov = 0.125
    params = XNESParams(popsize=4, eta_ind=1.0, eta_cov=eta_cov)
    ind0 = np.array([1.0, -2.0])
    s1 = np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0], [0.5, -0.5]])
    s2 = np.array([[0.3, -1.2], [2.0, 0.1]])
    opt = XNES(ind0, params, QueuedNormals(s1, s2))
    eye = np.eye(2)

    # generation 1: covMat = 0, so expm(covMat) = I and z = ind + s
    z = opt.ask()
    np.testing.assert_array_equal(z, ind0 + s1)
    res = opt.tell([0.0, 3.0, 1.0, -1.0])  # ranking: sample 1, 2, 0, 3
    a, b = math.log(3) / math.log(4.5), math.log(1.5) / math.log(4.5)  # u_1, u_2; u_3 = u_4 = 0
    ind1 = ind0 + a * s1[1] + b * s1[2]
    cov1 = eta_cov * (a * (np.outer(s1[1], s1[1]) - eye) + b * (np.outer(s1[2], s1[2]) - eye))
    np.testing.assert_array_equal(res.order, [1, 2, 0, 3])
    np.testing.assert_allclose(res.utilities, [0.0, a, b, 0.0], atol=1e-15)
    np.testing.assert_allclose(opt.mean, ind1, atol=1e-14)
    np.testing.assert_allclose(opt.cov, cov1, atol=1e-14)
    assert opt.generation == 1

    # generation 2: covMat != 0, two random samples plus a special one
    a1 = scipy.linalg.expm(cov1)
    x_d = np.array([0.5, 0.5])
    opt.inject(x_d)
    z = opt.ask(2)
    np.testing.assert_allclose(z[:2], ind1 + s2 @ a1.T, atol=1e-13)
    np.testing.assert_array_equal(z[2], x_d)  # the injected sample is the last row
    res = opt.tell([5.0, 2.0, 10.0])
    s_d = np.linalg.solve(a1, x_d - ind1)
    # lambda_total = 3; S_d always second: ranking sample 0, S_d, sample 1
    c, d = math.log(2.5) / math.log(3.125), math.log(1.25) / math.log(3.125)
    ind2 = ind1 + a1 @ (c * s2[0] + d * s_d)
    cov2 = cov1 + eta_cov * (c * (np.outer(s2[0], s2[0]) - eye) + d * (np.outer(s_d, s_d) - eye))
    np.testing.assert_array_equal(res.order, [0, 2, 1])
    np.testing.assert_allclose(res.utilities, [c, 0.0, d], atol=1e-15)
    np.testing.assert_allclose(res.s_special, s_d, atol=1e-13)
    assert res.best_fitness == 10.0
    np.testing.assert_allclose(opt.mean, ind2, atol=1e-13)
    np.testing.assert_allclose(opt.cov, cov2, atol=1e-13)
    np.testing.assert_allclose(opt.expm_cov, scipy.linalg.expm(cov2), atol=1e-13)
    assert opt.generation == 2


def test_ties_rank_earlier_sample_first() -> None:
    s = np.arange(8.0).reshape(4, 2) / 8
    opt = XNES(np.zeros(2), XNESParams(popsize=4, eta_ind=1.0, eta_cov=0.1), QueuedNormals(s))
    opt.ask()
    res = opt.tell([1.0, 2.0, 2.0, 1.0])
    np.testing.assert_array_equal(res.order, [1, 2, 0, 3])


# 4. special sample


def warmed_up(special_rank: str, seed: int = 3, p: int = 5) -> XNES:
    """An optimizer whose covMat is far from 0, so expm(covMat) is not trivial."""
    params = XNESParams.default(p, eta_cov=0.3, special_rank=special_rank)
    opt = run(XNES(np.ones(p), params, np.random.default_rng(seed)), sphere, 10)
    assert np.abs(opt.cov).max() > 0.2
    return opt


def test_special_variation_vector_is_exact() -> None:
    opt = warmed_up("always-second")
    ind, cov = opt.mean, opt.cov
    x = np.random.default_rng(7).standard_normal(opt.n_params)
    opt.inject(x)
    z = opt.ask()
    res = opt.tell(np.append(-sphere(z[:-1]), 0.0))
    expected = scipy.linalg.expm(-cov) @ (x - ind)
    np.testing.assert_allclose(res.s_special, expected, rtol=0, atol=1e-12)
    # consistency with the sampling equation z = ind + expm(covMat) s
    np.testing.assert_allclose(ind + scipy.linalg.expm(cov) @ res.s_special, x, atol=1e-12)


@pytest.mark.parametrize("fitness", [1e9, -1e9, 0.5])
@pytest.mark.parametrize("n_random", [1, 4, 9])  # "replace" asks lambda-1, "extra" asks lambda
def test_always_second(fitness: float, n_random: int) -> None:
    opt = warmed_up("always-second")
    opt.inject(np.zeros(opt.n_params))
    z = opt.ask(n_random)
    f = np.linspace(0.0, 1.0, n_random)
    res = opt.tell(np.append(f, fitness))
    u = utilities(n_random + 1)  # lambda_total counts the special sample
    assert res.order.shape == (n_random + 1,)
    assert res.order[1] == n_random
    assert res.utilities[n_random] == u[1]
    np.testing.assert_array_equal(np.sort(res.utilities), np.sort(u))
    assert res.best_fitness == max(fitness, f.max())
    assert z.shape == (n_random + 1, opt.n_params)


@pytest.mark.parametrize(
    ("fitness", "rank"),
    [(1e9, 0), (1.0 + 1e-12, 0), (1.0, 1), (-1e9, 1)],  # ties go to the random sample
)
def test_second_unless_first(fitness: float, rank: int) -> None:
    opt = warmed_up("second-unless-first")
    n = opt.params.popsize
    opt.inject(np.zeros(opt.n_params))
    opt.ask()
    res = opt.tell(np.append(np.linspace(0.0, 1.0, n), fitness))
    assert res.order[rank] == n
    assert res.utilities[n] == utilities(n + 1)[rank]


# 5. convergence and eta_cov stability


@pytest.mark.parametrize(("eta_cov", "budget"), [("paper", 400), ("authors-code", 600)])
def test_sphere_converges(eta_cov: str, budget: int) -> None:
    opt = start(sphere, 10, eta_cov, seed=0)
    best = math.inf
    for _ in range(budget):
        z = opt.ask()
        opt.tell(-sphere(z))
        best = min(best, f_mean(opt, sphere))
        if best < 1e-6:
            break
    assert best < 1e-6


def test_covariance_adaptation_beats_isotropic_on_rotated_ellipsoid() -> None:
    h = rotated_ellipsoid(8, 1e4, seed=0)
    f = quadratic(h)
    full = run(start(f, 8, "authors-code", seed=1000), f, 1000)
    iso = run(start(f, 8, "authors-code", seed=1000, cls=IsotropicXNES), f, 1000)
    assert f_mean(full, f) < 1e-12
    assert f_mean(iso, f) > 1e-2
    # the learnt shape whitens the problem: cond(A H A) far below cond(H) = 1e4
    a = full.expm_cov
    ev = np.linalg.eigvalsh(a @ h @ a)
    assert ev.max() / ev.min() < 100
    # the isotropic control really kept covMat a multiple of the identity
    np.testing.assert_allclose(iso.cov, iso.cov[0, 0] * np.eye(8), atol=1e-12)


def test_paper_eta_cov_degenerates_on_rotated_ellipsoid() -> None:
    """Finding: eta_cov = 0.125 (as printed) makes covMat drift into degeneracy.

    With the same seed and budget as above the shape stops whitening the
    problem (cond(A H A) ~ 1e6, growing without bound) and progress stalls.
    """
    h = rotated_ellipsoid(8, 1e4, seed=0)
    f = quadratic(h)
    paper = run(start(f, 8, "paper", seed=1000), f, 1000)
    authors = run(start(f, 8, "authors-code", seed=1000), f, 1000)
    a = paper.expm_cov
    ev = np.linalg.eigvalsh(a @ h @ a)
    assert ev.max() / ev.min() > 1e5
    assert f_mean(paper, f) > 1e3 * f_mean(authors, f)


def test_paper_eta_cov_one_tell_stretches_search_in_high_dimension() -> None:
    """Finding: at p=212 a single tell with eta_cov = 0.125 stretches the search ~e^7.

    From covMat = 0 one tell adds eta_cov * (u_1 |s_1|^2 - 1), about
    0.125 * (0.27 * 212 - 1), to an eigenvalue of covMat, whatever the fitness.
    """
    p = 212
    paper = run(start(sphere, p, "paper", seed=0), sphere, 1)
    authors = run(start(sphere, p, "authors-code", seed=0), sphere, 1)
    assert np.linalg.eigvalsh(paper.cov).max() > 5.0
    assert np.linalg.eigvalsh(authors.cov).max() < 0.2


@pytest.mark.parametrize(("p", "generations", "growth"), [(56, 100, 10.0), (212, 50, 1e3)])
def test_paper_eta_cov_diverges_in_high_dimension(p: int, generations: int, growth: float) -> None:
    """Finding: at the paper's network sizes eta_cov = 0.125 diverges on a sphere.

    The repeated large stretches make the mean random-walk away from the
    optimum; authors-code keeps the search bounded over the same budget.
    """
    paper = start(sphere, p, "paper", seed=0)
    authors = start(sphere, p, "authors-code", seed=0)
    f0 = f_mean(paper, sphere)
    assert f_mean(authors, sphere) == f0  # same seed, same x0
    run(paper, sphere, generations)
    run(authors, sphere, generations)
    assert f_mean(paper, sphere) > growth * f0
    assert f_mean(authors, sphere) < 2.0 * f0


# 6. expm via eigh


def test_expm_symmetric_matches_scipy() -> None:
    rng = np.random.default_rng(11)
    m = rng.standard_normal((7, 7))
    c = 0.5 * (m + m.T)
    e, e_inv = expm_symmetric(c)
    np.testing.assert_allclose(e, scipy.linalg.expm(c), rtol=0, atol=1e-10)
    np.testing.assert_allclose(e_inv, scipy.linalg.expm(-c), rtol=0, atol=1e-10)
    np.testing.assert_allclose(e @ e_inv, np.eye(7), rtol=0, atol=1e-10)


def test_cached_expm_matches_scipy() -> None:
    opt = warmed_up("always-second")
    np.testing.assert_allclose(opt.expm_cov, scipy.linalg.expm(opt.cov), rtol=0, atol=1e-10)
    np.testing.assert_allclose(opt.expm_cov_inv, scipy.linalg.expm(-opt.cov), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(opt.cov, opt.cov.T)


# 7. checkpoint round trip


@pytest.mark.parametrize("save_pending", [False, True])
def test_state_dict_round_trip_is_bit_identical(tmp_path: Path, save_pending: bool) -> None:
    p = 6
    params = XNESParams.default(p, eta_cov="authors-code")
    rng = np.random.default_rng(42)
    x0, _, _ = initial_individual(lambda x: -sphere(x), p, rng)
    original = run(XNES(x0, params, rng), sphere, 5)
    special = np.full(p, 0.1)

    def continue_run(opt: XNES, pending: np.ndarray | None) -> list[np.ndarray]:
        out = []
        for g in range(5):
            if g > 0 or pending is None:
                opt.inject(special)
            z = pending if (g == 0 and pending is not None) else opt.ask(params.popsize - 1)
            opt.tell(-sphere(z))
            out += [z, opt.mean, opt.cov]
        return out

    if save_pending:  # an injected sample and the asked ones, saved before their tell
        original.inject(special)
    pending = original.ask(params.popsize - 1) if save_pending else None
    np.savez(tmp_path / "ckpt.npz", **original.state_dict())
    with np.load(tmp_path / "ckpt.npz", allow_pickle=False) as d:
        restored = XNES(np.zeros(p), params, np.random.default_rng(0))
        restored.load_state_dict(d)
    assert restored.generation == original.generation == 5
    np.testing.assert_array_equal(restored.expm_cov, original.expm_cov)

    for a, b in zip(continue_run(original, pending), continue_run(restored, pending), strict=True):
        np.testing.assert_array_equal(a, b)


def test_state_dict_holds_only_plain_arrays() -> None:
    d = warmed_up("always-second").state_dict()
    assert set(d) == {"ind", "cov", "generation", "pending_s", "injected", "rng_state"}
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in d.values())
    assert d["rng_state"].shape == () and d["rng_state"].dtype.kind == "U"


# initial individual


def test_initial_individual_is_best_of_batch() -> None:
    calls = []

    def evaluate(x: np.ndarray) -> np.ndarray:
        calls.append(x.copy())
        return -sphere(x)

    x0, f0, n_evals = initial_individual(evaluate, 4, np.random.default_rng(5))
    assert len(calls) == 1 and calls[0].shape == (100, 4)
    expected = np.random.default_rng(5).standard_normal((100, 4))
    np.testing.assert_array_equal(calls[0], expected)
    best = int(np.argmax(-sphere(expected)))
    np.testing.assert_array_equal(x0, expected[best])
    assert f0 == -sphere(expected)[best]
    assert n_evals == 100


# 8. bad input


def make_opt(**kwargs) -> XNES:
    params = XNESParams(popsize=4, eta_ind=1.0, eta_cov=0.1, **kwargs)
    return XNES(np.zeros(3), params, np.random.default_rng(0))


def test_tell_protocol_errors() -> None:
    opt = make_opt()
    with pytest.raises(RuntimeError, match="ask"):
        opt.tell(np.zeros(4))
    opt.ask()
    opt.tell(np.zeros(4))
    with pytest.raises(RuntimeError, match="ask"):
        opt.tell(np.zeros(4))


def test_tell_rejects_bad_fitnesses_and_keeps_pending() -> None:
    opt = make_opt()
    opt.ask(3)
    with pytest.raises(ValueError, match=r"expected shape \(3,\)"):
        opt.tell(np.zeros(4))
    with pytest.raises(ValueError, match=r"expected shape \(3,\)"):
        opt.tell(np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"non-finite fitness at indices \[1\]"):
        opt.tell([0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        opt.tell([0.0, 1.0, -np.inf])
    with pytest.raises(ValueError, match=r"inject\(x\): expected shape \(3,\)"):
        opt.inject(np.zeros(2))
    with pytest.raises(ValueError, match="x contains non-finite"):
        opt.inject(np.array([0.0, np.inf, 0.0]))
    assert opt.generation == 0
    opt.tell(np.zeros(3))  # rejected tells left the pending samples intact
    assert opt.generation == 1


def test_constructor_and_option_errors() -> None:
    with pytest.raises(ValueError, match="'paper', 'authors-code'"):
        XNESParams.default(10, eta_cov="pape")
    with pytest.raises(ValueError, match="'always-second', 'second-unless-first'"):
        XNESParams.default(10, special_rank="first")
    with pytest.raises(ValueError, match="popsize"):
        XNESParams(popsize=0, eta_ind=1.0, eta_cov=0.1)
    with pytest.raises(ValueError, match="eta_cov"):
        XNESParams(popsize=4, eta_ind=1.0, eta_cov=-0.1)
    with pytest.raises(ValueError, match="eta_ind"):
        XNESParams(popsize=4, eta_ind=math.nan, eta_cov=0.1)
    with pytest.raises(ValueError, match="n_params"):
        default_popsize(0)
    params = XNESParams(popsize=4, eta_ind=1.0, eta_cov=0.1)
    with pytest.raises(ValueError, match="1-D"):
        XNES(np.zeros((2, 2)), params, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite"):
        XNES(np.array([0.0, np.nan]), params, np.random.default_rng(0))
    with pytest.raises(ValueError, match="PCG64"):
        XNES(np.zeros(2), params, np.random.Generator(np.random.MT19937(0)))
    with pytest.raises(ValueError, match="positive integer"):
        make_opt().ask(0)


def test_initial_individual_rejects_bad_evaluate() -> None:
    with pytest.raises(ValueError, match=r"expected shape \(100,\)"):
        initial_individual(lambda x: np.zeros(99), 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite"):
        initial_individual(lambda x: np.full(len(x), np.nan), 3, np.random.default_rng(0))


def test_load_state_dict_rejects_bad_checkpoint() -> None:
    opt = make_opt()
    d = opt.state_dict()
    with pytest.raises(ValueError, match="missing keys"):
        make_opt().load_state_dict({k: v for k, v in d.items() if k != "rng_state"})
    with pytest.raises(ValueError, match="inconsistent"):
        make_opt().load_state_dict({**d, "cov": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="pending_s"):
        make_opt().load_state_dict({**d, "pending_s": np.zeros((1, 2))})
    with pytest.raises(ValueError, match="injected"):
        make_opt().load_state_dict({**d, "injected": np.zeros((2, 3))})


def test_a_checkpoint_from_before_injection_loads() -> None:
    """Checkpoints written before ``inject`` existed have no ``injected`` key: nothing was injected."""
    opt = make_opt()
    opt.ask()
    old = {k: v for k, v in opt.state_dict().items() if k != "injected"}
    restored = make_opt()
    restored.load_state_dict(old)
    np.testing.assert_array_equal(restored.ask(), opt.ask())


def test_a_restored_optimizer_knows_whether_an_ask_is_pending() -> None:
    """Nothing pending: tell is refused after the restore as before it.  One sample pending (ask(1)):
    the restored optimizer takes its fitness as the original does."""
    p = 4
    params = XNESParams.default(p)
    opt = XNES(np.zeros(p), params, np.random.default_rng(3))
    restored = XNES(np.zeros(p), params, np.random.default_rng(0))
    restored.load_state_dict(opt.state_dict())
    with pytest.raises(RuntimeError, match=r"tell\(\) needs a preceding ask\(\)"):
        restored.tell(np.zeros(params.popsize))
    opt.inject(np.full(p, 0.5))
    opt.ask(1)
    restored.load_state_dict(opt.state_dict())
    opt.tell(np.array([2.0, 1.0]))
    restored.tell(np.array([2.0, 1.0]))
    np.testing.assert_array_equal(restored.mean, opt.mean)
    np.testing.assert_array_equal(restored.cov, opt.cov)
