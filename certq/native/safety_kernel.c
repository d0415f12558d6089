/* The two safety games of certq/solvers/safety.py in one call: the relation read backwards
 * (the predecessor pairs of every cell, by a counting sort), then the backward elimination of
 * each game, layer by layer, as the numpy twin runs it (the same sets, the same rounds).
 *
 * A pair lives while its count ``pending`` is positive; each of its entries on a lost cell
 * takes one from it. A cell is lost when it starts lost, or when it is ``mortal`` and its last
 * live pair dies. The pessimistic game (winning) starts every pair with a successor and no
 * OUTSIDE or GOAL entry at 1, the rest at 0; every cell is mortal. The optimistic game
 * (hopeful) starts each pair at its number of cell entries; the cells inside the goal (and
 * in no avoid box) are not mortal.
 *
 * In: the CSR relation (indptr int32, or int64 when wide), lost_low (avoid_meets | goal_inside)
 * and lost_high (avoid_inside) as uint8 per cell, at_goal (goal_inside & ~avoid_inside).
 * Out: lost_low, lost_high updated; live_low / live_high per pair (pending > 0); rounds[2].
 * Scratch: ptr (n_cells + 1), cursor (n_cells), pairs (entries), pending (pairs), live,
 * frontier and next (n_cells each). */
#include <stdint.h>

/* One game's elimination from pending (set) and lost (updated); returns its rounds. */
static int64_t eliminate(int64_t n_cells, int64_t n_in, const int64_t *ptr,
                         const int32_t *pairs, int32_t *pending, uint8_t *lost,
                         const uint8_t *immortal, int32_t *live, int32_t *frontier,
                         int32_t *next) {
    int64_t size = 0, rounds = 0;
    for (int64_t c = 0; c < n_cells; c++) {
        int32_t n = 0;
        for (int64_t a = 0; a < n_in; a++) n += pending[c * n_in + a] > 0;
        live[c] = n;
        if (n == 0 && !(immortal && immortal[c])) lost[c] = 1;
        if (lost[c]) frontier[size++] = (int32_t)c;
    }
    while (size > 0) {
        int64_t grown = 0;
        for (int64_t f = 0; f < size; f++) {
            const int64_t v = frontier[f];
            for (int64_t e = ptr[v]; e < ptr[v + 1]; e++) {
                const int32_t p = pairs[e];
                if (pending[p] <= 0 || --pending[p] > 0) continue;
                const int64_t c = p / n_in;
                if (--live[c] == 0 && !(immortal && immortal[c]) && !lost[c]) {
                    lost[c] = 1;
                    next[grown++] = (int32_t)c;
                }
            }
        }
        int32_t *swap = frontier;
        frontier = next;
        next = swap;
        size = grown;
        rounds++;
    }
    return rounds;
}

void safety_games(int64_t n_cells, int64_t n_in, const void *indptr, int64_t wide,
                  const int32_t *indices, uint8_t *lost_low, uint8_t *lost_high,
                  const uint8_t *at_goal, uint8_t *live_low, uint8_t *live_high,
                  int64_t *rounds, int64_t *ptr, int64_t *cursor, int32_t *pairs,
                  int32_t *pending, int32_t *live, int32_t *frontier, int32_t *next) {
    const int64_t n_pairs = n_cells * n_in, n_entries = row(indptr, wide, n_pairs);
    for (int64_t v = 0; v <= n_cells; v++) ptr[v] = 0;
    for (int64_t e = 0; e < n_entries; e++)
        if (indices[e] < n_cells) ptr[indices[e] + 1]++;
    for (int64_t v = 0; v < n_cells; v++) {
        ptr[v + 1] += ptr[v];
        cursor[v] = ptr[v];
    }
    for (int64_t p = 0; p < n_pairs; p++) {
        const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
        int32_t cells = 0;
        for (int64_t e = lo; e < hi; e++)
            if (indices[e] < n_cells) { pairs[cursor[indices[e]]++] = (int32_t)p; cells++; }
        pending[p] = (hi > lo && cells == hi - lo) ? 1 : 0;
    }
    rounds[0] = eliminate(n_cells, n_in, ptr, pairs, pending, lost_low, 0, live, frontier,
                          next);
    for (int64_t p = 0; p < n_pairs; p++) live_low[p] = pending[p] > 0 && !lost_low[p / n_in];
    for (int64_t p = 0; p < n_pairs; p++) {
        const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
        int32_t cells = 0;
        for (int64_t e = lo; e < hi; e++) cells += indices[e] < n_cells;
        pending[p] = cells;
    }
    rounds[1] = eliminate(n_cells, n_in, ptr, pairs, pending, lost_high, at_goal, live,
                          frontier, next);
    for (int64_t p = 0; p < n_pairs; p++)
        live_high[p] = (pending[p] > 0 && !lost_high[p / n_in]) || at_goal[p / n_in];
}
