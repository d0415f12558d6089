/* One ulp of outward rounding, shared by every compiled kernel: certq.native puts this
 * before each source it compiles.
 *
 * up(x) and down(x) are nextafter(x, +inf) and nextafter(x, -inf) as one step of the bit
 * pattern, without the library call (as integers, the patterns of the positive floats increase
 * with them and those of the negative ones decrease): zero goes to the least subnormal,
 * infinities towards the finite side, NaN stays, as numpy's nextafter does.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

static inline double up(double x) {
    if (!(x < INFINITY)) return x; /* NaN and +inf */
    if (x == 0) return 0x1p-1074;
    int64_t i;
    memcpy(&i, &x, 8);
    i += (i >= 0) ? 1 : -1;
    memcpy(&x, &i, 8);
    return x;
}

static inline double down(double x) { return -up(-x); }
