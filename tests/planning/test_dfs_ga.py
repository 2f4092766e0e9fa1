"""modified-DFS and modified-GA against the thesis' worked examples (3.2.1, 3.2.2)."""

import numpy as np
import pytest

from pneu.planning.dfs import modified_dfs
from pneu.planning.ga import ModifiedGA

# Fig. 3.10: (column, row); "Back" is -row. Reconstructed from steps A-I of 3.2.1.
FIG_3_10 = [(1, 4), (2, 4), (2, 3), (3, 3), (4, 3), (2, 2), (2, 1), (1, 1), (1, 2)]
# Figs. 3.11-3.12: a 2 x 4 block holding the start and a 3-point column two cells away.
FIG_3_11 = [(i, j) for i in (1, 2) for j in (1, 2, 3, 4)] + [(4, 3), (4, 2), (4, 1)]


def _as_cells(points, result):
    return [[points[k] for k in sp] for sp in result.subpaths]


def test_fig_3_10_exact_subpaths():
    ij = np.array(FIG_3_10[::-1])  # input order must not matter
    pts = [tuple(p) for p in ij.tolist()]
    r = modified_dfs(ij, pts.index((1, 4)))
    assert _as_cells(pts, r) == [[(1, 4), (2, 4), (2, 3), (3, 3), (4, 3)],
                                 [(2, 2), (2, 1), (1, 1), (1, 2)]]
    assert r.run_of_subpath == [1, 1]
    assert r.counter == 9


def test_fig_3_11_unconnected_group_restarts_at_nearest_point():
    ij = np.array(FIG_3_11)
    r = modified_dfs(ij, FIG_3_11.index((1, 4)))
    # first run: one sub-path of 8 points ending at (1,3); second run from (4,3), the nearest to (1,4)
    assert _as_cells(FIG_3_11, r) == [[(1, 4), (2, 4), (2, 3), (2, 2), (2, 1), (1, 1), (1, 2), (1, 3)],
                                      [(4, 3), (4, 2), (4, 1)]]
    assert r.run_of_subpath == [1, 2]
    assert r.counter == 11


def test_priority_order_is_a_parameter():
    ij = np.array(FIG_3_10)
    r = modified_dfs(ij, 0, order=("back", "right", "left", "front"))
    # Back first: (1,4) has no back neighbour, so Right; then from (2,4) Back down the column
    assert _as_cells(FIG_3_10, r)[0] == [(1, 4), (2, 4), (2, 3), (2, 2), (2, 1), (1, 1), (1, 2)]
    with pytest.raises(ValueError):
        modified_dfs(ij, 0, order=("right", "right", "left", "front"))


def _ga(subpaths, xy, seed=0, **kw):
    return ModifiedGA([np.asarray(s) for s in subpaths], np.asarray(xy, float), 1.0, seed=seed, **kw)


def _line_subpaths():
    # five sub-paths on a line: 1 = [0,1], 2 = [2,3], ... spaced so that the DFS order is not the best
    xy = np.array([[0, 0], [1, 0], [9, 0], [10, 0], [3, 0], [4, 0], [12, 0], [13, 0], [6, 0], [7, 0]], float)
    subs = [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]]
    return subs, xy


def test_initial_individuals_swap_second_and_last():
    subs, xy = _line_subpaths()
    ga = _ga(subs, xy)
    first, second = ga.initial()
    assert first == ((1, False), (2, False), (3, False), (4, False), (5, False))
    assert second == ((1, False), (5, False), (3, False), (4, False), (2, False))
    # two sub-paths: step A skipped, a single initial individual
    assert len(_ga(subs[:2], xy).initial()) == 1


def test_link_length_and_ideal():
    subs, xy = _line_subpaths()
    ga = _ga(subs, xy)
    first = ga.initial()[0]
    # links 1->9, 10->3, 4->12, 13->6
    assert ga.link_length_mm(first) == pytest.approx(8 + 7 + 8 + 7)
    assert ga.ideal_mm(first) == 4.0


def test_first_round_crossover_picks_exactly_one_of_second_and_last():
    subs, xy = _line_subpaths()
    for seed in range(40):
        ga = _ga(subs, xy, seed=seed)
        first, second = ga.initial()
        picks = ga.picks(first, first_round=True)
        assert 0 in picks                                    # Sub-path 1 stays first without a pick
        assert (1 in picks) != (4 in picks)                  # exactly one of positions 2 and last
        child = ga.crossover(first, second, first_round=True)
        assert child[0] == (1, False)
        assert sorted(g for g, _ in child) == [1, 2, 3, 4, 5]



def test_split_rule_keeps_the_starter_first():
    subs, xy = _line_subpaths()
    ga = _ga(subs, xy, mutation_probability=1.0)
    first = ga.initial()[0]
    # every slot flips; Sub-path 1's flip triggers the split: starter, then positions 2..last reversed in
    # order and flipped (here flipped twice: the ordinary flip and the split's), new-Sub-path 1 last
    out = ga.mutate(first)
    assert out == ((5, False), (4, False), (3, False), (2, False), (1, False))
    order = ga.visit_order(out)
    assert order[0] == 0 and order.tolist() == [0, 8, 9, 6, 7, 4, 5, 2, 3, 1]
    assert not ga.unsplit(out) and ga.subpath_count(out) == 6 and ga.ideal_mm(out) == 5.0


def test_ga_is_seeded_deterministic_and_improves():
    subs, xy = _line_subpaths()
    a = _ga(subs, xy, seed=7).run()
    b = _ga(subs, xy, seed=7).run()
    assert a.order.tolist() == b.order.tolist() and a.history_mm == b.history_mm
    assert a.order[0] == 0 and sorted(a.order.tolist()) == list(range(10))
    assert all(x >= y for x, y in zip(a.history_mm, a.history_mm[1:]))  # selection keeps the best
    assert a.link_length_mm < 30.0                                       # beats the DFS order
    assert a.generations <= 2 * 5


def test_one_subpath_needs_no_ga():
    r = _ga([[0, 1, 2]], [[0, 0], [1, 0], [2, 0]]).run()
    assert r.order.tolist() == [0, 1, 2] and r.generations == 0 and r.link_length_mm == 0.0


def test_ga_stops_at_1_2_times_ideal():
    # sub-path 2 starts one cell from sub-path 1's end: the DFS order is already ideal
    r = _ga([[0, 1], [2, 3]], [[0, 0], [1, 0], [2, 0], [3, 0]]).run()
    assert r.generations == 0 and r.link_length_mm == 1.0
