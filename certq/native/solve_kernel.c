/* The hot loops of certq.solve in C: the reverse relation, the layers of the time-to-goal
 * games, and the residuals of one outward-rounded Bellman sweep.
 *
 * Each function computes exactly what its numpy counterpart computes (Reverse and
 * Reverse.layers in certq/solvers/games.py, Backup.residuals in certq/solution/bellman.py),
 * with the same rounded floating-point operations, so that both paths give identical results;
 * certq.native compiles this without fast-math or fused multiply-adds. Pairs are
 * p = cell * n_in + input; successor ids are the cells, then OUTSIDE (n_cells) and GOAL
 * (n_cells + 1).
 */

#include <math.h>
#include <stdint.h>

/* Entry indptr[p] of the relation's row pointers, int64 if wide, else int32 (as stored). */
static inline int64_t row(const void *indptr, int64_t wide, int64_t p) {
    return wide ? ((const int64_t *)indptr)[p] : ((const int32_t *)indptr)[p];
}

/* The reverse relation in one of two layouts; Reverse in certq/solvers/games.py chooses.
 *
 * Entries: ptr[v] .. ptr[v + 1] of pairs lists the pairs with successor v in increasing order,
 * one per entry of the relation (a repeated successor, repeated), as numpy's sort gives them.
 *
 * Records, by blocks of 64 consecutive pairs: a record (block b, mask m) in ptr[v] .. ptr[v + 1]
 * says that the pairs 64 b + i with bit i of m set list successor v. The pairs of a block have
 * neighbouring cells, hence often the same successors; a record holds the entries of a block
 * for one node, 12 bytes however many.
 */

/* Records and entries of every stride-th block (out[0], out[1]), a sample that estimates how
 * many entries a record holds; last is scratch of n_nodes. */
void sample(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
            int64_t n_nodes, int64_t stride, int32_t *last, int64_t *out) {
    for (int64_t v = 0; v < n_nodes; v++) last[v] = -1;
    out[0] = out[1] = 0;
    for (int64_t b = 0; 64 * b < n_pairs; b += stride) {
        const int64_t lo = row(indptr, wide, 64 * b);
        const int64_t hi = row(indptr, wide, 64 * b + 64 < n_pairs ? 64 * b + 64 : n_pairs);
        for (int64_t e = lo; e < hi; e++) {
            out[0] += last[indices[e]] != b;
            last[indices[e]] = (int32_t)b;
        }
        out[1] += hi - lo;
    }
}

/* The entries layout, by a counting sort: one pass counts each node's entries, one writes
 * each pair at its node's cursor (scratch of n_nodes); pending[p] gets the entries of pair p. */
void entries(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
             int64_t n_nodes, int64_t *ptr, int64_t *cursor, int32_t *pairs,
             int32_t *pending) {
    const int64_t n_entries = row(indptr, wide, n_pairs);
    for (int64_t v = 0; v <= n_nodes; v++) ptr[v] = 0;
    for (int64_t e = 0; e < n_entries; e++) ptr[indices[e] + 1]++;
    for (int64_t v = 0; v < n_nodes; v++) {
        ptr[v + 1] += ptr[v];
        cursor[v] = ptr[v];
    }
    for (int64_t p = 0; p < n_pairs; p++) {
        const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
        pending[p] = (int32_t)(hi - lo);
        for (int64_t e = lo; e < hi; e++) pairs[cursor[indices[e]]++] = (int32_t)p;
    }
}

/* The records layout in two steps.
 *
 * records() runs over the blocks in order and, per block, ORs each entry's bit into mask[v]
 * (scratch of n_nodes words) and lists the nodes it touched; it writes the block's records in
 * that order to node and bits (at most one per entry) and their end to ends[b], counts them per
 * node in ptr[v + 1] and writes each pair's number of distinct successors to pending. Returns
 * the number of records. */
int64_t records(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
                int64_t n_nodes, uint64_t *mask, int32_t *touched, int64_t *ptr,
                int32_t *pending, int32_t *node, uint64_t *bits, int64_t *ends) {
    for (int64_t v = 0; v < n_nodes; v++) mask[v] = 0;
    for (int64_t v = 0; v <= n_nodes; v++) ptr[v] = 0;
    int64_t n_records = 0;
    for (int64_t b = 0; 64 * b < n_pairs; b++) {
        const int64_t first = 64 * b, end = first + 64 < n_pairs ? first + 64 : n_pairs;
        int64_t n = 0;
        for (int64_t p = first; p < end; p++) {
            const int64_t i = p - first;
            const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
            int64_t repeats = 0;
            for (int64_t e = lo; e < hi; e++) {
                const int32_t v = indices[e];
                const uint64_t m = mask[v];
                touched[n] = v;  /* kept only if v is new to this block: no branch */
                n += m == 0;
                repeats += (m >> i) & 1;
                mask[v] = m | (uint64_t)1 << i;
            }
            pending[p] = (int32_t)(hi - lo - repeats);
        }
        for (int64_t k = 0; k < n; k++) {
            const int32_t v = touched[k];
            ptr[v + 1]++;
            node[n_records] = v;
            bits[n_records++] = mask[v];
            mask[v] = 0;
        }
        ends[b] = n_records;
    }
    for (int64_t v = 0; v < n_nodes; v++) ptr[v + 1] += ptr[v];
    return n_records;
}

/* The records grouped by node (a counting sort: block order is kept), into block and bits;
 * cursor is scratch of n_nodes. */
void place(int64_t n_blocks, int64_t n_nodes, const int64_t *ptr, int64_t *cursor,
           const int32_t *node, const uint64_t *from_bits, const int64_t *ends, int32_t *block,
           uint64_t *bits) {
    for (int64_t v = 0; v < n_nodes; v++) cursor[v] = ptr[v];
    for (int64_t b = 0, r = 0; b < n_blocks; b++) {
        for (; r < ends[b]; r++) {
            const int64_t at = cursor[node[r]]++;
            block[at] = (int32_t)b;
            bits[at] = from_bits[r];
        }
    }
}

/* Pair p resolved in layer t: steps[p] = t; its cell, if not resolved before, gets
 * cell_steps = t and joins the next layer. */
static inline void resolve(int64_t p, int64_t t, int64_t n_in, int32_t *steps,
                           int64_t *cell_steps, int64_t *next, int64_t *n_next) {
    steps[p] = (int32_t)t;
    const int64_t c = p / n_in;
    if (cell_steps[c] < 0) {
        cell_steps[c] = t;
        next[(*n_next)++] = c;
    }
}

/* Counter p of wait, uint16 if narrow (every count fits: half the memory the games walk at
 * random), else int32. */
static inline void set_wait(void *wait, int64_t narrow, int64_t p, int32_t n) {
    if (narrow) ((uint16_t *)wait)[p] = (uint16_t)n;
    else ((int32_t *)wait)[p] = n;
}

/* Whether entry of pair p resolves it: its counter is still positive and counts down to 0. */
static inline int counts_down(void *wait, int64_t narrow, int64_t p) {
    if (narrow) {
        uint16_t *w = (uint16_t *)wait;
        return w[p] != 0 && --w[p] == 0;
    }
    int32_t *w = (int32_t *)wait;
    return w[p] != 0 && --w[p] == 0;
}

/* One game, layer by layer from the n_frontier nodes of frontier (resolved at step 0), on the
 * entries layout (pairs) or, with pairs NULL, the records layout (block, bits).
 *
 * Only pairs with solvable[p] resolve. In the worst case (last), a pair is resolved when its
 * last successor is: it waits for its pending count of them. In the best case, when its first
 * one is. wait (n_pairs counters, see set_wait) and open (a word per block) are scratch: on
 * entries, wait[p] is what p still waits for (pending, or 1 in the best case; 0 where not
 * solvable), one read per entry; on records, open marks the pairs that still may resolve, and
 * in the worst case wait counts down pending. steps and cell_steps hold -1 where unresolved;
 * frontier and next (scratch) have room for n_cells + 1 nodes. */
void layers(int64_t n_pairs, int64_t n_in, const int64_t *ptr, const int32_t *pairs,
            const int32_t *block, const uint64_t *bits, const uint8_t *solvable,
            const int32_t *pending, int64_t last, void *wait, int64_t narrow, uint64_t *open,
            int32_t *steps, int64_t *cell_steps, int64_t *frontier, int64_t n_frontier,
            int64_t *next) {
    if (pairs || last)
        for (int64_t p = 0; p < n_pairs; p++)
            set_wait(wait, narrow, p, solvable[p] ? (last ? pending[p] : 1) : 0);
    if (!pairs) {
        for (int64_t b = 0; 64 * b < n_pairs; b++) open[b] = 0;
        for (int64_t p = 0; p < n_pairs; p++)
            open[p / 64] |= (uint64_t)(solvable[p] != 0) << (p % 64);
    }
    /* In the worst case a pair that lists a node which never resolves (OUTSIDE, a cell neither
     * resolved at step 0 nor solvable) never resolves either: close it now, and the layers
     * count down none of its other successors (SCOTS's vehicle: a quarter of them). */
    const int64_t n_cells = n_in > 0 ? n_pairs / n_in : 0;
    for (int64_t v = 0; last && v <= n_cells; v++) {
        if (v < n_cells && (cell_steps[v] >= 0 || solvable[v * n_in])) continue;
        for (int64_t r = ptr[v]; r < ptr[v + 1]; r++) {
            if (pairs) set_wait(wait, narrow, pairs[r], 0);
            else open[block[r]] &= ~bits[r];
        }
    }
    for (int64_t t = 1; n_frontier > 0; t++) {
        int64_t n_next = 0;
        for (int64_t i = 0; i < n_frontier; i++) {
            const int64_t v = frontier[i];
            /* The loop waits on memory at 1e7 pairs: fetch the row pointers and first entries
             * or records of the nodes a few places ahead. */
            if (i + 16 < n_frontier) __builtin_prefetch(ptr + frontier[i + 16]);
            if (i + 8 < n_frontier) {
                const int64_t ahead = ptr[frontier[i + 8]];
                __builtin_prefetch(pairs ? (const void *)(pairs + ahead) : block + ahead);
                if (!pairs) __builtin_prefetch(bits + ahead);
            }
            for (int64_t r = ptr[v]; r < ptr[v + 1]; r++) {
                if (pairs) {
                    if (counts_down(wait, narrow, pairs[r]))
                        resolve(pairs[r], t, n_in, steps, cell_steps, next, &n_next);
                    continue;
                }
                const int64_t b = block[r];
                uint64_t m = bits[r] & open[b];
                if (!last) open[b] &= ~m;
                while (m) {
                    const int64_t p = 64 * b + __builtin_ctzll(m);
                    m &= m - 1;
                    if (!last || counts_down(wait, narrow, p))
                        resolve(p, t, n_in, steps, cell_steps, next, &n_next);
                }
            }
        }
        int64_t *swap = frontier;
        frontier = next;
        next = swap;
        n_frontier = n_next;
    }
}

/* bellman.max_change: fold |a - b| (0 where a == b, so equal infinities too; NaN where
 * either is NaN) into the running maximum *m, a NaN staying as in np.max. */
static inline void fold_change(double a, double b, double *m) {
    const double d = a == b ? 0.0 : fabs(a - b);
    if (!isnan(*m) && !(d <= *m)) *m = d;
}

/* Backup.residuals: max |T q - q| of both tables (out[0] low, out[1] high), rounded up.
 * v_low, v_high are Backup.values of q (n_cells + 2); q, g and the tables are (n_cells * n_in);
 * lo_term, hi_term (n_cells), never NaN. The terminal values mix in as np.fmin and np.fmax do:
 * a NaN Bellman part (no successors, or inf - inf) is dropped. A NaN successor value comes from
 * a NaN entry of q, whose own change is NaN: the residual is NaN whatever the extremes do with
 * it, so they need not propagate it as np.minimum and np.maximum would. */
void residuals(int64_t n_cells, int64_t n_in, const void *indptr, int64_t wide,
               const int32_t *indices,
               const double *v_low, const double *v_high, const double *g_low,
               const double *g_high, const double *lo_term, const double *hi_term,
               double gamma, const double *q_low, const double *q_high, double *out) {
    double m_low = 0.0, m_high = 0.0;
    for (int64_t s = 0; s < n_cells; s++) {
        for (int64_t p = s * n_in; p < (s + 1) * n_in; p++) {
            const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
            double low = NAN, high = NAN;
            if (hi > lo) {
                double worst = v_low[indices[lo]], best = v_high[indices[lo]];
                for (int64_t e = lo + 1; e < hi; e++) {
                    const double x = v_low[indices[e]], y = v_high[indices[e]];
                    worst = x < worst ? x : worst;
                    best = y > best ? y : best;
                }
                low = down(g_low[p] + down(gamma * worst));
                high = up(g_high[p] + up(gamma * best));
            }
            fold_change(low < lo_term[s] ? low : lo_term[s], q_low[p], &m_low);
            fold_change(high > hi_term[s] ? high : hi_term[s], q_high[p], &m_high);
        }
    }
    out[0] = up(m_low);
    out[1] = up(m_high);
}
