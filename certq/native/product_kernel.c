/* One game of certq/solvers/product.py on the product of an abstraction and an automaton: the
 * backward search, round by round, as the numpy twin runs it (the same steps).
 *
 * A product state is (cell, automaton state); steps[c * n_q + q] is its round, -1 until won.
 * The frontier of a round holds the states won in the round before. For each (s', q') of it,
 * each automaton state q with reads[q][s'][q'] (q reads a valuation of s' that leads to q')
 * and each pair p with an entry on s' (the relation read backwards: rev_ptr, rev_pairs), the
 * product pair (q, p) has a product successor just won. In the pessimistic game its counter
 * pending[q * n_pairs + p] (its product successors not yet won; -1 for a pair that never
 * wins) drops by one, and the pair wins at zero; in the optimistic game it wins at once. A won
 * pair wins its state (p / n_in, q) in the next round unless the cell is barred or won.
 *
 * Scratch: frontier, 2 * n_cells * n_q int64 (this round's and the next's, (cell, q) each). */
#include <stdint.h>

void product_search(int64_t n_cells, int64_t n_in, int64_t n_q, int64_t n_pairs,
                    const int64_t *rev_ptr, const int32_t *rev_pairs, const uint8_t *reads,
                    const uint8_t *barred, int64_t pessimistic, int32_t *pending,
                    int64_t *steps, int64_t *frontier) {
    int64_t *now = frontier, *next = frontier + n_cells * n_q;
    int64_t size = 0;
    for (int64_t i = 0; i < n_cells * n_q; i++)
        if (steps[i] == 0) now[size++] = i;
    for (int64_t level = 1; size > 0; level++) {
        int64_t grown = 0;
        for (int64_t f = 0; f < size; f++) {
            const int64_t s = now[f] / n_q, q_next = now[f] % n_q;
            for (int64_t q = 0; q < n_q; q++) {
                if (!reads[(q * n_cells + s) * n_q + q_next]) continue;
                for (int64_t e = rev_ptr[s]; e < rev_ptr[s + 1]; e++) {
                    const int64_t p = rev_pairs[e];
                    if (pessimistic) {
                        int32_t *count = &pending[q * n_pairs + p];
                        if (*count <= 0 || --*count > 0) continue;
                    }
                    const int64_t c = p / n_in, state = c * n_q + q;
                    if (barred[c] || steps[state] >= 0) continue;
                    steps[state] = level;
                    next[grown++] = state;
                }
            }
        }
        int64_t *swap = now;
        now = next;
        next = swap;
        size = grown;
    }
}

/* The relation read backwards and the pessimistic game's counters, as Parts.of computes them
 * in numpy: rev_ptr (n_cells + 1) and rev_pairs (the pairs with an entry on each cell, in
 * increasing order: a counting sort), and pending[q * n_pairs + p], the sum over the entries
 * of pair p of |D(q, s')|, the automaton states q reaches reading s' (-1 for a pair without
 * entries or with an entry beyond the box). Scratch: width, n_q * n_cells int64. */
void product_prepare(int64_t n_cells, int64_t n_q, int64_t n_pairs, const int64_t *indptr,
                     const int32_t *indices, const uint8_t *reads, int64_t *rev_ptr,
                     int32_t *rev_pairs, int32_t *pending, int64_t *width) {
    for (int64_t q = 0; q < n_q; q++)
        for (int64_t s = 0; s < n_cells; s++) {
            int64_t w = 0;
            for (int64_t r = 0; r < n_q; r++) w += reads[(q * n_cells + s) * n_q + r];
            width[q * n_cells + s] = w;
        }
    for (int64_t s = 0; s <= n_cells; s++) rev_ptr[s] = 0;
    for (int64_t e = 0; e < indptr[n_pairs]; e++)
        if (indices[e] < n_cells) rev_ptr[indices[e] + 1]++;
    for (int64_t s = 0; s < n_cells; s++) rev_ptr[s + 1] += rev_ptr[s];
    for (int64_t p = 0; p < n_pairs; p++) {
        int leaves = indptr[p + 1] == indptr[p];
        for (int64_t q = 0; q < n_q; q++) pending[q * n_pairs + p] = 0;
        for (int64_t e = indptr[p]; e < indptr[p + 1]; e++) {
            const int64_t t = indices[e];
            if (t >= n_cells) {
                leaves = 1;
                continue;
            }
            rev_pairs[rev_ptr[t]++] = (int32_t)p;
            for (int64_t q = 0; q < n_q; q++) pending[q * n_pairs + p] += width[q * n_cells + t];
        }
        if (leaves)
            for (int64_t q = 0; q < n_q; q++) pending[q * n_pairs + p] = -1;
    }
    for (int64_t s = n_cells; s > 0; s--) rev_ptr[s] = rev_ptr[s - 1];
    rev_ptr[0] = 0;
}

/* The pessimistic game's input at each (cell, q) it wins in one step or more: the first input
 * all of whose product successors are won in fewer steps (policy -1 elsewhere), as
 * product_policy computes it in numpy. */
void product_policy(int64_t n_cells, int64_t n_in, int64_t n_q, const int64_t *indptr,
                    const int32_t *indices, const uint8_t *reads, const int64_t *steps,
                    int64_t *policy) {
    for (int64_t s = 0; s < n_cells; s++)
        for (int64_t q = 0; q < n_q; q++) {
            const int64_t here = steps[s * n_q + q];
            policy[s * n_q + q] = -1;
            if (here <= 0) continue;
            for (int64_t a = 0; a < n_in && policy[s * n_q + q] < 0; a++) {
                const int64_t p = s * n_in + a;
                int ok = indptr[p + 1] > indptr[p];
                for (int64_t e = indptr[p]; e < indptr[p + 1] && ok; e++) {
                    const int64_t t = indices[e];
                    if (t >= n_cells) {
                        ok = 0;
                        break;
                    }
                    for (int64_t r = 0; r < n_q && ok; r++) {
                        const int64_t there = steps[t * n_q + r];
                        if (reads[(q * n_cells + t) * n_q + r] && (there < 0 || there >= here))
                            ok = 0;
                    }
                }
                if (ok) policy[s * n_q + q] = a;
            }
        }
}
