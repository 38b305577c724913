"""The job defaults, each declared once (the shape of rq's ``defaults.py``).

Defaults of the seed (Kim et al., IEEE T-RO 2013): Section III-C (N = 100 samples, e_p = 5 mm, e_R = 5°) and
Section VI (1000 candidates; early termination after the nominal trial and after 10 perturbed trials below 0.9;
selection "DcU+DbU", top 30). The job body (:mod:`worker.spec`), the limits (:mod:`worker.limits`) and the
``graspset generate`` flags all take their defaults from here. The science ones are also the simulator's library
defaults (:class:`sim.evaluation.EvaluationPolicy`, which cannot import this package); a unit test keeps the two
equal. Nothing is imported, so the enqueue side stays free of ``sim``. Units as in the job body: mm and degrees
at this edge, SI inside ``sim``.
"""

from __future__ import annotations

from typing import Literal

#: Candidates sampled per job (seed Section VI: 1000).
N_CANDIDATES = 1000
#: Job seed: the candidates and every trial derive from it.
SEED = 0
#: Perturbed trials per candidate (seed Section III-C: N = 100).
N_SAMPLES = 100
#: Expected positional error of the half-normal pose error (mm; seed Section III-C: 5 mm).
E_P_MM = 5.0
#: Expected rotational error (degrees; seed Section III-C: 5°).
E_R_DEG = 5.0
#: Infeasible perturbed trials (retreat pose collides) are left out of the means by default (issue 8).
INFEASIBLE_AS_FAILURE = False
#: Early termination on (seed Section VI) with its stage-2 sample count and threshold on the mean Measure B.
EARLY_TERMINATION = True
STAGE2_SAMPLES = 10
STAGE2_THRESHOLD = 0.9
#: How a candidate's perturbed trials stop (issue 13): "seed" (the heuristic above), "sprt" (Wald's test of
#: p ≥ P_STAR ± SPRT_DELTA at error rates ALPHA, BETA) or "beta" (a uniform-prior Beta posterior). SPRT is the
#: default: at the default N = 100, on the recorded candidates of two objects, it ran fewer trials than the seed's
#: rule (mug 705 vs 770, cylinder 585 vs 775) and selected the same set (mug) or a better one (cylinder: 8 of full
#: N's 8 against 7, one good candidate dropped against 3); Beta dropped more good ones
#: (benchmarks/results/stopping_rules_{mug,cylinder}_n100.json). The price: an accepted candidate's stored scores
#: come from the trials run until the decision (at least 27), so its confidence interval is wider.
STOPPING_RULES = ("seed", "sprt", "beta")
STOPPING: Literal["seed", "sprt", "beta"] = "sprt"
P_STAR = 0.9
ALPHA = 0.05
BETA = 0.05
SPRT_DELTA = 0.05
STOP_ON_ACCEPT = True
#: Static pre-filter before the nominal trial (two opposing contacts needed).
PREFILTER = True
#: Selection rule (seed Section VI, "DcU+DbU": among candidates with DbU ≥ 0.9 the top by DcU) and set size.
SELECTION_RULE = "DcU|DbU>=0.9"
TOP_N = 30
#: The trial-settings profiles (``sim.trial_settings.PROFILES``; a test checks that the names agree) and the default
#: one: the hand as built.
TRIAL_PROFILES = ("default", "paper")
PROFILE: Literal["default", "paper"] = "default"

#: Store an executable record (hand pose, final joints, object-in-hand pose, contact links) for every trial, not only
#: the candidate's nominal one (``records.per_trial``; off: a few hundred bytes per trial row).
RECORDS_PER_TRIAL = False

#: The formats a scored grasp set exports to (``GET /v1/grasp-sets/{id}?format=…``, ``graspset export``; written by
#: ``service.exports``), the first the default.
EXPORT_FORMATS = ("json", "csv", "acronym", "graspgen", "moveit")
