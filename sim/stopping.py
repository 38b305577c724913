"""Sequential stopping rules with stated error rates for "is this grasp's success probability p at least p*?".

Issue 13, item 2. The seed (Section VI) stops a candidate when its nominal trial fails or when the mean Measure B of
its first 10 perturbed trials is below 0.9 — a heuristic with no stated error rate, which never stops a *good*
candidate before N. The rules here treat each counted perturbed trial as a Bernoulli outcome, success = the object
was held (B > 0, the ``p_success`` of :class:`sim.evaluation.GraspScore`), and decide "p ≥ p*" as soon as the data
allow it either way; :mod:`sim.evaluation` caps them at ``n_samples``.

**Wald's SPRT** (Wald 1945, "Sequential tests of statistical hypotheses", Ann. Math. Statist. 16:117–186). With an
indifference band of half-width δ around p*, test H0: p = p0 = p* − δ (bad) against H1: p = p1 = p* + δ (good). After
n counted trials with k successes the log-likelihood ratio is

    Λ = k · log(p1 / p0) + (n − k) · log((1 − p1) / (1 − p0)).

Accept H1 ("good", p ≥ p*) once Λ ≥ log A, accept H0 ("bad") once Λ ≤ log B, with Wald's boundaries
A = (1 − β) / α and B = β / (1 − α). α is then (approximately, and at most α / (1 − β)) the probability of accepting
a candidate whose p is p0 or lower — keeping a bad one; β that of rejecting one whose p is p1 or higher — dropping a
good one. Candidates inside the band (p0 < p < p1) may go either way; that is the price of a bounded expected sample
size. The composite hypotheses p ≤ p0 vs p ≥ p1 inherit the bounds because the Bernoulli family has a monotone
likelihood ratio. Truncated at ``n_samples``, a candidate still undecided has run all N trials and is scored as
without early stopping (the selection rule then judges it on its full-N scores); α and β bound the decisions made.

**Beta posterior** (a Bayesian rule): with a Beta(a, b) prior on p, after k of n successes the posterior is
Beta(a + k, b + n − k) and the tail P(p ≥ p* | data) = 1 − I_{p*}(a + k, b + n − k) (I: the regularised incomplete
beta function). Accept once the tail is ≥ 1 − α, reject once it is ≤ β. Here α and β are *posterior* error
probabilities — at the moment of accepting, the probability (under the prior) that p < p* is at most α; at the
moment of rejecting, that p ≥ p* is at most β — not frequentist error rates: monitoring after every trial without an
indifference band, a candidate with p just above p* is rejected far more often than β. The default uniform prior
Beta(1, 1) puts only 1 − p* of its mass on "good", so a single early failure weighs heavily; see the benchmark
``benchmarks/stopping_rules.py`` for what that does on real candidates.

All functions are pure and deterministic; nothing here draws random numbers.
"""

from __future__ import annotations

import math

from scipy.special import betainc

from .errors import InvalidSettings

#: Evaluation stopping rules (``EvaluationPolicy.stopping``): the seed's heuristic, Wald's SPRT, the Beta posterior.
RULE_SEED = "seed"
RULE_SPRT = "sprt"
RULE_BETA = "beta"
STOPPING_RULES: tuple[str, ...] = (RULE_SEED, RULE_SPRT, RULE_BETA)

#: Decisions of a sequential rule.
ACCEPT = "accept"  # the data say p ≥ p* (a good candidate)
REJECT = "reject"  # the data say p < p* (a bad candidate)


def check_error_rates(alpha: float, beta: float) -> None:
    """Raise :class:`InvalidSettings` unless 0 < α < 1, 0 < β < 1 and α + β < 1 (so log B < 0 < log A)."""
    for name, v in (("alpha", alpha), ("beta", beta)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v < 1.0):
            raise InvalidSettings(f"{name} must be a probability in (0, 1), not {v!r}")
    if alpha + beta >= 1.0:
        raise InvalidSettings(
            f"alpha + beta must be < 1 (the accept and reject regions would overlap), not {alpha} + {beta}"
        )


def sprt_hypotheses(p_star: float, delta: float) -> tuple[float, float]:
    """``(p0, p1) = (p* − δ, p* + δ)``; raises :class:`InvalidSettings` unless 0 < p0 < p1 < 1."""
    if not (math.isfinite(p_star) and math.isfinite(delta)) or delta <= 0.0:
        raise InvalidSettings(f"the SPRT indifference half-width delta must be > 0, not {delta!r}")
    p0, p1 = p_star - delta, p_star + delta
    if not 0.0 < p0 < p1 < 1.0:
        raise InvalidSettings(
            f"SPRT needs 0 < p* − delta < p* + delta < 1, not p* = {p_star}, delta = {delta} (p0 = {p0:g}, p1 = {p1:g})"
        )
    return p0, p1


def sprt_log_bounds(alpha: float, beta: float) -> tuple[float, float]:
    """Wald's boundaries in log form: ``(log A, log B) = (log((1 − β)/α), log(β/(1 − α)))``."""
    check_error_rates(alpha, beta)
    return math.log((1.0 - beta) / alpha), math.log(beta / (1.0 - alpha))


def sprt_llr(successes: int, n: int, p0: float, p1: float) -> float:
    """Log-likelihood ratio of H1: p = p1 against H0: p = p0 after ``successes`` of ``n`` Bernoulli trials."""
    _check_counts(successes, n)
    return successes * math.log(p1 / p0) + (n - successes) * math.log((1.0 - p1) / (1.0 - p0))


def sprt_decision(
    successes: int, n: int, *, p0: float, p1: float, alpha: float, beta: float
) -> tuple[str | None, float]:
    """``(ACCEPT | REJECT | None, Λ)``: accept once Λ ≥ log A, reject once Λ ≤ log B, else undecided."""
    log_a, log_b = sprt_log_bounds(alpha, beta)
    llr = sprt_llr(successes, n, p0, p1)
    if llr >= log_a:
        return ACCEPT, llr
    if llr <= log_b:
        return REJECT, llr
    return None, llr


def beta_tail(successes: int, n: int, p_star: float, prior_a: float = 1.0, prior_b: float = 1.0) -> float:
    """P(p ≥ p* | ``successes`` of ``n``) under a Beta(``prior_a``, ``prior_b``) prior.

    The posterior is Beta(a + k, b + n − k); its upper tail at p* is ``I_{1−p*}(b + n − k, a + k)`` (the symmetry
    1 − I_x(a, b) = I_{1−x}(b, a), which keeps precision where the tail is small).
    """
    _check_counts(successes, n)
    if not 0.0 < p_star < 1.0:
        raise InvalidSettings(f"p_star must be in (0, 1), not {p_star!r}")
    check_prior(prior_a, prior_b)
    return float(betainc(prior_b + n - successes, prior_a + successes, 1.0 - p_star))


def beta_decision(
    successes: int, n: int, *, p_star: float, alpha: float, beta: float, prior_a: float = 1.0, prior_b: float = 1.0
) -> tuple[str | None, float]:
    """``(ACCEPT | REJECT | None, P(p ≥ p* | data))``: accept once the tail ≥ 1 − α, reject once it is ≤ β."""
    check_error_rates(alpha, beta)
    tail = beta_tail(successes, n, p_star, prior_a, prior_b)
    if tail >= 1.0 - alpha:
        return ACCEPT, tail
    if tail <= beta:
        return REJECT, tail
    return None, tail


def check_prior(prior_a: float, prior_b: float) -> None:
    """Raise :class:`InvalidSettings` unless both Beta prior parameters are finite and > 0."""
    for name, v in (("prior_a", prior_a), ("prior_b", prior_b)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            raise InvalidSettings(f"{name} (Beta prior) must be finite and > 0, not {v!r}")


def _check_counts(successes: int, n: int) -> None:
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, not {successes} of {n}")
