/* What every kernel reading the relation shares (certq/native prepends it, after rounding.h):
 * the row pointers of the CSR relation, stored int32 or int64. */

#include <stdint.h>

/* Entry indptr[p] of the relation's row pointers, int64 if wide, else int32 (as stored). */
static inline int64_t row(const void *indptr, int64_t wide, int64_t p) {
    return wide ? ((const int64_t *)indptr)[p] : ((const int32_t *)indptr)[p];
}
