/* The outward-rounded interval rules of certq/inclusion (arithmetic.py, elementary.py,
 * steps.py), in C, for compiled tapes; certq/inclusion/ops.py pairs each operation's numpy
 * rule with its rule here.
 *
 * Each rule mirrors its numpy namesake operation for operation, so that both evaluators
 * agree bit for bit on IEEE operations (+ - * / sqrt and comparisons) and differ on library
 * functions only by the libm in use (both are widened by LIBM_ULPS ulps). Minima and maxima
 * propagate NaN as numpy's minimum and maximum do (C's fmin and fmax drop it). Every rule has
 * one shape: operands (al, ah) and (bl, bh), whether each may be NaN in floats (an, bn: its
 * undefined flag, interval.Flags.nan), result (*rl, *rh); it may set *j (the result may jump
 * on the box) and *u (the box leaves the operation's domain, or the float result may be NaN
 * though no operand is). The constants LIBM_ULPS, MAXF, PI_HI, HALF_PI_HI, BIG_ANGLE, PI,
 * HALF_PI, TWO_PI and SLACK are defined by certq/inclusion/codegen.py from the values of
 * certq/inclusion/interval.py, so that both evaluators use the same floats.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef unsigned char flag;
#define RULE static inline void
#define ARGS double al, double ah, double bl, double bh, flag an, flag bn, double *rl, \
    double *rh, flag *j, flag *u
#define UNUSED (void)bl; (void)bh; (void)an; (void)bn; (void)j; (void)u
#define UNARY (void)bl; (void)bh; (void)an; (void)bn

/* nmin(a, b), nmax(a, b): NaN-propagating, b on ties, from certq/native/rounding.h */
static inline double nclip(double x, double lo, double hi) { return nmin(nmax(x, lo), hi); }
static inline double nmin4(double a, double b, double c, double d) { return nmin(nmin(a, b), nmin(c, d)); }
static inline double nmax4(double a, double b, double c, double d) { return nmax(nmax(a, b), nmax(c, d)); }

/* up(x), down(x): one ulp of outward rounding, from certq/native/rounding.h */

static inline double spacing(double x) { return fabs(nextafter(x, copysign(INFINITY, x)) - x); }

/* x lowered by ulps ulps; an overflowed +inf becomes a finite bound (interval.widen_down) */
static inline double widen_down(double x, double ulps) {
    double r = x - ulps * spacing(x);
    if (!isfinite(r)) {
        double top = MAXF - ulps * (MAXF - nextafter(MAXF, 0.0));
        r = x >= MAXF ? top : (x != x ? x : -INFINITY);
    }
    return r;
}
static inline double widen_up(double x, double ulps) { return -widen_down(-x, ulps); }
static inline double down_libm(double x) { return widen_down(x, LIBM_ULPS); }
static inline double up_libm(double x) { return widen_up(x, LIBM_ULPS); }

static inline int nonzero(double lo, double hi) { return lo > 0 || hi < 0; }
static inline int zero(double lo, double hi) { return lo == 0 && hi == 0; }
/* interval.falsy, interval.infinite, interval.holds_zero */
static inline int falsy(double lo, double hi, flag nan) { return zero(lo, hi) && !nan; }
static inline int infinite(double lo, double hi) { return lo == -INFINITY || hi == INFINITY; }
static inline int holds_zero(double lo, double hi) { return lo <= 0 && hi >= 0; }

/* ------------------------------------------------------------------ arithmetic */
/* inf + -inf and inf - inf are NaN in floats */
RULE r_add(ARGS) {
    (void)an; (void)bn; (void)j;
    *u |= (ah == INFINITY && bl == -INFINITY) || (al == -INFINITY && bh == INFINITY);
    *rl = down(al + bl); *rh = up(ah + bh);
}
RULE r_sub(ARGS) {
    (void)an; (void)bn; (void)j;
    *u |= (ah == INFINITY && bh == INFINITY) || (al == -INFINITY && bl == -INFINITY);
    *rl = down(al - bh); *rh = up(ah - bl);
}
RULE r_neg(ARGS) { UNUSED; *rl = -ah; *rh = -al; }
RULE r_twice(ARGS) {
    UNUSED;
    double lo = 2.0 * al, hi = 2.0 * ah;
    *rl = isfinite(al) ? nclip(lo, -INFINITY, MAXF) : lo;
    *rh = isfinite(ah) ? nclip(hi, -MAXF, INFINITY) : hi;
}
static inline double times(double x, double y) { return (x == 0 || y == 0) ? 0.0 : x * y; }
RULE r_mul(ARGS) { /* 0 * inf is NaN in floats */
    (void)an; (void)bn; (void)j;
    *u |= (holds_zero(al, ah) && infinite(bl, bh)) || (holds_zero(bl, bh) && infinite(al, ah));
    double p0 = times(al, bl), p1 = times(al, bh), p2 = times(ah, bl), p3 = times(ah, bh);
    *rl = down(nmin4(p0, p1, p2, p3));
    *rh = up(nmax4(p0, p1, p2, p3));
}
RULE r_div(ARGS) { /* a NaN corner is inf / inf, NaN in floats */
    (void)an; (void)bn; (void)j;
    int has_zero = holds_zero(bl, bh);
    double q0 = al / bl, q1 = al / bh, q2 = ah / bl, q3 = ah / bh;
    double lo = nmin4(q0, q1, q2, q3), hi = nmax4(q0, q1, q2, q3);
    int bad = has_zero || lo != lo || hi != hi;
    *u |= bad;
    *rl = bad ? -INFINITY : down(lo);
    *rh = bad ? INFINITY : up(hi);
}
RULE r_inv(ARGS) { (void)bl; (void)bh; (void)bn; r_div(1.0, 1.0, al, ah, 0, an, rl, rh, j, u); }
RULE r_sq(ARGS) {
    UNUSED;
    double l2 = al * al, h2 = ah * ah;
    *rl = (al < 0 && ah > 0) ? 0.0 : nmax(down(nmin(l2, h2)), 0.0);
    *rh = up(nmax(l2, h2));
}

/* ------------------------------------------------------- monotone library functions */
/* clip an argument to [lo_lim, hi_lim] (open at lo_lim if asked), flagging what leaves it */
static inline void domain(double *lo, double *hi, double lo_lim, double hi_lim, int open_lo, flag *u) {
    int below = open_lo ? (*lo <= lo_lim) : (*lo < lo_lim);
    *u |= below || (*hi > hi_lim);
    *lo = nclip(*lo, lo_lim, hi_lim);
    *hi = nclip(*hi, lo_lim, hi_lim);
}
static inline void whole_if(int empty, double *rl, double *rh) {
    if (empty) { *rl = -INFINITY; *rh = INFINITY; }
}
RULE r_sqrt(ARGS) {
    UNARY; (void)j;
    int empty = ah < 0;
    domain(&al, &ah, 0.0, INFINITY, 0, u);
    *rl = nmax(down(sqrt(al)), 0.0);
    *rh = up(sqrt(ah));
    whole_if(empty, rl, rh);
}
#define INCREASING(name, fn, lo_lim, hi_lim) \
    RULE name(ARGS) { UNUSED; \
        *rl = nclip(down_libm(fn(al)), lo_lim, hi_lim); *rh = nclip(up_libm(fn(ah)), lo_lim, hi_lim); }
INCREASING(r_exp, exp, 0.0, INFINITY)
INCREASING(r_expm1, expm1, -1.0, INFINITY)
INCREASING(r_atan, atan, -HALF_PI_HI, HALF_PI_HI)
INCREASING(r_sinh, sinh, -INFINITY, INFINITY)
INCREASING(r_tanh, tanh, -1.0, 1.0)
INCREASING(r_asinh, asinh, -INFINITY, INFINITY)
INCREASING(r_erf, erf, -1.0, 1.0)
/* an increasing function defined on [lo_lim, hi_lim] (elementary._increasing_on) */
#define INCREASING_ON(name, fn, lo_lim, hi_lim, open_lo, range_lo, range_hi) \
    RULE name(ARGS) { UNARY; (void)j; \
        int empty = ((open_lo) ? (ah <= (lo_lim)) : (ah < (lo_lim))) || al > (hi_lim); \
        domain(&al, &ah, lo_lim, hi_lim, open_lo, u); \
        *rl = nclip(down_libm(fn(al)), range_lo, range_hi); \
        *rh = nclip(up_libm(fn(ah)), range_lo, range_hi); \
        whole_if(empty, rl, rh); }
INCREASING_ON(r_log, log, 0.0, INFINITY, 1, -INFINITY, INFINITY)
INCREASING_ON(r_log1p, log1p, -1.0, INFINITY, 1, -INFINITY, INFINITY)
INCREASING_ON(r_asin, asin, -1.0, 1.0, 0, -HALF_PI_HI, HALF_PI_HI)
INCREASING_ON(r_acosh, acosh, 1.0, INFINITY, 0, 0.0, INFINITY)
RULE r_acos(ARGS) {
    UNARY; (void)j;
    int empty = ah < -1.0 || al > 1.0;
    domain(&al, &ah, -1.0, 1.0, 0, u);
    *rl = nclip(down_libm(acos(ah)), 0.0, PI_HI);
    *rh = nclip(up_libm(acos(al)), 0.0, PI_HI);
    whole_if(empty, rl, rh);
}
RULE r_atanh(ARGS) {
    UNARY; (void)j;
    *u |= al <= -1.0 || ah >= 1.0;
    double lo = nmax(al, -1.0), hi = nmin(ah, 1.0);
    *rl = down_libm(atanh(lo));
    *rh = up_libm(atanh(hi));
    whole_if(ah <= -1.0 || al >= 1.0, rl, rh);
}
RULE r_cosh(ARGS) {
    UNUSED;
    double fl = cosh(al), fh = cosh(ah);
    *rl = (al <= 0 && ah >= 0) ? 1.0 : nmax(down_libm(nmin(fl, fh)), 1.0);
    *rh = up_libm(nmax(fl, fh));
}
RULE r_fabs(ARGS) {
    UNUSED;
    *rl = (al < 0 && ah > 0) ? 0.0 : nmin(fabs(al), fabs(ah));
    *rh = nmax(fabs(al), fabs(ah));
}
/* the upper end is inf wherever b may be, which holds hypot(NaN, inf) = inf */
RULE r_hypot(ARGS) {
    double xl, xh, yl, yh;
    *j |= an | bn;
    r_fabs(al, ah, 0, 0, 0, 0, &xl, &xh, j, u);
    r_fabs(bl, bh, 0, 0, 0, 0, &yl, &yh, j, u);
    *rl = nmax(down_libm(hypot(xl, yl)), 0.0);
    *rh = up_libm(hypot(xh, yh));
}
/* C's fmin and fmax drop a NaN operand: where one may be NaN, the other one bounds the result
 * too (arithmetic._dropped_nan) */
RULE r_fmin(ARGS) {
    (void)u;
    *j |= an | bn;
    double hi = nmin(ah, bh);
    if (an) hi = nmax(hi, bh);
    if (bn) hi = nmax(hi, ah);
    *rl = nmin(al, bl); *rh = hi;
}
RULE r_fmax(ARGS) {
    (void)u;
    *j |= an | bn;
    double lo = nmax(al, bl);
    if (an) lo = nmin(lo, bl);
    if (bn) lo = nmin(lo, al);
    *rl = lo; *rh = nmax(ah, bh);
}

/* -------------------------------------------------------------------------- powers */
/* numpy's power of an array by a scalar integer takes these shortcuts */
static inline double ipow(double x, int n) {
    if (n == 1) return x;
    if (n == 2) return x * x;
    if (n == -1) return 1.0 / x;
    return pow(x, (double)n);
}
/* x**n for an integer constant n (elementary._int_power); pow(NaN, 0) = 1 may drop a NaN */
static inline void r_powi(double al, double ah, int n, flag an, flag bn, double *rl, double *rh,
                          flag *j, flag *u) {
    *j |= an | bn;
    if (n == 0) { *rl = *rh = 1.0; return; }
    double pl = ipow(al, n), ph = ipow(ah, n);
    double k = (double)(2 * abs(n)) + LIBM_ULPS;
    double lo = widen_down(nmin(pl, ph), k), hi = widen_up(nmax(pl, ph), k);
    if (n % 2 == 0) lo = (al < 0 && ah > 0) ? 0.0 : nmax(lo, 0.0);
    *rl = lo; *rh = hi;
    if (n > 0) return;
    int has_zero = al <= 0 && ah >= 0;
    *u |= has_zero;
    whole_if(has_zero, rl, rh);
}
/* a**b otherwise: a > 0 (or a >= 0 with b > 0) by the four corners */
RULE r_pow(ARGS) {
    *j |= an | bn;
    int base_ok = al > 0 || (al >= 0 && bl > 0);
    *u |= !base_ok;
    double base_lo = nmax(al, 0.0);
    double c0 = pow(base_lo, bl), c1 = pow(base_lo, bh), c2 = pow(ah, bl), c3 = pow(ah, bh);
    double lo = nmin4(c0, c1, c2, c3), hi = nmax4(c0, c1, c2, c3);
    int bad = !base_ok || lo != lo || hi != hi;
    *rl = bad ? -INFINITY : nmax(down_libm(lo), 0.0);
    *rh = bad ? INFINITY : up_libm(hi);
}

/* -------------------------------------------------------------------- trigonometry */
/* whether [lo, hi] may hold phase + k * period (elementary._holds_point) */
static inline int holds_point(double lo, double hi, double phase, double period) {
    double t_lo = (lo - phase) / period, t_hi = (hi - phase) / period;
    return floor(t_hi + SLACK) >= ceil(t_lo - SLACK);
}
static inline int too_wide(double lo, double hi, double width) {
    return !isfinite(lo) || !isfinite(hi) || (hi - lo >= width) || fabs(lo) > BIG_ANGLE ||
        fabs(hi) > BIG_ANGLE;
}
#define PERIODIC(name, fn, max_phase, min_phase) \
    RULE name(ARGS) { UNARY; (void)j; \
        *u |= !isfinite(al) || !isfinite(ah); \
        int wide = too_wide(al, ah, TWO_PI); \
        double lo = wide ? 0.0 : al, hi = wide ? 0.0 : ah; \
        double fl = fn(lo), fh = fn(hi); \
        int has_max = wide || holds_point(lo, hi, max_phase, TWO_PI); \
        int has_min = wide || holds_point(lo, hi, min_phase, TWO_PI); \
        *rh = has_max ? 1.0 : nmin(up_libm(nmax(fl, fh)), 1.0); \
        *rl = has_min ? -1.0 : nmax(down_libm(nmin(fl, fh)), -1.0); }
PERIODIC(r_sin, sin, HALF_PI, -HALF_PI)
PERIODIC(r_cos, cos, 0.0, PI)
RULE r_tan(ARGS) {
    UNARY; (void)j;
    int wide = too_wide(al, ah, PI);
    double lo = wide ? 0.0 : al, hi = wide ? 0.0 : ah;
    int pole = wide || holds_point(lo, hi, HALF_PI, PI);
    *u |= pole;
    *rl = down_libm(tan(lo));
    *rh = up_libm(tan(hi));
    whole_if(pole, rl, rh);
}
/* the angle of (x, y) = (b, a): corner angles unless the box meets the origin or the cut,
 * which includes y = 0 (a float y may be -0.0 there, whose angle is -pi) */
RULE r_atan2(ARGS) {
    (void)an; (void)bn; (void)u;
    double ylo = al, yhi = ah, xlo = bl, xhi = bh;
    int cut = xlo < 0 && ylo <= 0 && yhi >= 0;
    int origin = xlo <= 0 && xhi >= 0 && ylo <= 0 && yhi >= 0;
    int any_nan = xlo != xlo || xhi != xhi || ylo != ylo || yhi != yhi;
    *j |= cut || origin || any_nan;
    int whole = cut || origin || !(isfinite(xlo) && isfinite(xhi) && isfinite(ylo) && isfinite(yhi));
    double c0 = atan2(ylo, xlo), c1 = atan2(ylo, xhi), c2 = atan2(yhi, xlo), c3 = atan2(yhi, xhi);
    *rl = whole ? -PI_HI : nmax(down_libm(nmin4(c0, c1, c2, c3)), -PI_HI);
    *rh = whole ? PI_HI : nmin(up_libm(nmax4(c0, c1, c2, c3)), PI_HI);
}

/* --------------------------------------------------------------- steps and logic */
static inline double nsign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : x); }
#define STEP(name, fn) \
    RULE name(ARGS) { UNARY; (void)u; \
        *rl = fn(al); *rh = fn(ah); *j |= *rl != *rh; }
STEP(r_floor, floor)
STEP(r_ceil, ceil)
STEP(r_sign, nsign)
static inline void truth(int always, int never, double *rl, double *rh, flag *j) {
    *j |= !always && !never;
    *rl = always ? 1.0 : 0.0;
    *rh = never ? 0.0 : 1.0;
}
/* with a NaN operand, <, <= and == are false (steps._ordered); NaN is true as a logic operand */
#define ORDERED(holds) ((holds) && !(an | bn))
RULE r_lt(ARGS) { (void)u; truth(ORDERED(ah < bl), al >= bh, rl, rh, j); }
RULE r_le(ARGS) { (void)u; truth(ORDERED(ah <= bl), al > bh, rl, rh, j); }
RULE r_eq(ARGS) {
    (void)u;
    truth(ORDERED(al == ah && bl == bh && al == bl), ah < bl || al > bh, rl, rh, j);
}
RULE r_ne(ARGS) {
    double lo, hi;
    r_eq(al, ah, bl, bh, an, bn, &lo, &hi, j, u);
    *rl = 1.0 - hi; *rh = 1.0 - lo;
}
RULE r_not(ARGS) {
    (void)bl; (void)bh; (void)bn; (void)u;
    truth(falsy(al, ah, an), nonzero(al, ah), rl, rh, j);
}
RULE r_and(ARGS) {
    (void)u;
    truth(nonzero(al, ah) && nonzero(bl, bh), falsy(al, ah, an) || falsy(bl, bh, bn), rl, rh, j);
}
RULE r_or(ARGS) {
    (void)u;
    truth(nonzero(al, ah) || nonzero(bl, bh), falsy(al, ah, an) && falsy(bl, bh, bn), rl, rh, j);
}
/* c ? a : b with its flags: a branch counts only where it may be taken (evaluate._branch_flags,
 * steps.select); a branch that cannot be taken is masked out of the hull; a condition that may
 * be NaN may take a */
static inline void r_select(double cl, double ch, flag cj, flag cu, double al, double ah, flag aj,
                            flag au, double bl, double bh, flag bj, flag bu, double *rl,
                            double *rh, flag *j, flag *u) {
    int yes = nonzero(cl, ch), no = falsy(cl, ch, cu);
    int may_a = !no, may_b = !yes;
    *j = cj | (aj & may_a) | (bj & may_b) | (!yes && !no);
    *u = cu | (au & may_a) | (bu & may_b);
    *rl = nmin(no ? INFINITY : al, yes ? INFINITY : bl);
    *rh = nmax(no ? -INFINITY : ah, yes ? -INFINITY : bh);
}
