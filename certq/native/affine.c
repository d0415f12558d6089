/* The successor boxes of an affine map over a slab of pairs (certq/abstraction/affine.py).
 *
 * The slab is the product of n state axes (axis j: size[j] cells) and k inputs, pair
 * (c_0, ..., c_{n-1}, a) in C order. Box i of a pair is base (k, n) plus the share of each
 * axis j in turn, terms (k, n, sum_j size[j]) at offset sum_{l<j} size[l] + c_j, each sum
 * rounded outward (down for lo, up for hi): the numpy loop's operations in its order, so the
 * same bits. The sum over axes 0 .. n - 2 is shared by the cells of a row along the last
 * axis and is made once per row. Written to lo and hi as (n, pairs). n <= 16.
 */
#include <stdint.h>

void affine_boxes(int64_t n, int64_t k, const int64_t *size, const double *base_lo,
                  const double *base_hi, const double *lo_terms, const double *hi_terms,
                  double *lo, double *hi) {
    int64_t offset[16], idx[16], total = 0, rows = 1, pairs = k;
    for (int64_t j = 0; j < n; j++) {
        offset[j] = total;
        total += size[j];
        pairs *= size[j];
        if (j < n - 1) rows *= size[j];
        idx[j] = 0;
    }
    const int64_t last = n - 1, inner = size[last];
    double part_lo[16 * 64], part_hi[16 * 64];
    for (int64_t a0 = 0; a0 < k; a0 += 64) {  /* inputs in blocks of 64: the row's partials */
        const int64_t a1 = a0 + 64 < k ? a0 + 64 : k;
        for (int64_t j = 0; j < n; j++) idx[j] = 0;
        for (int64_t row = 0; row < rows; row++) {
            for (int64_t a = a0; a < a1; a++)
                for (int64_t i = 0; i < n; i++) {
                    const int64_t t = (a * n + i) * total;
                    double s = base_lo[a * n + i], u = base_hi[a * n + i];
                    for (int64_t j = 0; j < last; j++) {
                        s = down(s + lo_terms[t + offset[j] + idx[j]]);
                        u = up(u + hi_terms[t + offset[j] + idx[j]]);
                    }
                    part_lo[(a - a0) * n + i] = s;
                    part_hi[(a - a0) * n + i] = u;
                }
            const int64_t first = row * inner * k;
            for (int64_t c = 0; c < inner; c++)
                for (int64_t a = a0; a < a1; a++)
                    for (int64_t i = 0; i < n; i++) {
                        const int64_t t = (a * n + i) * total + offset[last] + c;
                        const int64_t p = first + c * k + a;
                        lo[i * pairs + p] = down(part_lo[(a - a0) * n + i] + lo_terms[t]);
                        hi[i * pairs + p] = up(part_hi[(a - a0) * n + i] + hi_terms[t]);
                    }
            for (int64_t j = last - 1; j >= 0 && ++idx[j] == size[j]; j--) idx[j] = 0;
        }
    }
}
