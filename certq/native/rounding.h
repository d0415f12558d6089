/* What every compiled kernel shares: one ulp of outward rounding, and the minimum and maximum
 * that propagate NaN. certq.native puts this before each source it compiles.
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

/* Minimum and maximum that propagate NaN as numpy's minimum and maximum do (C's fmin and fmax
 * drop it): a NaN operand is the result, a if both are (nan_or). Two equal numbers differ only
 * as -0.0 and +0.0, so which one returns is part of the name:
 *   nmin, nmax give b on ties (as numpy's x86 loops do), for the rules of interval.c;
 *   nmin_first, nmax_first give a, for learn_kernel.c (whose values only feed gamma * v, and
 *   up and down round either zero alike).
 * The comparison compiles to minsd / maxsd, without a branch to mispredict; the NaN tests are
 * branches that never fire in practice. */
static inline double nan_or(double a, double b, double m) {
    return isnan(a) ? a : isnan(b) ? b : m;
}
static inline double nmin(double a, double b) { return nan_or(a, b, a < b ? a : b); }
static inline double nmax(double a, double b) { return nan_or(a, b, a > b ? a : b); }
static inline double nmin_first(double a, double b) { return nan_or(a, b, b < a ? b : a); }
static inline double nmax_first(double a, double b) { return nan_or(a, b, b > a ? b : a); }
