/* The leaves of a Partition that hold a point of each box (certq/abstraction/partition.py,
 * whose numpy code is the twin): per box, the base cells of its index ranges, and in each the
 * tree of splits walked down to the leaves the box reaches, comparing with the edges the
 * partition computed (Partition.middle).
 */

#include <stdint.h>
#include <stdlib.h>

#define MAX_DIM 16
#define MAX_DEPTH (40 * MAX_DIM)

/* The leaves under root that box (lo, hi) reaches, written from out (NULL: only counted);
 * returns their number. Node i is split along axis[i] at middle[i] into child[i] (below) and
 * child[i] + 1, or is the leaf leaf_id[i] where axis[i] < 0. */
static int64_t descend(int64_t root, const double *lo, const double *hi, const int8_t *axis,
                       const double *middle, const int64_t *child, const int64_t *leaf_id,
                       int64_t *out) {
    int64_t stack[2 * MAX_DEPTH + 2], top = 0, n = 0;
    stack[top++] = root;
    while (top > 0) {
        const int64_t node = stack[--top], k = axis[node];
        if (k < 0) {
            if (out) out[n] = leaf_id[node];
            n++;
            continue;
        }
        if (hi[k] >= middle[node]) stack[top++] = child[node] + 1;
        if (lo[k] < middle[node]) stack[top++] = child[node];
    }
    return n;
}

/* The n ids in increasing order: insertion sort for the few of most boxes, qsort above. */
static int by_value(const void *a, const void *b) {
    const int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

static void sort(int64_t *ids, int64_t n) {
    if (n > 32) {
        qsort(ids, (size_t)n, sizeof *ids, by_value);
        return;
    }
    for (int64_t i = 1; i < n; i++) {
        const int64_t v = ids[i];
        int64_t j = i;
        for (; j > 0 && ids[j - 1] > v; j--) ids[j] = ids[j - 1];
        ids[j] = v;
    }
}

/* For each of the m boxes (blo, bhi: m x dim, row-major) whose base index ranges along every
 * axis are first .. first + span - 1 (m x dim; span 0 for a box that misses the state box), the
 * leaves it reaches: counted into count[j] when ids is NULL, else written from ids[start[j]]
 * in increasing order. Base cells are numbered in C order (strides, per axis). */
void meeting(int64_t m, int64_t dim, const double *blo, const double *bhi, const int64_t *first,
             const int64_t *span, const int64_t *strides, const int8_t *axis,
             const double *middle, const int64_t *child, const int64_t *leaf_id, int64_t *count,
             const int64_t *start, int64_t *ids) {
    for (int64_t j = 0; j < m; j++) {
        const double *l = blo + j * dim, *h = bhi + j * dim;
        const int64_t *f = first + j * dim, *s = span + j * dim;
        int64_t empty = 0, idx[MAX_DIM], n = 0;
        for (int64_t k = 0; k < dim; k++) {
            empty |= s[k] <= 0;
            idx[k] = 0;
        }
        int64_t *out = ids ? ids + start[j] : 0;
        while (!empty) {
            int64_t root = 0;
            for (int64_t k = 0; k < dim; k++) root += (f[k] + idx[k]) * strides[k];
            n += descend(root, l, h, axis, middle, child, leaf_id, out ? out + n : 0);
            int64_t k = dim - 1;
            for (; k >= 0; k--) {
                if (++idx[k] < s[k]) break;
                idx[k] = 0;
            }
            if (k < 0) break;
        }
        if (out) sort(out, n);
        else count[j] = n;
    }
}
