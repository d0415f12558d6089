/* One step of certq.learn's batch of episodes (Algorithm 3, corrected), in C.
 *
 * The same operations, in the same order and with the same rounding, as the numpy step of
 * certq/solvers/learning_steps.py (NumpyStep), so that both give bit-identical tables for the
 * same draws: the uniform draws come from numpy's Generator, this code only consumes them.
 * Every operation of a target and of an update is rounded outward by one ulp (nextafter), down
 * for q_low and up for q_high; certq.native compiles it without fast-math or fused
 * multiply-adds.
 *
 * A step: choose the input of every episode (epsilon-greedy on the behaviour table), keep the
 * last occurrence of each pair, back up every such pair from the tables as they were before
 * the step (a Jacobi step), write the new entries, refresh max_a q(s, a) and the greedy input
 * of the touched cells, and move each episode to its next cell, packing the episodes still
 * running to the front of the slots.
 *
 * Episodes sit in random cells of tables larger than the cache, and a target is a chain of
 * dependent loads (pair -> its row of successors -> their values), so the step waits on memory,
 * not on arithmetic. Hence the layout: what a pair needs in 32 bytes (pair_t); the rows of both
 * tables of a cell and its terminal values in one cache line (q); both values of a cell side by
 * side (value_t). And each loop prefetches AHEAD iterations early, one link of the chain per
 * distance. nextafter is one step of the bit pattern (certq/native/rounding.h): libm's costs a
 * quarter of the step.
 */

#include <math.h>
#include <stdint.h>

typedef struct {
    int32_t lo, count;         /* its successors are indices[lo, lo + count) */
    int32_t n_real;            /* the first n_real of them are cells, then OUTSIDE or GOAL */
    int32_t mark;              /* scratch: the last slot that took the pair in this step */
    double g_low, g_high;      /* reward bounds */
} pair_t;

typedef struct {
    double low, high;          /* max_a q_low(s, a), max_a q_high(s, a) */
} value_t;

typedef struct {
    int64_t n_in;              /* inputs per cell: pair p = cell * n_in + input */
    int64_t width;             /* doubles per row of q, at least 2 n_in + 2 */
    int64_t max_steps;
    int64_t two;               /* update q_high too (0: Algorithm 2's single table) */
    int64_t by_high;           /* the greedy input comes from q_high, not q_low */
    double exploration, alpha, gamma;
    pair_t *pair;              /* (n_pairs,) */
    const int32_t *indices;    /* successor ids; OUTSIDE = n_cells, GOAL = n_cells + 1 */
    const uint8_t *terminal;   /* (n_cells,) */
    double *q;                 /* (n_cells, width): q_low(s, .), q_high(s, .), then the
                                  terminal values of s, +inf and -inf if none */
    value_t *value;            /* (n_cells + 2,): the cells, then OUTSIDE and GOAL */
    int32_t *greedy;           /* (n_cells,) argmax of the behaviour table */
    int64_t *cells, *steps;    /* (batch,) running episodes: cell and steps taken */
    const double *draw;        /* (3, n) this step's uniform draws */
    int64_t *pairs, *unique;   /* scratch (batch,) */
    double *new_low, *new_high;  /* scratch (batch,) */
    int64_t updates;           /* out: pairs updated by the last step */
} learn_ctx;

#define AHEAD 16
#define FETCH(ptr) __builtin_prefetch(ptr)

/* numpy's fmin and fmax (NaN is ignored): a on ties. numpy's minimum and maximum (NaN
 * propagates) are nmin_first and nmax_first, a on ties too (numpy may order two zeros either
 * way), and up(x), down(x) the one ulp of outward rounding: both from certq/native/rounding.h. */
static inline double np_fmin(double a, double b) { return isnan(a) ? b : b < a ? b : a; }
static inline double np_fmax(double a, double b) { return isnan(a) ? b : b > a ? b : a; }

/* max_a q(s, a) of one row into *v and, if arg, its first argmax into *arg (as _best). */
static inline void refresh(const double *row, int64_t n_in, double *v, int32_t *arg) {
    double best = row[0];
    int32_t where = 0;
    for (int64_t j = 1; j < n_in; j++) {
        if (row[j] > best) where = (int32_t)j;
        best = nmax_first(best, row[j]);
    }
    *v = best;
    if (arg) *arg = where;
}

/* Advance the first n episodes by one step; returns how many are still running. */
int64_t learn_step(learn_ctx *c, int64_t n) {
    /* Locals, so that stores to the tables need not reload them; the arrays never overlap. */
    const int64_t n_in = c->n_in, width = c->width, max_steps = c->max_steps, two = c->two;
    const double exploration = c->exploration, alpha = c->alpha, gamma = c->gamma;
    const double *restrict explore = c->draw, *restrict pick_input = c->draw + n,
                 *restrict pick_next = c->draw + 2 * n;
    pair_t *restrict const pair = c->pair;
    const int32_t *restrict const indices = c->indices;
    const uint8_t *restrict const terminal = c->terminal;
    value_t *restrict const value = c->value;
    double *restrict const q = c->q;
    int32_t *restrict const greedy = c->greedy;
    int32_t *const greedy_low = c->by_high ? 0 : greedy;
    int32_t *const greedy_high = c->by_high ? greedy : 0;
    int64_t *restrict const cells = c->cells, *restrict const steps = c->steps;
    int64_t *restrict const pairs = c->pairs, *restrict const unique = c->unique;
    double *restrict const new_low = c->new_low, *restrict const new_high = c->new_high;

    /* The pairs taken, and the last slot that took each. */
    for (int64_t i = 0; i < n; i++) {
        if (i + AHEAD < n) FETCH(greedy + cells[i + AHEAD]);
        int64_t random = (int64_t)(pick_input[i] * (double)n_in);
        random = random < n_in - 1 ? random : n_in - 1;
        const int64_t a = explore[i] < exploration ? random : greedy[cells[i]];
        pairs[i] = cells[i] * n_in + a;
        pair[pairs[i]].mark = i;
    }

    /* The new entries of those pairs, from the tables before the step; the next cells. */
    int64_t u = 0, alive = 0;
    for (int64_t i = 0; i < n; i++) {
        if (i + 3 * AHEAD < n) {
            const int64_t ahead = pairs[i + 3 * AHEAD];
            FETCH(pair + ahead);
            FETCH(q + ahead / n_in * width);
        }
        if (i + 2 * AHEAD < n) FETCH(indices + pair[pairs[i + 2 * AHEAD]].lo);
        if (i + AHEAD < n && pair[pairs[i + AHEAD]].count > 0) {
            const pair_t *r = pair + pairs[i + AHEAD];
            FETCH(value + indices[r->lo]);
            FETCH(value + indices[r->lo + (r->n_real > 0 ? r->n_real - 1 : 0)]);
        }
        const int64_t p = pairs[i];
        const pair_t *r = pair + p;
        const int32_t *succ = indices + r->lo;
        if (r->mark == i) {
            const int64_t s = p / n_in;
            const double *row = q + s * width, *entry = row + (p - s * n_in);
            double t_low = NAN, t_high = NAN;
            if (r->count > 0) {
                double worst = value[succ[0]].low, best = value[succ[0]].high;
                for (int32_t k = 1; k < r->count; k++) {
                    worst = nmin_first(worst, value[succ[k]].low);
                    best = nmax_first(best, value[succ[k]].high);
                }
                t_low = down(r->g_low + down(gamma * worst));
                t_high = up(r->g_high + up(gamma * best));
            }
            t_low = np_fmin(row[2 * n_in], t_low);
            const double ql = entry[0];
            new_low[u] = t_low == ql ? ql : down(ql + down(alpha * down(t_low - ql)));
            if (two) {
                t_high = np_fmax(row[2 * n_in + 1], t_high);
                const double qh = entry[n_in];
                new_high[u] = t_high == qh ? qh : up(qh + up(alpha * up(t_high - qh)));
            }
            unique[u++] = p;
        }
        /* Slots are packed in place: slot alive <= i is free once slot i has been read. */
        const int64_t k = r->n_real, taken = steps[i] + 1;
        if (k <= 0 || taken >= max_steps) continue;
        int64_t pick = (int64_t)(pick_next[i] * (double)k);
        if (pick > k - 1) pick = k - 1;
        const int64_t next = succ[pick];
        if (terminal[next]) continue;
        cells[alive] = next;
        steps[alive] = taken;
        alive++;
    }

    /* Write them; the last refresh of a cell sees all its new entries. */
    for (int64_t j = 0; j < u; j++) {
        if (j + AHEAD < u) {
            const int64_t s = unique[j + AHEAD] / n_in;
            FETCH(q + s * width);
            FETCH(value + s);
            FETCH(greedy + s);
        }
        const int64_t p = unique[j], s = p / n_in;
        double *row = q + s * width;
        row[p - s * n_in] = new_low[j];
        refresh(row, n_in, &value[s].low, greedy_low ? greedy_low + s : 0);
        if (two) {
            row[n_in + p - s * n_in] = new_high[j];
            refresh(row + n_in, n_in, &value[s].high, greedy_high ? greedy_high + s : 0);
        }
    }
    c->updates = u;
    return alive;
}
