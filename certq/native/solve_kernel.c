/* The hot loops of certq.solve in C: the layers of the time-to-goal games (on the relation read
 * backwards of reverse_kernel.c), the outward-rounded Bellman sweep (with the residuals, the values and the greedy
 * strategies its callers read), the backups of listed pairs, and the evaluation of a strategy.
 *
 * Each function computes exactly what its numpy counterpart computes (layers in
 * certq/solvers/games.py; Backup.sweep, residuals, values and targets in
 * certq/solution/bellman.py; greedy and evaluate in certq/solvers/strategy.py),
 * with the same rounded floating-point operations, so that both paths give identical results;
 * certq.native compiles this without fast-math or fused multiply-adds. Pairs are
 * p = cell * n_in + input; successor ids are the cells, then OUTSIDE (n_cells) and GOAL
 * (n_cells + 1).
 */

#include <math.h>
#include <stdint.h>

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

/* Counter p of wait (or of pending), of width bytes: 1 (uint8) or 2 (uint16) where every count
 * fits, which shrinks the memory the games walk at random, else 4 (int32). */
static inline int32_t get_wait(const void *wait, int width, int64_t p) {
    if (width == 1) return ((const uint8_t *)wait)[p];
    if (width == 2) return ((const uint16_t *)wait)[p];
    return ((const int32_t *)wait)[p];
}

static inline void set_wait(void *wait, int width, int64_t p, int32_t n) {
    if (width == 1) ((uint8_t *)wait)[p] = (uint8_t)n;
    else if (width == 2) ((uint16_t *)wait)[p] = (uint16_t)n;
    else ((int32_t *)wait)[p] = n;
}

/* Whether entry of pair p resolves it: its counter is still positive and counts down to 0. */
static inline int counts_down(void *wait, int width, int64_t p) {
    if (width == 1) {
        uint8_t *w = (uint8_t *)wait;
        return w[p] != 0 && --w[p] == 0;
    }
    if (width == 2) {
        uint16_t *w = (uint16_t *)wait;
        return w[p] != 0 && --w[p] == 0;
    }
    int32_t *w = (int32_t *)wait;
    return w[p] != 0 && --w[p] == 0;
}

#define ALWAYS_INLINE static inline __attribute__((always_inline))

/* The layers of one game from the n_frontier nodes of frontier, as layers() describes them;
 * the layout (entries), the game (last) and the counters' width are constants in each copy
 * the compiler makes of this. */
ALWAYS_INLINE void walk(int64_t n_in, const int64_t *ptr, const int32_t *pairs,
                        const int32_t *block, const uint64_t *bits, void *wait, uint64_t *open,
                        int32_t *steps, int64_t *cell_steps, int64_t *frontier,
                        int64_t n_frontier, int64_t *next, const int entries, const int last,
                        const int width) {
    for (int64_t t = 1; n_frontier > 0; t++) {
        int64_t n_next = 0;
        for (int64_t i = 0; i < n_frontier; i++) {
            const int64_t v = frontier[i];
            /* The loop waits on memory at 1e7 pairs: fetch the row pointers and first entries
             * or records of the nodes a few places ahead. */
            if (i + 16 < n_frontier) __builtin_prefetch(ptr + frontier[i + 16]);
            if (i + 8 < n_frontier) {
                const int64_t ahead = ptr[frontier[i + 8]];
                __builtin_prefetch(entries ? (const void *)(pairs + ahead) : block + ahead);
                if (!entries) __builtin_prefetch(bits + ahead);
            }
            for (int64_t r = ptr[v]; r < ptr[v + 1]; r++) {
                if (entries) {
                    if (counts_down(wait, width, pairs[r]))
                        resolve(pairs[r], t, n_in, steps, cell_steps, next, &n_next);
                    continue;
                }
                const int64_t b = block[r];
                uint64_t m = bits[r] & open[b];
                if (!last) open[b] &= ~m;
                while (m) {
                    const int64_t p = 64 * b + __builtin_ctzll(m);
                    m &= m - 1;
                    if (!last || counts_down(wait, width, p))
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

/* One game, layer by layer from the n_frontier nodes of frontier (resolved at step 0), on the
 * entries layout (pairs) or, with pairs NULL, the records layout (block, bits).
 *
 * Only the pairs of the cells with solvable[c] resolve. In the worst case (last), a pair is
 * resolved when its last successor is: it waits for its pending count of them. In the best
 * case, when its first one is. pending has the width of the worst case's counters (see
 * set_wait). wait (n_pairs counters of width bytes) and open
 * (a word per block) are scratch: on entries, wait[p] is what p still waits for (pending, or 1
 * in the best case; 0 where not solvable), one read per entry; on records, open marks the
 * pairs that still may resolve, and in the worst case wait counts down pending. steps and
 * cell_steps hold -1 where unresolved; frontier and next (scratch) have room for n_cells + 1
 * nodes. */
void layers(int64_t n_pairs, int64_t n_in, const int64_t *ptr, const int32_t *pairs,
            const int32_t *block, const uint64_t *bits, const uint8_t *solvable,
            const void *pending, int64_t last, void *wait, int64_t width, uint64_t *open,
            int32_t *steps, int64_t *cell_steps, int64_t *frontier, int64_t n_frontier,
            int64_t *next) {
    const int64_t n_cells = n_in > 0 ? n_pairs / n_in : 0;
    const int counted = pairs || last, w = (int)width;
    if (!pairs)
        for (int64_t b = 0; 64 * b < n_pairs; b++) open[b] = 0;
    for (int64_t c = 0, p = 0; c < n_cells; c++) {
        const uint64_t on = solvable[c] != 0;
        for (int64_t a = 0; a < n_in; a++, p++) {
            if (counted) set_wait(wait, w, p, on ? (last ? get_wait(pending, w, p) : 1) : 0);
            if (!pairs) open[p >> 6] |= on << (p & 63);
        }
    }
    /* In the worst case a pair that lists a node which never resolves (OUTSIDE, a cell neither
     * resolved at step 0 nor solvable) never resolves either: close it now, and the layers
     * count down none of its other successors (SCOTS's vehicle: a quarter of them). */
    for (int64_t v = 0; last && v <= n_cells; v++) {
        if (v < n_cells && (cell_steps[v] >= 0 || solvable[v])) continue;
        for (int64_t r = ptr[v]; r < ptr[v + 1]; r++) {
            if (pairs) set_wait(wait, w, pairs[r], 0);
            else open[block[r]] &= ~bits[r];
        }
    }
#define WALK(E, L, W) walk(n_in, ptr, pairs, block, bits, wait, open, steps, cell_steps, \
                           frontier, n_frontier, next, E, L, W)
    if (!last && !pairs) WALK(0, 0, 1);  /* records, best case: no counters */
    else if (!last) WALK(1, 0, 1);       /* entries, best case: counters of 1 */
    else if (pairs) {
        if (w == 1) WALK(1, 1, 1);
        else if (w == 2) WALK(1, 1, 2);
        else WALK(1, 1, 4);
    } else {
        if (w == 1) WALK(0, 1, 1);
        else if (w == 2) WALK(0, 1, 2);
        else WALK(0, 1, 4);
    }
#undef WALK
}

/* The two tables of the time-to-goal games from their steps, and their cells' values (solve_game
 * in certq/solvers/games.py): q[p] = 0 where the cell of pair p is at the goal (at_low, at_high),
 * else value[steps[p]], and the last of the n_value values (never) where steps[p] is -1; v[c] =
 * max over the inputs of q (Backup.values; no q is NaN), then OUTSIDE and GOAL (pseudo). The
 * value indices the pairs of cell c take are marked in row low_class[c] of seen_low and row
 * high_class[c] of seen_high (rows of n_value bytes, zeroed by the caller), from which
 * games.game_residuals derives the residuals. */
void game_tables(int64_t n_cells, int64_t n_in, const int32_t *low_steps,
                 const int32_t *high_steps, const double *value, int64_t n_value,
                 const uint8_t *at_low, const uint8_t *at_high, const uint8_t *low_class,
                 const uint8_t *high_class, const double *pseudo, double *q_low,
                 double *q_high, double *v_low, double *v_high, uint8_t *seen_low,
                 uint8_t *seen_high) {
    for (int64_t c = 0, p = 0; c < n_cells; c++) {
        double top_low = 0.0, top_high = 0.0;
        uint8_t *mark_low = seen_low + low_class[c] * n_value;
        uint8_t *mark_high = seen_high + high_class[c] * n_value;
        for (int64_t a = 0; a < n_in; a++, p++) {
            const int32_t sl = low_steps[p], sh = high_steps[p];
            const int64_t il = sl < 0 ? n_value - 1 : sl, ih = sh < 0 ? n_value - 1 : sh;
            const double l = at_low[c] ? 0.0 : value[il], h = at_high[c] ? 0.0 : value[ih];
            q_low[p] = l;
            q_high[p] = h;
            mark_low[il] = mark_high[ih] = 1;
            top_low = a == 0 || l > top_low ? l : top_low;
            top_high = a == 0 || h > top_high ? h : top_high;
        }
        v_low[c] = top_low;
        v_high[c] = top_high;
    }
    v_low[n_cells] = v_high[n_cells] = pseudo[0];
    v_low[n_cells + 1] = v_high[n_cells + 1] = pseudo[1];
}

/* bellman.max_change: fold |a - b| (0 where a == b, so equal infinities too; NaN where
 * either is NaN) into the running maximum *m, a NaN staying as in np.max. */
static inline void fold_change(double a, double b, double *m) {
    const double d = a == b ? 0.0 : fabs(a - b);
    if (!isnan(*m) && !(d <= *m)) *m = d;
}

/* The Bellman sweep of Backup in certq/solution/bellman.py, pair by pair: the successor values
 * v_low, v_high (n_cells + 2: OUTSIDE and GOAL last), the rewards g and the terminal values of
 * the pair's cell (lo_term, hi_term: never NaN). */
typedef struct {
    const int32_t *indices;
    const double *v_low, *v_high;  /* the value of node i at stride * i */
    const double *g_low, *g_high, *lo_term, *hi_term;
    double gamma;
} backup_t;

/* v_low and v_high (n values each) into one array, v_low[i] at 2 i and v_high[i] at 2 i + 1;
 * returns whether one of them is NaN. */
static int interleave(int64_t n, const double *v_low, const double *v_high, double *v) {
    int nan = 0;
    for (int64_t i = 0; i < n; i++) {
        v[2 * i] = v_low[i];
        v[2 * i + 1] = v_high[i];
        nan |= (v_low[i] != v_low[i]) | (v_high[i] != v_high[i]);
    }
    return nan;
}

/* One outward-rounded backup of pair p of cell s, both tables, from its successor entries
 * lo .. hi, as Backup.sweep and Backup.targets compute it: the least (greatest) successor
 * value; g + gamma w rounded down (up); a NaN Bellman part (no successors, a NaN successor
 * value, or inf - inf) dropped for the terminal value, as np.fmin (np.fmax) do, which return the
 * Bellman part on ties. np.minimum.reduceat would make the extreme NaN where a successor value
 * is: with nans (some value is NaN), a flag per table says so instead, and the Bellman part is
 * then dropped, as numpy's NaN is. With track, *at_low and *at_high get the first successor
 * entry that attains the extreme, or -1 where the terminal value is the result. */
ALWAYS_INLINE void backup_pair(const backup_t *b, int64_t p, int64_t s, int64_t lo, int64_t hi,
                               double *q_low, double *q_high, int64_t *at_low,
                               int64_t *at_high, const int track, const int nans,
                               const int stride) {
    const double gamma = b->gamma, *g_low = b->g_low, *g_high = b->g_high;
    const double *v_low = b->v_low, *v_high = b->v_high;
    const int32_t *indices = b->indices;
    double low = 0.0, high = 0.0;
    int keep_low = 0, keep_high = 0;
    int64_t first_low = lo, first_high = lo;
    if (hi > lo) {
        double worst = v_low[stride * indices[lo]], best = v_high[stride * indices[lo]];
        int nan_low = nans && worst != worst, nan_high = nans && best != best;
        for (int64_t e = lo + 1; e < hi; e++) {
            const double x = v_low[stride * indices[e]], y = v_high[stride * indices[e]];
            if (track) {
                first_low = x < worst ? e : first_low;
                first_high = y > best ? e : first_high;
            }
            worst = x < worst ? x : worst;
            best = y > best ? y : best;
            if (nans) {
                nan_low |= x != x;
                nan_high |= y != y;
            }
        }
        low = down(g_low[p] + down(gamma * worst));
        high = up(g_high[p] + up(gamma * best));
        keep_low = !nan_low && low == low;
        keep_high = !nan_high && high == high;
    }
    const double lt = b->lo_term[s], ht = b->hi_term[s];
    keep_low = keep_low && !(lt < low);
    keep_high = keep_high && !(ht > high);
    *q_low = keep_low ? low : lt;
    *q_high = keep_high ? high : ht;
    if (track) {
        *at_low = keep_low ? first_low : -1;
        *at_high = keep_high ? first_high : -1;
    }
}

/* The cells' loop of sweep(), its outputs chosen by constant flags (each call below is
 * compiled for its own combination); with lows (highs) 0 the low (high) table is neither
 * computed nor written. */
ALWAYS_INLINE void sweep_cells(
        int64_t n_cells, int64_t n_in, const void *indptr, int64_t wide, const backup_t *b,
        const double *q_low, const double *q_high, double *out, double *out_low,
        double *out_high, double *best_low, double *best_high, double *value_low,
        int32_t *next_low, double *value_high, int32_t *next_high, const int tables,
        const int change, const int values, const int greedy, const int nans, const int lows,
        const int highs) {
    double m_low = 0.0, m_high = 0.0, moved_low = 0.0, moved_high = 0.0;
    int64_t lo = row(indptr, wide, 0);
    for (int64_t s = 0; s < n_cells; s++) {
        double top_low = 0.0, top_high = 0.0;
        int64_t arg_low = 0, arg_high = 0, at_low = -1, at_high = -1;
        for (int64_t p = s * n_in, a = 0; a < n_in; p++, a++) {
            const int64_t hi = row(indptr, wide, p + 1);
            double low, high;
            int64_t e_low = -1, e_high = -1;
            backup_pair(b, p, s, lo, hi, &low, &high, &e_low, &e_high, greedy, nans, 2);
            lo = hi;
            if (tables && lows) out_low[p] = low;
            if (tables && highs) out_high[p] = high;
            if (change && lows) fold_change(low, q_low[p], &m_low);
            if (change && highs) fold_change(high, q_high[p], &m_high);
            /* the first input of greatest value, without a branch to mispredict */
            const int new_low = (a == 0) | (low > top_low);
            const int new_high = (a == 0) | (high > top_high);
            top_low = new_low ? low : top_low;
            top_high = new_high ? high : top_high;
            if (greedy) {
                arg_low = new_low ? p : arg_low;
                at_low = new_low ? e_low : at_low;
                arg_high = new_high ? p : arg_high;
                at_high = new_high ? e_high : at_high;
            }
        }
        if (values && lows) {
            best_low[s] = top_low;
            fold_change(top_low, b->v_low[2 * s], &moved_low);
        }
        if (values && highs) {
            best_high[s] = top_high;
            fold_change(top_high, b->v_high[2 * s], &moved_high);
        }
        if (greedy && lows) {
            value_low[s] = at_low < 0 ? top_low : b->g_low[arg_low];
            next_low[s] = at_low < 0 ? -1 : b->indices[at_low];
        }
        if (greedy && highs) {
            value_high[s] = at_high < 0 ? top_high : b->g_high[arg_high];
            next_high[s] = at_high < 0 ? -1 : b->indices[at_high];
        }
    }
    if (change) {
        out[0] = up(m_low);
        out[1] = up(m_high);
    }
    if (values) {
        out[2] = up(moved_low);
        out[3] = up(moved_high);
    }
}

/* One Bellman sweep of every pair, both tables (Backup.step), and what its callers read of it,
 * each output skipped where its pointer is NULL:
 *   out_low, out_high (n_cells * n_in): the backed-up tables (Backup.sweep);
 *   q_low, q_high given: out[0], out[1] = max |T q - q| of each table rounded up
 *     (Backup.residuals, bellman.max_change);
 *   best_low, best_high (n_cells): max over inputs of the backed-up tables (Backup.values),
 *     and out[2], out[3] = max |best - v| over the cells of each table rounded up;
 *   the greedy strategies (all four or none; bellman._greedy): per cell, the first input of
 *     greatest backed-up value and, for that pair, value_* = its g and next_* = the first
 *     successor that attains the extreme, or value_* = the table's entry and next_* = -1 where
 *     the terminal value is the entry.
 * sides 1 computes the low table only, 2 the high table only (the other's outputs are left as
 * they are, its changes 0), 3 both.
 * v_low and v_high have n_values entries (n_cells + 2, or more where the successor ids reach
 * beyond the rows: a Dask block's halo); scratch holds 2 n_values doubles, the values
 * interleaved. */
void sweep(int64_t n_cells, int64_t n_in, const void *indptr, int64_t wide,
           const int32_t *indices, const double *v_low, const double *v_high,
           const double *g_low, const double *g_high, const double *lo_term,
           const double *hi_term, double gamma, const double *q_low, const double *q_high,
           double *out, double *out_low, double *out_high, double *best_low,
           double *best_high, double *value_low, int32_t *next_low, double *value_high,
           int32_t *next_high, int64_t sides, int64_t n_values, double *scratch) {
    /* the two tables' values side by side: one cache line per successor */
    const int nans = interleave(n_values, v_low, v_high, scratch);
    const backup_t b = {indices, scratch, scratch + 1, g_low, g_high, lo_term, hi_term, gamma};
    const int t = out_low != 0, c = q_low != 0, v = best_low != 0, g = next_low != 0;
    const int l = (sides & 1) != 0, h = (sides & 2) != 0;
#define SWEEP(T, C, V, G, N, L, H) \
    sweep_cells(n_cells, n_in, indptr, wide, &b, q_low, q_high, out, out_low, out_high, \
                best_low, best_high, value_low, next_low, value_high, next_high, T, C, V, G, N, \
                L, H)
    switch (nans ? -1 : (t | c << 1 | v << 2 | g << 3) + 16 * (int)sides) {
        case 1 + 48: SWEEP(1, 0, 0, 0, 0, 1, 1); break;   /* Backup.sweep */
        case 2 + 48: SWEEP(0, 1, 0, 0, 0, 1, 1); break;   /* Backup.residuals */
        case 7 + 48: SWEEP(1, 1, 1, 0, 0, 1, 1); break;   /* a sweep of value iteration */
        /* sweeps of strategy iteration, of both tables or of the one still moving */
        case 4 + 48: SWEEP(0, 0, 1, 0, 0, 1, 1); break;
        case 4 + 16: SWEEP(0, 0, 1, 0, 0, 1, 0); break;
        case 4 + 32: SWEEP(0, 0, 1, 0, 0, 0, 1); break;
        case 12 + 48: SWEEP(0, 0, 1, 1, 0, 1, 1); break;  /* the same, with the strategies */
        case 12 + 16: SWEEP(0, 0, 1, 1, 0, 1, 0); break;
        case 12 + 32: SWEEP(0, 0, 1, 1, 0, 0, 1); break;
        default: SWEEP(t, c, v, g, nans, l, h);          /* NaN values (a NaN entry of q), ... */
    }
#undef SWEEP
}

/* Backup.targets: the backups of n listed pairs (flat ids), both tables. */
void targets(int64_t n, const int64_t *pairs, int64_t n_in, const void *indptr, int64_t wide,
             const int32_t *indices, const double *v_low, const double *v_high,
             const double *g_low, const double *g_high, const double *lo_term,
             const double *hi_term, double gamma, double *out_low, double *out_high) {
    const backup_t b = {indices, v_low, v_high, g_low, g_high, lo_term, hi_term, gamma};
    for (int64_t i = 0; i < n; i++) {
        const int64_t p = pairs[i];
        backup_pair(&b, p, p / n_in, row(indptr, wide, p), row(indptr, wide, p + 1),
                    out_low + i, out_high + i, 0, 0, 0, 1, 1);
    }
}

/* A node of a strategy: its value so far and the node whose worth it still adds (or -1). */
typedef struct {
    double value;
    int64_t next;
} node_t;

/* The value of a fixed strategy by pointer doubling (certq/solvers/strategy.py, evaluate):
 * node i is worth value[i] + gamma * (the worth of next[i]), or value[i] where next[i] < 0.
 * Round r adds mu = gamma^(2^r) times the value of the node 2^r steps ahead and jumps there, for
 * every node at once (from the previous round's nodes, as the numpy twin does), until mu
 * < 2^-64 or no node has a node ahead; a node still on a cycle then holds its worth but for mu
 * times a worth, less than 2^-64 of the largest. value and next (n) are updated in place; the
 * rounds read and write two copies of the nodes (a and b, n each: value and next side by side,
 * one cache line per node read), and live (n) lists the nodes with a node ahead. Returns the
 * number of rounds. */
int64_t evaluate(int64_t n, double gamma, double *value, int32_t *next, node_t *a, node_t *b,
                 int64_t *live) {
    int64_t n_live = 0, rounds = 0;
    for (int64_t i = 0; i < n; i++) {
        a[i].value = b[i].value = value[i];
        a[i].next = b[i].next = next[i];
        if (next[i] >= 0) live[n_live++] = i;
    }
    node_t *now = a, *then = b;
    for (double mu = gamma; mu >= 0x1p-64 && n_live > 0; mu *= mu, rounds++) {
        for (int64_t k = 0; k < n_live; k++) {
            const int64_t i = live[k], j = now[i].next;
            then[i].value = now[i].value + mu * now[j].value;
            then[i].next = now[j].next;
        }
        int64_t kept = 0;
        for (int64_t k = 0; k < n_live; k++) {
            const int64_t i = live[k];
            if (then[i].next >= 0) live[kept++] = i;
            else now[i] = then[i];  /* done: final in both copies */
        }
        n_live = kept;
        node_t *swap = now;
        now = then;
        then = swap;
    }
    for (int64_t i = 0; i < n; i++) {
        value[i] = now[i].value;
        next[i] = (int32_t)now[i].next;
    }
    return rounds;
}
