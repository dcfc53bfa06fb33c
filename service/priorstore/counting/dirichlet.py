"""What counts mean as a prior: alpha = counts + pseudocount, read as its Dirichlet mean, a
vectorised Dirichlet draw, or alpha itself."""

import numpy as np


# The Dirichlet side: what the counts mean as a prior.
def dirichlet_rows(alpha: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """theta ~ Dir(alpha) for every row at once, by normalised Gamma draws.

    `Generator.dirichlet` takes one alpha vector per call; normalising independent
    Gamma(alpha_a, 1) draws is the same distribution, for every row in one call. Rows whose
    draws all underflow (tiny alpha) fall back to `Generator.dirichlet`, which handles them.
    """
    gamma = rng.standard_gamma(alpha)
    total = gamma.sum(axis=1, keepdims=True)
    for row in np.flatnonzero(total[:, 0] <= 0):
        gamma[row] = rng.dirichlet(alpha[row])
        total[row] = 1.0
    return gamma / total


def transform(alpha: np.ndarray, mode: str, seed: int | None) -> np.ndarray:
    """What a prior read answers for alpha rows: alpha itself, the Dirichlet mean, or a draw."""
    if mode == "alpha":
        return alpha
    if mode == "mean":
        return alpha / alpha.sum(axis=1, keepdims=True)
    return dirichlet_rows(alpha, np.random.default_rng(seed))
