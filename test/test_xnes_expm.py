"""xNES keeps one eigendecomposition per generation and makes expm(-covMat) from it only when read.

The kept matrices must be what ``expm_symmetric`` of the current covMat gives, bit for bit, however
the reads and the generations interleave: a stale inverse would move E&D's special sample.
"""

from __future__ import annotations

import numpy as np

from led_ros.core.xnes import XNES, XNESParams, expm_symmetric


def test_the_kept_matrices_are_those_of_the_current_covariance() -> None:
    p = 12
    rng = np.random.default_rng(4)
    opt = XNES(rng.standard_normal(p), XNESParams.default(p, eta_cov="paper"), rng)
    draws = np.random.default_rng(5)
    for generation in range(6):
        if generation % 2:  # a tell after an injection reads the inverse (E&D's), one without never (E's)
            opt.inject(opt.mean + 0.1 * draws.standard_normal(p))
        z = opt.ask()
        opt.tell(draws.standard_normal(len(z)))
        e, e_inv = expm_symmetric(opt.cov)
        np.testing.assert_array_equal(opt.expm_cov, e)
        if generation % 3 != 1:  # left unread on some generations
            np.testing.assert_array_equal(opt.expm_cov_inv, e_inv)
