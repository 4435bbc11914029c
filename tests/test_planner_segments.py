"""Segments of binding points: coverage, chains, anchors and reachability (properties)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.segments import anchors, chain_bounds, find_segments, make_reachable, merge

masks = st.integers(min_value=2, max_value=40).flatmap(lambda n: st.tuples(
    st.lists(st.booleans(), min_size=n, max_size=n),
    st.lists(st.booleans(), min_size=n - 1, max_size=n - 1),
    st.lists(st.booleans(), min_size=n - 1, max_size=n - 1)))


@settings(max_examples=200, deadline=None)
@given(masks)
def test_segments_cover_exactly_the_bad_points(data):
    bad_point, bad_pair, linked = (np.array(a, dtype=bool) for a in data)
    bad_pair &= linked
    segs = find_segments(bad_point, bad_pair, linked)
    covered = np.zeros(bad_point.size, dtype=bool)
    for a, b in segs:
        assert not covered[a:b].any() and b > a
        covered[a:b] = True
        assert linked[a:b - 1].all()  # one chain
    expected = bad_point.copy()
    expected[:-1] |= bad_pair
    expected[1:] |= bad_pair
    np.testing.assert_array_equal(covered, expected)
    # neighbouring segments are separate only where the chain breaks
    for (_, b1), (a2, _) in zip(segs[:-1], segs[1:], strict=True):
        assert a2 > b1 or not linked[b1 - 1]
    assert merge(segs, linked) == segs


@settings(max_examples=200, deadline=None)
@given(masks, st.integers(min_value=0, max_value=2**32 - 1))
def test_reachable_segments_can_join_their_anchors(data, seed):
    bad_point, _, linked = (np.array(a, dtype=bool) for a in data)
    n = bad_point.size
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(n, 6)) * 1e-3
    bound = rng.uniform(0.0, 2e-3, n - 1)
    first, last = chain_bounds(linked)
    segs = make_reachable(find_segments(bad_point, np.zeros(n - 1, dtype=bool), linked), c, bound, linked)
    for seg in segs:
        assert first[seg[0]] <= seg[0] and seg[1] <= last[seg[0]]
        before, after = anchors(seg, linked)
        if before is not None and after is not None:
            assert np.linalg.norm(c[after, :3] - c[before, :3]) <= bound[before:after].sum()
