/* The successor search of a slab of pairs (certq/abstraction/successors.py, whose numpy code
 * is the twin): the cells each successor box meets along every axis (ranges), then their ids
 * written into the CSR indices (expand).
 */

#include <stdint.h>

/* The cell of key x along an axis: the number of edges <= x, less one, clipped to
 * [0, n_edges - 2], as numpy's searchsorted(edges, x, side="right") - 1 and np.clip give it in
 * Grid.index_range (NaN sorts after every edge). The count starts from the guess of uniform
 * edges (scale: cells per unit) and is walked to the exact one, a step or two on a uniform
 * grid: no binary search, whose branches the keys would mispredict. Exact for sorted edges. */
static int64_t cell_of(double x, const double *edges, int64_t n_edges, double scale) {
    const int64_t top = n_edges - 2;
    const double t = (x - edges[0]) * scale;
    int64_t below;
    if (x != x) {
        below = n_edges;
    } else {
        below = !(t > 0) ? 0 : t >= (double)n_edges ? n_edges : (int64_t)t;
        while (below > 0 && edges[below - 1] > x) below--;
        while (below < n_edges && edges[below] <= x) below++;
    }
    const int64_t c = below - 1;
    return c < 0 ? 0 : c > top ? top : c;
}

/* Whether the part of box p beyond the state box on one side of axis k lies inside the goal
 * (into[0]) and meets it where the goal reaches past the face (into[1]). */
static void beyond(int64_t dim, int64_t p, int64_t k, int side, const double *const *lo,
                   const double *const *hi, const double *s_lo, const double *s_hi,
                   const double *g_lo, const double *g_hi, int *into) {
    const double a = lo[k][p], b = hi[k][p];
    const double k_lo = side == 0 ? a : (a > s_hi[k] ? a : s_hi[k]);
    const double k_hi = side == 0 ? (b < s_lo[k] ? b : s_lo[k]) : b;
    int inside = k_lo >= g_lo[k] && k_hi <= g_hi[k];
    int meets = k_lo <= g_hi[k] && k_hi >= g_lo[k] &&
                (side == 0 ? g_lo[k] < s_lo[k] : g_hi[k] > s_hi[k]);
    for (int64_t i = 0; i < dim; i++) {
        if (i == k) continue;
        const double c = lo[i][p], d = hi[i][p];
        inside = inside && c >= g_lo[i] && d <= g_hi[i];
        meets = meets && c <= g_hi[i] && d >= g_lo[i];
    }
    into[0] = inside;
    into[1] = meets;
}

/* The index ranges of a slab's successor boxes in one pass (index_ranges). Per pair p, the
 * box lo[k][p], hi[k][p] (k over dim <= 16 state dimensions; no NaN: the enclosures map it to
 * -inf and +inf) is clipped to the state box [s_lo, s_hi]; first[k * m + p] and
 * span[k * m + p] are the cells it meets along axis k (cell_of on the axis's edges, which
 * edges holds one axis after another, n_edges[k] each), n_in[p] their number (0 for an empty
 * clip or a pair not live); out[p] says the box leaves the state box outside the goal (or
 * undefined[p]), goal[p] that its part beyond the box meets the goal (has_goal: g_lo, g_hi),
 * both only if live. The goal's tests are those of successors.overflow, in its order. */
void ranges(int64_t m, int64_t dim, const double *const *lo, const double *const *hi,
            const uint8_t *undefined, const uint8_t *live, const double *s_lo,
            const double *s_hi, int64_t has_goal, const double *g_lo, const double *g_hi,
            const double *edges, const int64_t *n_edges, int64_t *first, int64_t *span,
            int64_t *n_in, uint8_t *out, uint8_t *goal) {
    int64_t offset[16];
    double scale[16];  /* cell_of's guess of a uniform axis: cells per unit */
    for (int64_t k = 0, o = 0; k < dim; k++) {
        const double *e = edges + o, width = e[n_edges[k] - 1] - e[0];
        scale[k] = width > 0 ? (double)(n_edges[k] - 1) / width : 0.0;
        offset[k] = o;
        o += n_edges[k];
    }
    for (int64_t p = 0; p < m; p++) {
        int leaves = undefined[p] != 0, reaches = 0, empty = 0;
        int64_t count = 1;
        for (int64_t k = 0; k < dim; k++) {
            const double a = lo[k][p], b = hi[k][p];
            for (int side = 0; side < 2; side++) {
                if (!(side == 0 ? a < s_lo[k] : b > s_hi[k])) continue;
                if (!has_goal) { leaves = 1; continue; }
                int into[2];
                beyond(dim, p, k, side, lo, hi, s_lo, s_hi, g_lo, g_hi, into);
                leaves |= !into[0];
                reaches |= into[1];
            }
            const double c_lo = a > s_lo[k] ? a : s_lo[k], c_hi = b < s_hi[k] ? b : s_hi[k];
            empty |= c_lo > c_hi;
            const int64_t f = cell_of(c_lo, edges + offset[k], n_edges[k], scale[k]);
            const int64_t s = cell_of(c_hi, edges + offset[k], n_edges[k], scale[k]) - f + 1;
            first[k * m + p] = f;
            span[k * m + p] = s;
            count *= s;
        }
        n_in[p] = (empty || !live[p]) ? 0 : count;
        out[p] = leaves && live[p];
        goal[p] = reaches && live[p];
    }
}

/* The successor ids of a slab. Pair p's successors are the cells of the box
 * first[k][p] .. first[k][p] + span[k][p] - 1 (k over the state dimensions, dim <= 16) in C
 * order when count[p] > 0, then OUTSIDE (n_cells) if out[p], then GOAL (n_cells + 1) if
 * goal[p], written from indices[start[p]]: the same entries, in the same order, as the numpy
 * expansion.
 */
void expand(int64_t n_pairs, int64_t dim, const int64_t *shape, const int64_t *first,
            const int64_t *span, const int64_t *count, const uint8_t *out, const uint8_t *goal,
            const int64_t *start, int32_t *indices, int64_t n_cells) {
    int64_t stride[16], idx[16], sp[16];
    stride[dim - 1] = 1;
    for (int64_t k = dim - 2; k >= 0; k--) stride[k] = stride[k + 1] * shape[k + 1];
    const int64_t last = dim - 1;
    for (int64_t p = 0; p < n_pairs; p++) {
        int32_t *w = indices + start[p];
        if (count[p] > 0) {
            /* b: the id of the first cell of the current run along the last axis; an odometer
             * over the other axes moves it by their strides */
            int64_t b = 0;
            for (int64_t k = 0; k < dim; k++) {
                b += first[k * n_pairs + p] * stride[k];
                sp[k] = span[k * n_pairs + p];
                idx[k] = 0;
            }
            const int32_t inner = (int32_t)sp[last];
            for (;;) {
                const int32_t id = (int32_t)b;
                for (int32_t i = 0; i < inner; i++) w[i] = id + i;
                w += inner;
                int64_t k = last - 1;
                for (; k >= 0; k--) {
                    b += stride[k];
                    if (++idx[k] < sp[k]) break;
                    b -= sp[k] * stride[k];
                    idx[k] = 0;
                }
                if (k < 0) break;
            }
        }
        if (out[p]) *w++ = (int32_t)n_cells;
        if (goal[p]) *w++ = (int32_t)(n_cells + 1);
    }
}

