"""A ScoredSet chooses as ScoreHeuristic.choose's scan does, whatever was added and removed."""

import random

from hypothesis import given, settings, strategies as st

from skymason.planner.heuristics import RandomHeuristic, ScoredSet, ScoreHeuristic, choice_set


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 60), ties=st.booleans())
def test_scored_set_best_is_the_scan_minimum(seed, n, ties):
    rng = random.Random(seed)
    score = {b: float(rng.randint(0, 3)) if ties else rng.random() for b in range(n)}
    h = ScoreHeuristic("t", score)
    s = choice_set(h, rng.sample(range(n), rng.randint(0, n)))
    assert type(s) is ScoredSet
    for _ in range(300):
        r = rng.random()
        b = rng.randrange(n)
        if r < 0.4:
            s.add(b)
        elif r < 0.7:
            s.discard(b)
        elif r < 0.75:
            s |= {b, rng.randrange(n)}
        elif r < 0.8 and s:
            s.remove(next(iter(s)))
        elif r < 0.85:
            s.update([b], [rng.randrange(n)])
        if s:
            assert h.choose(s) == min(s, key=lambda x: (score[x], x)) == h.choose(set(s))


def test_a_set_of_another_score_or_heuristic_is_scanned():
    a, b = ScoreHeuristic("a", {1: 0.0, 2: 1.0}), ScoreHeuristic("b", {1: 1.0, 2: 0.0})
    s = choice_set(a, [1, 2])
    assert a.choose(s) == 1 and b.choose(s) == 2
    assert type(choice_set(RandomHeuristic("h0", random.Random(0)), [1])) is set
