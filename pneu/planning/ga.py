"""modified-GA (thesis 3.2.2): link a layer's sub-paths with the least total link length.

Genome. The starter (first point of Sub-path 1) is gene 0 and never moves, so a layer always starts where
the layer-to-layer strategy (3.3) put it. The rest of Sub-path 1 is gene 1 and sub-paths 2..m are genes
2..m. An individual is the sequence of ``(gene, reversed)`` slots after the starter. While gene 1 sits in
the first slot unreversed, it is simply the continuation of Sub-path 1 (the thesis' unsplit form); once
the split rule (Fig. 3.21) has moved it, the starter is a sub-path of its own.

Steps, as 3.2.2 A-F with the modifications that make it "modified":

- A. two initial individuals: the DFS order 1..m, and the same with the 2nd and last swapped
  (skipped for m = 2, where both are the same; no GA at all for m = 1);
- B. evaluation: total link length (sum of the straight links end -> start between consecutive
  sub-paths), compared with the ideal: every link one cell side long, (count - 1) * cell (Fig. 3.16);
- C. selection: the population is always the two shortest distinct individuals found so far;
- D. order crossover (Fig. 3.17): slots picked from the first (best) parent keep their gene and
  orientation, the other slots are filled with the remaining genes in the second parent's order; Sub-path 1
  stays first without being picked; in the first round the picks include exactly one of the 2nd and last
  positions, else the offspring would equal one of the initial individuals (Figs. 3.19-3.20);
- E. flip mutation (Fig. 3.18): each slot reverses with a low probability; reversing Sub-path 1 would move
  the starter, so it is split into the starter and new-Sub-path 1, which is flipped, the starter links to
  the last point of the overall path and positions 2..last are flipped again (Fig. 3.21; 6.1.4, Fig. 6.27:
  "IJ is reversed and breaks into a point I and a sub-path QJ");
- F. repeat until the link length is under 1.2x the ideal or the generation count reaches 2x the number
  of sub-paths.

Seeded with ``numpy.random.default_rng(seed)``: the same layer and seed give the same result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Slot = tuple[int, bool]
Individual = tuple[Slot, ...]


@dataclass
class GaResult:
    order: np.ndarray          # point indices of the layer in visiting order, starting at the starter
    pieces: list[tuple[int, bool, int]]  # (gene, reversed, length) in visiting order, gene 0 = starter
    link_length_mm: float
    ideal_mm: float
    generations: int
    history_mm: list[float]    # best link length after each generation (index 0 = initial)


class ModifiedGA:
    def __init__(self, subpaths: list[np.ndarray], xy_mm: np.ndarray, cell_mm: float, seed: int = 0,
                 mutation_probability: float = 0.2, ratio_to_ideal: float = 1.2):
        if not subpaths:
            raise ValueError("no sub-paths")
        self.m = len(subpaths)
        self.cell_mm = float(cell_mm)
        self.rng = np.random.default_rng(seed)
        self.p_mut = float(mutation_probability)
        self.ratio = float(ratio_to_ideal)
        first = np.asarray(subpaths[0])
        self.genes: list[np.ndarray] = [first[:1], first[1:]] + [np.asarray(p) for p in subpaths[1:]]
        self.has_tail = len(first) > 1
        ends = np.array([[g[0], g[-1]] if len(g) else [-1, -1] for g in self.genes])
        self.start_xy = xy_mm[np.maximum(ends[:, 0], 0)]
        self.end_xy = xy_mm[np.maximum(ends[:, 1], 0)]
        self._cache: dict[Individual, float] = {}

    # ------------------------------------------------------------------ genome helpers
    def initial(self) -> list[Individual]:
        genes = ([1] if self.has_tail else []) + list(range(2, self.m + 1))
        first = tuple((g, False) for g in genes)
        if self.m <= 2:
            return [first]  # step A skipped: swapping the 2nd and last changes nothing
        second = list(first)
        k2 = 1 if self.has_tail else 0  # slot of thesis position 2
        second[k2], second[-1] = second[-1], second[k2]
        return [first, tuple(second)]

    def unsplit(self, ind: Individual) -> bool:
        return self.has_tail and len(ind) > 0 and ind[0] == (1, False)

    def subpath_count(self, ind: Individual) -> int:
        return self.m + (0 if (self.unsplit(ind) or not self.has_tail) else 1)

    def ideal_mm(self, ind: Individual) -> float:
        return (self.subpath_count(ind) - 1) * self.cell_mm  # Fig. 3.16

    def link_length_mm(self, ind: Individual) -> float:
        got = self._cache.get(ind)
        if got is not None:
            return got
        pos = self.end_xy[0]
        total = 0.0
        for k, (g, rev) in enumerate(ind):
            a, b = (self.end_xy[g], self.start_xy[g]) if rev else (self.start_xy[g], self.end_xy[g])
            if not (k == 0 and g == 1 and not rev):  # the unsplit Sub-path 1 continues without a link
                total += float(np.hypot(*(a - pos)))
            pos = b
        self._cache[ind] = total
        return total

    # ------------------------------------------------------------------ operators
    def picks(self, first: Individual, first_round: bool) -> set[int]:
        """Slots of ``first`` that the offspring keeps (step D)."""
        n = len(first)
        fixed = 1 if self.unsplit(first) else 0  # Sub-path 1 stays first without being picked
        pickable = np.arange(fixed, n)
        if len(pickable) == 0:
            return set(range(n))
        picks = self.rng.random(len(pickable)) < 0.5
        pos2, last = 0, len(pickable) - 1  # thesis positions 2 and last, within the pickable slots
        if first_round and pos2 != last:
            one = pos2 if self.rng.random() < 0.5 else last
            picks[pos2] = picks[last] = False
            picks[one] = True  # exactly one of the 2nd and last (Figs. 3.19-3.20)
        if not picks.any():
            picks[self.rng.integers(len(picks))] = True
        return set(range(fixed)) | set(int(pickable[k]) for k in np.flatnonzero(picks))

    def crossover(self, first: Individual, second: Individual, first_round: bool) -> Individual:
        """Step D. Slot k of the result keeps ``first[k]`` where picked, else the next unused gene of ``second``."""
        picked_slots = self.picks(first, first_round)
        picked_genes = {first[k][0] for k in picked_slots}
        fill = iter([s for s in second if s[0] not in picked_genes])
        return tuple(first[k] if k in picked_slots else next(fill) for k in range(len(first)))

    def mutate(self, ind: Individual) -> Individual:
        """Step E with the Sub-path-1 split rule (Fig. 3.21)."""
        flips = self.rng.random(len(ind)) < self.p_mut
        out = list(ind)
        split = False
        for k, (g, rev) in enumerate(ind):
            if not flips[k]:
                continue
            if k == 0 and self.unsplit(ind):
                split = True
            else:
                out[k] = (g, not rev)
        if split:
            # starter -> last point of the overall path, positions 2..last flipped again, then new-Sub-path 1
            # (flipped twice, so in its original direction) at the end
            out = [(g, not rev) for g, rev in reversed(out[1:])] + [(1, False)]
        return tuple(out)

    # ------------------------------------------------------------------ the loop
    def run(self) -> GaResult:
        pop = self.initial()
        pop.sort(key=self.link_length_mm)
        history = [self.link_length_mm(pop[0])]
        gen = 0
        if self.m > 1:
            while (self.link_length_mm(pop[0]) > self.ratio * self.ideal_mm(pop[0]) + 1e-9
                   and gen < 2 * self.m):
                gen += 1
                child = self.mutate(self.crossover(pop[0], pop[-1], first_round=(gen == 1)))
                cands = pop + ([child] if child not in pop else [])
                cands.sort(key=self.link_length_mm)  # stable: an equal newcomer does not displace a parent
                pop = cands[:2]
                history.append(self.link_length_mm(pop[0]))
        best = pop[0]
        return GaResult(self.visit_order(best), self.pieces(best), self.link_length_mm(best),
                        self.ideal_mm(best), gen, history)

    def pieces(self, ind: Individual) -> list[tuple[int, bool, int]]:
        return [(0, False, 1)] + [(g, rev, len(self.genes[g])) for g, rev in ind]

    def visit_order(self, ind: Individual) -> np.ndarray:
        parts = [self.genes[0]] + [self.genes[g][::-1] if rev else self.genes[g] for g, rev in ind]
        return np.concatenate(parts).astype(np.int64)
