"""Two effects at once: pairs refitted jointly, kept only if they earn it on withheld data.

A real rig seldom has one effect. After the single candidates are fitted and
ranked on the withheld data (:func:`hubbeam_ros.gap.diagnosis.diagnose`), pairs
are refitted *jointly* (never each effect at the value it was fitted alone,
which made a 1.1 motor gain with a 0.2 V dead band look `unexplained`: the pair
reached 12.7 where the issue tried it):

- the screen: every other effect fitted on top of the best single; its best
  :data:`PAIR_TOP` - 1 by fit gap, and the pair of the second and third
  singles;
- the pairs that can mask one another (:func:`masking_pairs`: two
  one-parameter effects on the drive signal), whatever the singles say: a
  0.2 V dead band under a 1.1 gain leaves a 2 V command at 1.98 V, so each
  alone fits nearly its nominal value and no single ranks high (on the
  benchmark's pulse bag the best single was `hub_stiction`).

Two one-parameter effects are fitted on one grid over both,
:data:`JOINT_GRID` points per axis, then zoomed (the valley of a masked pair
is narrow and diagonal); a pair with a two-parameter effect by block
coordinate descent, the second effect fitted on top of the first, then the
first refitted on top of the second, :data:`PAIR_ROUNDS` times, and then all
its parameters moved together from there (``polish_joint``: a local design
and Newton steps, :func:`hubbeam_ros.gap.diagnosis.local_fit`), which also
gives each parameter its marginal sigma.

A pair earns its place only on withheld data: its gap must be below the best
single's by at least :data:`PAIR_MIN_GAIN` of what that single leaves above the
floor, and by at least the floor's own uncertainty (``NONE_MARGIN - 1`` floors,
0.25: a single near the floor needs a pair that goes below it). A second effect fitted on the fit data always lowers the *fit* gap a
little (one more parameter); on data it was not fitted on, a spurious second
effect gains nothing, or loses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

from .candidates import Candidate

__all__ = ["PAIR_TOP", "PAIR_MIN_GAIN", "PAIR_ROUNDS", "JOINT_GRID", "PairFit", "compatible", "masking_pairs",
           "fit_pair", "joint_candidate"]

#: Pairs refitted jointly: this many less one from the screen, plus the second and third singles.
PAIR_TOP = 3
#: A pair must close at least this share of what the best single leaves above the floor (withheld data).
#: 0.3 let a 0.994 strain gain ride on a true 0.036 kg tip mass (10 s bags: 1.35 -> 1.20 floors, 43 %:
#: the two-mode model's truncation on a heavier tip, which the nominal floor does not hold).
PAIR_MIN_GAIN = 0.5
#: Points per axis of the coarse grid of a joint two-parameter fit (a masked pair lies on a narrow
#: ridge: a 1.1 gain with a 0.2 V dead band fits 0.96 on its fit bag, 1.05 with 0.1 V already 1.49,
#: and the singles' 5 x 5 grid, steps of 0.25 and 0.375 V, passes it by).
JOINT_GRID = 9
#: Rounds of the joint refit (each: the second effect given the first, the first given the second).
PAIR_ROUNDS = 1


@dataclass
class PairFit:
    """A jointly refitted pair: both candidates, their values, the combined model."""

    first: Candidate
    second: Candidate
    values_first: list[float]
    values_second: list[float]
    spec: object
    fit_gap: float
    evaluations: int
    #: Marginal 1-sigma of each value, from the Hessian of the joint objective (the joint grid, or the
    #: joint polish after block coordinate descent); None where not known (no polish, or a Hessian
    #: that is not positive definite).
    sigma: list[float | None] | None = None

    @property
    def names(self) -> list[str]:
        return [self.first.effect, self.second.effect]


def compatible(a: Candidate, b: Candidate) -> bool:
    """Two sliding-friction levels (Coulomb, viscous) trade off against each other: not a pair.

    Stiction with either is one (the spring law keeps its own levels)."""
    if a.effect == b.effect:
        return False
    return not (a.family == "hub" and b.family == "hub" and "hub_stiction" not in (a.effect, b.effect))


def masking_pairs(cands: Sequence[Candidate]) -> list[tuple[Candidate, Candidate]]:
    """The one-parameter pairs that act on one signal (the drive's: gain, dead band, delay), always tried jointly.

    Two effects on one signal can mask one another, so that each alone fits
    its nominal value and no single points at the pair: a 0.2 V dead band under
    a 1.1 gain leaves a 2 V command at 1.98 V, and the dead band alone fits
    0 V, the gain alone 1.01. Effects on different signals (a hub friction and a
    strain gain) each show alone, and are found by the screen on top of the
    best single instead."""
    out = []
    for i, a in enumerate(cands):
        for b in cands[i + 1:]:
            if a.family == b.family == "drive" and len(a.params) == len(b.params) == 1 and compatible(a, b):
                out.append((a, b))
    return out


def joint_candidate(a: Candidate, b: Candidate) -> Candidate:
    """``a`` and ``b`` as one candidate over both parameter sets (a grid over both at once)."""
    na = len(a.params)
    return Candidate(f"{a.effect}+{b.effect}", a.params + b.params,
                     lambda s, v: b.build(a.build(s, v[:na]), v[na:]), a.family, robust=a.robust or b.robust)


def fit_pair(a: Candidate, b: Candidate, values_a: Sequence[float], nominal, fit_one: Callable,
             rounds: int = PAIR_ROUNDS, polish_joint: Callable | None = None) -> PairFit:
    """Fit ``a`` and ``b`` jointly, starting from ``a``'s single fit ``values_a``.

    ``fit_one(candidate, base_spec, n_coarse=None)`` fits one candidate on top of ``base_spec``
    and returns a :class:`~hubbeam_ros.gap.diagnosis.Fit`. Two one-parameter
    effects are fitted on one grid over both (a gain and a dead band that mask
    each other are found only so); larger pairs by block coordinate descent,
    then, given ``polish_joint(joint_candidate, start_values)`` (a ``Fit``), all
    parameters together from the descent's values; the polish is kept if its
    fit gap is no worse.
    """
    na = len(a.params)
    if na + len(b.params) == 2:
        f = fit_one(joint_candidate(a, b), nominal, JOINT_GRID)
        return PairFit(a, b, list(f.values[:na]), list(f.values[na:]), f.spec, f.fit_gap, f.evaluations, list(f.sigma))
    va = list(values_a)
    evals = 0
    fb = fa = None
    for _ in range(max(1, rounds)):
        fb = fit_one(b, a.spec(nominal, va))
        fa = fit_one(a, b.spec(nominal, fb.values))
        va = list(fa.values)
        evals += fb.evaluations + fa.evaluations
    if polish_joint is not None:
        fj = polish_joint(joint_candidate(a, b), va + list(fb.values))
        evals += fj.evaluations
        if fj.fit_gap <= fa.fit_gap:
            return PairFit(a, b, list(fj.values[:na]), list(fj.values[na:]), fj.spec, fj.fit_gap, evals, list(fj.sigma))
    return PairFit(a, b, va, list(fb.values), fa.spec, fa.fit_gap, evals)
