/* Successor ids of a slab of pairs, written into the CSR indices
 * (certq/abstraction/successors.py), and the cells their boxes meet along an axis.
 *
 * Pair p's successors are the cells of the box first[k][p] .. first[k][p] + span[k][p] - 1
 * (k over the state dimensions, dim <= 16) in C order when count[p] > 0, then OUTSIDE
 * (n_cells) if out[p], then GOAL (n_cells + 1) if goal[p], written from indices[start[p]]: the
 * same entries, in the same order, as the numpy expansion.
 */
#include <stdint.h>

void expand(int64_t n_pairs, int64_t dim, const int64_t *shape, const int64_t *first,
            const int64_t *span, const int64_t *count, const uint8_t *out, const uint8_t *goal,
            const int64_t *start, int32_t *indices, int64_t n_cells) {
    int64_t stride[16], idx[16];
    stride[dim - 1] = 1;
    for (int64_t k = dim - 2; k >= 0; k--) stride[k] = stride[k + 1] * shape[k + 1];
    for (int64_t p = 0; p < n_pairs; p++) {
        int32_t *w = indices + start[p];
        if (count[p] > 0) {
            int64_t base = 0;
            for (int64_t k = 0; k < dim; k++) { base += first[k * n_pairs + p] * stride[k]; idx[k] = 0; }
            int64_t last = dim - 1, inner = span[last * n_pairs + p];
            for (;;) {
                int64_t b = base;
                for (int64_t k = 0; k < last; k++) b += idx[k] * stride[k];
                for (int64_t i = 0; i < inner; i++) *w++ = (int32_t)(b + i);
                int64_t k = last - 1;
                while (k >= 0 && ++idx[k] == span[k * n_pairs + p]) idx[k--] = 0;
                if (k < 0) break;
            }
        }
        if (out[p]) *w++ = (int32_t)n_cells;
        if (goal[p]) *w++ = (int32_t)(n_cells + 1);
    }
}

/* Grid.index_range's cell of each key along one axis: the number of edges <= key, less one,
 * clipped to [0, n_edges - 2], as numpy's searchsorted(edges, key, side="right") - 1 and
 * np.clip give it (NaN sorts after every edge). The count starts from the guess of uniform
 * edges and is then walked to the exact one, which for a uniform grid is a step or two: no
 * binary search, whose branches the keys would mispredict. Exact for any sorted edges. */
void locate(int64_t n, const double *edges, int64_t n_edges, const double *keys,
            int64_t *cell) {
    const int64_t top = n_edges - 2;
    const double width = edges[n_edges - 1] - edges[0];
    const double scale = width > 0 ? (double)(n_edges - 1) / width : 0.0;
    for (int64_t i = 0; i < n; i++) {
        const double x = keys[i], t = (x - edges[0]) * scale;
        int64_t below;
        if (x != x) {
            below = n_edges;
        } else {
            below = !(t > 0) ? 0 : t >= (double)n_edges ? n_edges : (int64_t)t;
            while (below > 0 && edges[below - 1] > x) below--;
            while (below < n_edges && edges[below] <= x) below++;
        }
        const int64_t c = below - 1;
        cell[i] = c < 0 ? 0 : c > top ? top : c;
    }
}
