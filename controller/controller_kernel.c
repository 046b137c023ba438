/* The controller's per-sample arithmetic in C: the predictive law's rebuild and its
 * fallback checks (cmmvib.controller.predictive.predictive_law, with a state weight or
 * without, and cmmvib.controller.adaptive.PredictiveCore._stability: the model's poles by
 * the Schur-Cohn recursion, the spectral radius of the predicted closed loop), the Kalman
 * filter's updates for a model in observer canonical form
 * (cmmvib.controller.kalman.KalmanFilter), and the primal-dual active-set iteration of
 * the bounded QP (cmmvib.controller.bounded_qp._primal_dual).
 *
 * The controller rebuilds its law at every sample in which the model adapts. In numpy
 * that is some 60 small calls (about 120 us on the benchmark machine), of which the
 * arithmetic is a few microseconds; cmmvib.controller.kernel calls this once instead,
 * through ctypes. The Python functions stay the reference and the fallback without a
 * C compiler: tests/test_controller_kernel.py checks every output against them, and the
 * closed-loop eigenvalues against LAPACK.
 *
 * All matrices are row-major. Sizes: n the state of the law's system (the plant model
 * and the washout), P the prediction horizon N_p, U the control horizon N_u.
 */

#include <float.h>
#include <math.h>
#include <stddef.h>

/* Offsets of the outputs in `out` (in doubles), in this order; Q = P, or 2 P with a state
 * weight w (a second output z = w x whose predictions the cost counts too):
 *   rows      (P + 1) x n   C A^i, i = 0..P (rows 1..P are the free response F)
 *   forced    P             g_i = C A^(i-1) B, i = 1..P
 *   markov    P             C A^(i-1) E
 *   known     P             cumulative sums of markov: the response to a held unit input
 *   response  P x U         G[i][j] = g_(i-j+1) for i >= j, else 0
 *   hessian   U x U         G^T G (+ G_w^T G_w) + R I
 *   plan      U x Q         hessian^-1 [G^T (, G_w^T)]
 *   gain      n             plan[0] . [F (; F_w)]: the state gain of the law's first move
 * and with a state weight:
 *   rows_w    (P + 1) x n   w A^i (rows 1..P are F_w)
 *   forced_w  P             w A^(i-1) B
 *   response_w P x U        G_w, from forced_w as G from forced
 * Their total is cmmvib_law_size(n, P, U, weighted). */
int cmmvib_law_size(int n, int P, int U, int weighted) {
    int size = (P + 1) * n + 3 * P + P * U + U * U + U * P + n;
    return weighted ? size + U * P + (P + 1) * n + P + P * U : size;
}

/* Doubles of scratch that cmmvib_law_build needs. */
int cmmvib_law_work_size(int n, int P, int U) {
    (void)P;
    return U * U + n * n + 3 * n + 2;
}

/* 1 when every pole of 1 - a_1 z^-1 - ... - a_m z^-m lies inside |z| < max_radius:
 * the step-down recursion of cmmvib.controller.state_space.arx_is_stable, in its order of
 * operations. a[i] is read at a[i * stride]; work holds 2 (m + 1) doubles. */
static int schur_cohn_stable(int m, const double *a, int stride, double max_radius, double *work) {
    double *p = work, *q = work + m + 1, scale = 1.0 / max_radius, factor = 1.0;
    int i, order;
    p[0] = 1.0;
    for (i = 0; i < m; i++) {
        factor *= scale;
        p[i + 1] = -a[i * stride] * factor;
    }
    for (order = m; order > 0; order--) {
        double k = p[order] / p[0], d;
        if (!(-1.0 < k && k < 1.0)) return 0;  /* also for NaN */
        d = 1.0 - k * k;
        for (i = 0; i < order; i++) q[i] = (p[i] - k * p[order - i]) / d;
        for (i = 0; i < order; i++) p[i] = q[i];
    }
    return 1;
}

/* Scale rows and columns by powers of two (exact) until each row and its column have
 * similar norms: the eigenvalues are unchanged and the QR iteration below more accurate. */
static void balance(int n, double *a) {
    int converged = 0, sweeps, i, j;
    for (sweeps = 0; !converged && sweeps < 100; sweeps++) {
        converged = 1;
        for (i = 0; i < n; i++) {
            double column = 0.0, row = 0.0, f = 1.0, total, low, high;
            for (j = 0; j < n; j++) {
                if (j == i) continue;
                column += fabs(a[j * n + i]);
                row += fabs(a[i * n + j]);
            }
            if (column == 0.0 || row == 0.0) continue;
            total = column + row;
            low = row / 2.0;
            while (column < low) {
                f *= 2.0;
                column *= 4.0;
            }
            high = row * 2.0;
            while (column > high) {
                f /= 2.0;
                column /= 4.0;
            }
            if ((column + row) / f < 0.95 * total) {
                converged = 0;
                for (j = 0; j < n; j++) a[i * n + j] /= f;
                for (j = 0; j < n; j++) a[j * n + i] *= f;
            }
        }
    }
}

/* Reduce a to upper Hessenberg form by Householder reflections (similar, same
 * eigenvalues). v holds n doubles. */
static void hessenberg(int n, double *a, double *v) {
    int k, i, j;
    for (k = 0; k + 2 < n; k++) {
        double norm = 0.0, alpha, beta = 0.0;
        for (i = k + 1; i < n; i++) norm += a[i * n + k] * a[i * n + k];
        if (norm == 0.0) continue;
        alpha = sqrt(norm);
        if (a[(k + 1) * n + k] > 0.0) alpha = -alpha;
        for (i = k + 1; i < n; i++) v[i] = a[i * n + k];
        v[k + 1] -= alpha;
        for (i = k + 1; i < n; i++) beta += v[i] * v[i];
        if (beta == 0.0) continue;
        beta = 2.0 / beta;
        for (j = k; j < n; j++) {  /* from the left: (I - beta v v^T) a */
            double s = 0.0;
            for (i = k + 1; i < n; i++) s += v[i] * a[i * n + j];
            s *= beta;
            for (i = k + 1; i < n; i++) a[i * n + j] -= s * v[i];
        }
        for (i = 0; i < n; i++) {  /* from the right: a (I - beta v v^T) */
            double s = 0.0;
            for (j = k + 1; j < n; j++) s += a[i * n + j] * v[j];
            s *= beta;
            for (j = k + 1; j < n; j++) a[i * n + j] -= s * v[j];
        }
        for (i = k + 2; i < n; i++) a[i * n + k] = 0.0;
    }
}

/* Apply the reflection I - beta v v^T (v of length `len` on the indices first..) to the
 * rows first.. of h, columns c0..c1, and to its columns first.., rows r0..r1. */
static void reflect(int n, double *h, int len, const double *v, double beta, int first,
                    int c0, int c1, int r0, int r1) {
    int i, j, t;
    for (j = c0; j <= c1; j++) {
        double s = 0.0;
        for (t = 0; t < len; t++) s += v[t] * h[(first + t) * n + j];
        s *= beta;
        for (t = 0; t < len; t++) h[(first + t) * n + j] -= s * v[t];
    }
    for (i = r0; i <= r1; i++) {
        double s = 0.0;
        for (t = 0; t < len; t++) s += h[i * n + first + t] * v[t];
        s *= beta;
        for (t = 0; t < len; t++) h[i * n + first + t] -= s * v[t];
    }
}

/* reflect for len = 3 (the Francis step's reflections), unrolled: the same operations in
 * the same order, so the same result to the last bit, in two thirds of the time. */
static void reflect3(int n, double *h, const double *v, double beta, int first, int c0, int c1,
                     int r0, int r1) {
    const double v0 = v[0], v1 = v[1], v2 = v[2];
    double *p0 = h + first * n, *p1 = p0 + n, *p2 = p1 + n;
    int i, j;
    for (j = c0; j <= c1; j++) {
        double s = 0.0;
        s += v0 * p0[j];
        s += v1 * p1[j];
        s += v2 * p2[j];
        s *= beta;
        p0[j] -= s * v0;
        p1[j] -= s * v1;
        p2[j] -= s * v2;
    }
    for (i = r0; i <= r1; i++) {
        double *row = h + i * n + first, s = 0.0;
        s += row[0] * v0;
        s += row[1] * v1;
        s += row[2] * v2;
        s *= beta;
        row[0] -= s * v0;
        row[1] -= s * v1;
        row[2] -= s * v2;
    }
}

/* v and beta of the reflection that maps x (length len) onto a multiple of e_1; 0 when
 * x is zero (no reflection needed). */
static double householder(int len, const double *x, double *v) {
    double norm = 0.0, alpha, beta = 0.0;
    int t;
    for (t = 0; t < len; t++) norm += x[t] * x[t];
    if (norm == 0.0) return 0.0;
    alpha = sqrt(norm);
    if (x[0] > 0.0) alpha = -alpha;
    for (t = 0; t < len; t++) v[t] = x[t];
    v[0] -= alpha;
    for (t = 0; t < len; t++) beta += v[t] * v[t];
    return beta == 0.0 ? 0.0 : 2.0 / beta;
}

/* One Francis double-shift QR step on the unreduced block lo..hi of the Hessenberg h
 * (Golub & Van Loan, Matrix Computations, algorithm 7.5.1). Only the block is updated:
 * the eigenvalues, not the Schur vectors, are wanted. */
static void francis_step(int n, double *h, int lo, int hi, int exceptional) {
    double s, t, x[3], v[3], beta;
    int k;
#define H(i, j) h[(i) * n + (j)]
    if (exceptional) {  /* an ad hoc shift that breaks a cycle (as LAPACK's dlahqr does) */
        double w = fabs(H(hi, hi - 1)) + fabs(H(hi - 1, hi - 2)), c = 0.75 * w + H(hi, hi);
        s = 2.0 * c;
        t = c * c + 0.4375 * w * w;
    } else {  /* the eigenvalues of the trailing 2 x 2 block */
        s = H(hi - 1, hi - 1) + H(hi, hi);
        t = H(hi - 1, hi - 1) * H(hi, hi) - H(hi - 1, hi) * H(hi, hi - 1);
    }
    /* The first column of (H - s1 I)(H - s2 I) = H^2 - s H + t I. */
    x[0] = H(lo, lo) * H(lo, lo) + H(lo, lo + 1) * H(lo + 1, lo) - s * H(lo, lo) + t;
    x[1] = H(lo + 1, lo) * (H(lo, lo) + H(lo + 1, lo + 1) - s);
    x[2] = H(lo + 1, lo) * H(lo + 2, lo + 1);
    for (k = lo; k + 2 <= hi; k++) {
        beta = householder(3, x, v);
        if (beta != 0.0) {
            int c0 = k > lo ? k - 1 : lo, r1 = k + 3 < hi ? k + 3 : hi;
            reflect3(n, h, v, beta, k, c0, hi, lo, r1);
        }
        x[0] = H(k + 1, k);
        x[1] = H(k + 2, k);
        x[2] = k + 3 <= hi ? H(k + 3, k) : 0.0;
    }
    beta = householder(2, x, v);
    if (beta != 0.0) reflect(n, h, 2, v, beta, hi - 1, hi - 2 > lo ? hi - 2 : lo, hi, lo, hi);
#undef H
}

/* Largest |eigenvalue| of the n x n matrix a (destroyed). 0 on success, 1 when the QR
 * iteration did not converge. v holds n doubles. */
static int spectral_radius(int n, double *a, double *v, double *radius) {
    double largest = 0.0, norm = 0.0;
    int hi = n - 1, iterations = 0, i, j;
    balance(n, a);
    hessenberg(n, a, v);
    for (i = 0; i < n; i++)
        for (j = i > 0 ? i - 1 : 0; j < n; j++) norm += fabs(a[i * n + j]);
    while (hi >= 0) {
        int lo;
        for (lo = hi; lo > 0; lo--) {  /* the unreduced block that ends at hi */
            double s = fabs(a[(lo - 1) * n + lo - 1]) + fabs(a[lo * n + lo]);
            if (s == 0.0) s = norm;
            if (fabs(a[lo * n + lo - 1]) <= DBL_EPSILON * s) {
                a[lo * n + lo - 1] = 0.0;
                break;
            }
        }
        if (lo == hi) {  /* a real eigenvalue */
            double m = fabs(a[hi * n + hi]);
            if (m > largest) largest = m;
            hi -= 1;
            iterations = 0;
        } else if (lo == hi - 1) {  /* a 2 x 2 block: a real pair or a complex one */
            double p = 0.5 * (a[lo * n + lo] - a[hi * n + hi]), bc = a[lo * n + hi] * a[hi * n + lo];
            double d = a[hi * n + hi], disc = p * p + bc, m1, m2;
            if (disc >= 0.0) {
                double z = p + (p >= 0.0 ? sqrt(disc) : -sqrt(disc));
                m1 = fabs(d + z);
                m2 = z != 0.0 ? fabs(d - bc / z) : fabs(d);
            } else {
                m1 = m2 = hypot(d + p, sqrt(-disc));
            }
            if (m1 > largest) largest = m1;
            if (m2 > largest) largest = m2;
            hi -= 2;
            iterations = 0;
        } else {
            if (++iterations > 60) return 1;
            francis_step(n, a, lo, hi, iterations % 10 == 0);
        }
    }
    *radius = largest;
    return 0;
}

/* The spectral radius of the n x n matrix m (not changed) into *radius: inf when an
 * entry is not finite or the QR iteration does not converge. work holds n * n + n
 * doubles. */
void cmmvib_spectral_radius(int n, const double *m, double *work, double *radius) {
    int i;
    for (i = 0; i < n * n; i++) {
        if (!isfinite(m[i])) {
            *radius = INFINITY;
            return;
        }
        work[i] = m[i];
    }
    if (spectral_radius(n, work, work + n * n, radius) != 0) *radius = INFINITY;
}

/* C A^i for i = 0..P into rows ((P + 1) x n, each row a sum of A's rows), and from
 * C A^(i-1) the Markov parameters of B (and of E, when markov is not NULL). */
static void powers(int n, const double *A, const double *B, const double *E, const double *C,
                   int P, double *rows, double *forced, double *markov) {
    int i, j, k;
    for (j = 0; j < n; j++) rows[j] = C[j];
    for (i = 1; i <= P; i++) {
        const double *previous = rows + (i - 1) * n;
        double *row = rows + i * n, g = 0.0, h = 0.0;
        for (j = 0; j < n; j++) {
            row[j] = 0.0;
            g += previous[j] * B[j];
            if (markov) h += previous[j] * E[j];
        }
        for (k = 0; k < n; k++) {
            const double factor = previous[k], *a_row = A + k * n;
            for (j = 0; j < n; j++) row[j] += factor * a_row[j];
        }
        forced[i - 1] = g;
        if (markov) markov[i - 1] = h;
    }
}

/* Build the law of (A, B, E, C) for N_p = P, N_u = U and weight R into `out` (layout
 * above; with U = 1, the law of equation 10: hessian holds sum g_i^2 (+ sum g_w,i^2) + R
 * and plan the known-input gain g / hessian), with the state weight W (NULL: none), and,
 * when `check` is set, the fallback checks:
 *   *model_stable  1 / 0: the poles of the plant model (the first column of A's leading
 *                  plant_order x plant_order block) inside |z| < max_radius; -1 unchecked
 *   *radius        the spectral radius of A - B gain^T when the model is stable (inf if
 *                  not finite or the eigenvalues did not converge), NaN otherwise
 * Returns 0 on success; 1 when an input is not finite, the weighted output responds to
 * the known input, or the Hessian is not positive definite in floating point (the caller
 * then takes the numpy path, which decides). */
int cmmvib_law_build(int n, const double *A, const double *B, const double *E, const double *C,
                     const double *W, int P, int U, double R, int check, int plant_order,
                     double max_radius, double *out, double *work, int *model_stable,
                     double *radius) {
    int Q = W ? 2 * P : P;
    double *rows = out, *forced = rows + (P + 1) * n, *markov = forced + P, *known = markov + P;
    double *response = known + P, *hessian = response + P * U, *plan = hessian + U * U;
    double *gain = plan + U * Q;
    double *rows_w = gain + n, *forced_w = rows_w + (P + 1) * n, *response_w = forced_w + P;
    double *chol = work, *loop = work + U * U, *v = loop + n * n, *sc = v + n;
    double sum;
    int i, j, k;

    for (i = 0; i < n * n; i++)
        if (!isfinite(A[i])) return 1;
    for (i = 0; i < n; i++)
        if (!(isfinite(B[i]) && isfinite(E[i]) && isfinite(C[i]) && (!W || isfinite(W[i]))))
            return 1;
    if (!(isfinite(R) && R > 0.0)) return 1;

    powers(n, A, B, E, C, P, rows, forced, markov);
    sum = 0.0;
    for (i = 0; i < P; i++) {
        sum += markov[i];
        known[i] = sum;
    }
    for (i = 0; i < P; i++)
        for (j = 0; j < U; j++) response[i * U + j] = i >= j ? forced[i - j] : 0.0;
    if (W) {
        powers(n, A, B, E, W, P, rows_w, forced_w, NULL);
        for (i = 0; i < P; i++) {  /* z must not respond to the known input */
            double s = 0.0;
            for (j = 0; j < n; j++) s += rows_w[i * n + j] * E[j];
            if (s != 0.0) return 1;
        }
        for (i = 0; i < P; i++)
            for (j = 0; j < U; j++) response_w[i * U + j] = i >= j ? forced_w[i - j] : 0.0;
    }

    if (U == 1) {  /* the one-move law of equation 10, in the order of its numpy code */
        double denominator = 0.0, extra = 0.0;
        for (i = 0; i < P; i++) denominator += forced[i] * forced[i];
        denominator += R;
        if (W) {
            for (i = 0; i < P; i++) extra += forced_w[i] * forced_w[i];
            denominator += extra;
        }
        hessian[0] = denominator;
        for (i = 0; i < P; i++) plan[i] = forced[i] / denominator;
        if (W)
            for (i = 0; i < P; i++) plan[P + i] = forced_w[i] / denominator;
        for (j = 0; j < n; j++) {
            double s = 0.0, t = 0.0;
            for (i = 0; i < P; i++) s += forced[i] * rows[(i + 1) * n + j];
            if (W)
                for (i = 0; i < P; i++) t += forced_w[i] * rows_w[(i + 1) * n + j];
            gain[j] = (s + t) / denominator;
        }
        goto checks;
    }

    /* The Hessian G^T G (+ G_w^T G_w) + R I. With G Toeplitz, (G^T G)[i][j] =
     * sum_{k >= max(i, j)} g_(k-i+1) g_(k-j+1) over k < P: its last row directly, then each
     * entry from the one below and to the right, (G^T G)[i][j] = (G^T G)[i+1][j+1] +
     * g_(P-i) g_(P-j), a sum of the same terms (the diagonal: of positive ones, without
     * cancellation); the same for G_w, in the same sums. */
    for (j = 0; j < U; j++) {
        double s = 0.0;
        for (k = U - 1; k < P; k++) s += forced[k - (U - 1)] * forced[k - j];
        if (W)
            for (k = U - 1; k < P; k++) s += forced_w[k - (U - 1)] * forced_w[k - j];
        hessian[(U - 1) * U + j] = hessian[j * U + U - 1] = s;
    }
    for (i = U - 2; i >= 0; i--)
        for (j = i; j >= 0; j--) {
            double s = hessian[(i + 1) * U + j + 1] + forced[P - 1 - i] * forced[P - 1 - j];
            if (W) s += forced_w[P - 1 - i] * forced_w[P - 1 - j];
            hessian[i * U + j] = hessian[j * U + i] = s;
        }
    for (i = 0; i < U; i++) hessian[i * U + i] += R;
    /* Its Cholesky factor L (lower, in chol). */
    for (j = 0; j < U; j++) {
        double d = hessian[j * U + j];
        for (k = 0; k < j; k++) d -= chol[j * U + k] * chol[j * U + k];
        if (!(d > 0.0 && isfinite(d))) return 1;
        chol[j * U + j] = sqrt(d);
        for (i = j + 1; i < U; i++) {
            double s = hessian[i * U + j];
            for (k = 0; k < j; k++) s -= chol[i * U + k] * chol[j * U + k];
            chol[i * U + j] = s / chol[j * U + j];
        }
    }
    /* plan = H^-1 [G^T, G_w^T]: L Y = the right-hand sides, then L^T X = Y, a row of all
     * Q columns at a time. */
    for (i = 0; i < U; i++) {
        double *row = plan + i * Q, scale = 1.0 / chol[i * U + i];
        for (j = 0; j < P; j++) row[j] = response[j * U + i];
        if (W)
            for (j = 0; j < P; j++) row[P + j] = response_w[j * U + i];
        for (k = 0; k < i; k++) {
            const double factor = chol[i * U + k], *done = plan + k * Q;
            for (j = 0; j < Q; j++) row[j] -= factor * done[j];
        }
        for (j = 0; j < Q; j++) row[j] *= scale;
    }
    for (i = U - 1; i >= 0; i--) {
        double *row = plan + i * Q, scale = 1.0 / chol[i * U + i];
        for (k = i + 1; k < U; k++) {
            const double factor = chol[k * U + i], *done = plan + k * Q;
            for (j = 0; j < Q; j++) row[j] -= factor * done[j];
        }
        for (j = 0; j < Q; j++) row[j] *= scale;
    }
    for (j = 0; j < n; j++) gain[j] = 0.0;
    for (i = 0; i < P; i++) {
        const double factor = plan[i], *free_row = rows + (i + 1) * n;
        for (j = 0; j < n; j++) gain[j] += factor * free_row[j];
    }
    if (W)
        for (i = 0; i < P; i++) {
            const double factor = plan[P + i], *free_row = rows_w + (i + 1) * n;
            for (j = 0; j < n; j++) gain[j] += factor * free_row[j];
        }

checks:
    *model_stable = -1;
    *radius = NAN;
    if (!check) return 0;
    *model_stable = schur_cohn_stable(plant_order, A, n, max_radius, sc);
    if (!*model_stable) return 0;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double value = A[i * n + j] - B[i] * gain[j];
            if (!isfinite(value)) {
                *radius = INFINITY;
                return 0;
            }
            loop[i * n + j] = value;
        }
    if (spectral_radius(n, loop, v, radius) != 0) *radius = INFINITY;
    return 0;
}

/* The measurement update of KalmanFilter.measurement_update for C = [1, 0, ..., 0], in
 * the order of its numpy operations (bit for bit: no fused multiply-add). P (n x n) is
 * updated in place; the new state goes to state_out, the gain to gain; pc holds n
 * doubles. Returns the innovation y - x_0. */
double cmmvib_kalman_measurement(int n, const double *state, double *P, double r, double y,
                                 double *state_out, double *gain, double *pc) {
    double variance, innovation = y - state[0];
    int i, j;
    for (i = 0; i < n; i++) pc[i] = P[i * n];
    variance = pc[0] + r;
    for (i = 0; i < n; i++) gain[i] = pc[i] / variance;
    for (i = 0; i < n; i++) state_out[i] = state[i] + gain[i] * innovation;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) P[i * n + j] = P[i * n + j] - gain[i] * pc[j];
    for (i = 0; i < n; i++)  /* 0.5 (P + P^T); the diagonal is unchanged by it */
        for (j = i + 1; j < n; j++) P[i * n + j] = P[j * n + i] = 0.5 * (P[i * n + j] + P[j * n + i]);
    return innovation;
}

/* The time update of KalmanFilter.time_update for the model (a, b) in observer canonical
 * form (A with a in its first column and ones on its superdiagonal, B = b):
 * x+ = A x + B u and P+ = A P A^T + q I by the structure of A, O(n^2). P is updated in
 * place; work holds n * n doubles. */
void cmmvib_kalman_time(int n, const double *a, const double *b, double u, double q,
                        const double *state, double *P, double *state_out, double *work) {
    int i, j;
    for (i = 0; i < n; i++)
        state_out[i] = a[i] * state[0] + (i + 1 < n ? state[i + 1] : 0.0) + b[i] * u;
    for (i = 0; i < n; i++)  /* work = A P: row i is a_i P[0] + P[i + 1] */
        for (j = 0; j < n; j++)
            work[i * n + j] = a[i] * P[j] + (i + 1 < n ? P[(i + 1) * n + j] : 0.0);
    for (i = 0; i < n; i++)  /* P+ = work A^T: entry (i, j) is work[i][0] a_j + work[i][j + 1] */
        for (j = 0; j < n; j++)
            P[i * n + j] = work[i * n] * a[j] + (j + 1 < n ? work[i * n + j + 1] : 0.0);
    for (i = 0; i < n; i++) P[i * n + i] += q;
}

/* cmmvib_law_build for the plant model (a, b) of order m in observer canonical form with
 * the washout of pole a_w appended, the system of PredictiveCore.augmented (n = m + 1):
 *   A = [[A_p, -b], [0, a_w]], B = [b, 1 - a_w], E = [b, 0], C = [1, 0, ..., 0],
 * A_p with a in its first column and ones on its superdiagonal, and with travel_weight
 * q > 0 the state weight w = sqrt(q) e_n on the washout's state (the travel the correction
 * holds back). The five are written to the start of `out` (A, B, E, C, w: n * n + 4 n
 * doubles), the law after them. */
int cmmvib_law_build_arx(int m, const double *a, const double *b, double pole,
                         double travel_weight, int P, int U, double R, int check,
                         double max_radius, double *out, double *work, int *model_stable,
                         double *radius) {
    int n = m + 1, i;
    double *A = out, *B = A + n * n, *E = B + n, *C = E + n, *W = C + n;
    for (i = 0; i < n * n + 4 * n; i++) out[i] = 0.0;
    W[m] = sqrt(travel_weight);
    for (i = 0; i < m; i++) {
        A[i * n] = a[i];
        if (i + 1 < m) A[i * n + i + 1] = 1.0;
        A[i * n + m] = -b[i];
        B[i] = b[i];
        E[i] = b[i];
    }
    A[m * n + m] = pole;
    B[m] = 1.0 - pole;
    C[0] = 1.0;
    return cmmvib_law_build(n, A, B, E, C, travel_weight > 0.0 ? W : NULL, P, U, R, check, m,
                            max_radius, out + n * n + 4 * n, work, model_stable, radius);
}

/* The primal-dual active-set iteration of cmmvib.controller.bounded_qp._primal_dual for
 * min 1/2 x^T H x + g^T x with lower <= x <= upper (+-inf: no bound), in its order of
 * steps: guess the held bounds from the point and its multipliers, solve over the free
 * variables, repeat until the guess repeats.
 *   x       in: the unconstrained minimiser; out: the minimiser (clipped to the bounds)
 *   active  out: 1 where a bound holds (n ints)
 *   work    n * n + 4 n doubles
 * Returns the iterations used when the guess settled and the KKT conditions hold; 0 when
 * it did not settle in max_iterations or the KKT check failed, -1 when a Cholesky
 * factorisation failed (the caller's methods then decide; x is then undefined). */
int cmmvib_bounded_qp(int n, const double *H, const double *g, const double *lower,
                      const double *upper, double *x, int *active, int max_iterations,
                      double *work) {
    double *chol = work, *rhs = work + n * n, *multiplier = rhs + n;
    int *flags = (int *)(multiplier + n);  /* 4 n ints in the last 2 n doubles */
    int *at_lower = flags, *at_upper = flags + n, *new_lower = flags + 2 * n;
    int *new_upper = flags + 3 * n, *free_index = active;  /* active is scratch until the end */
    int iteration, i, j, k;
    for (i = 0; i < n; i++) {
        at_lower[i] = x[i] < lower[i];
        at_upper[i] = x[i] > upper[i];
    }
    for (iteration = 1; iteration <= max_iterations; iteration++) {
        int m = 0, same = 1;
        for (i = 0; i < n; i++) {
            if (!(at_lower[i] || at_upper[i])) free_index[m++] = i;
            x[i] = at_lower[i] ? lower[i] : upper[i];
        }
        if (m > 0) {
            /* rhs = -g[free] - H[free, held] x[held]; chol: the Cholesky factor of H[free, free] */
            for (i = 0; i < m; i++) {
                int r = free_index[i];
                double s = -g[r];
                for (j = 0; j < n; j++)
                    if (at_lower[j] || at_upper[j]) s -= H[r * n + j] * x[j];
                rhs[i] = s;
            }
            for (j = 0; j < m; j++) {
                double d = H[free_index[j] * n + free_index[j]];
                for (k = 0; k < j; k++) d -= chol[j * m + k] * chol[j * m + k];
                if (!(d > 0.0 && isfinite(d))) return -1;
                chol[j * m + j] = sqrt(d);
                for (i = j + 1; i < m; i++) {
                    double s = H[free_index[i] * n + free_index[j]];
                    for (k = 0; k < j; k++) s -= chol[i * m + k] * chol[j * m + k];
                    chol[i * m + j] = s / chol[j * m + j];
                }
            }
            for (i = 0; i < m; i++) {  /* L y = rhs */
                double s = rhs[i];
                for (k = 0; k < i; k++) s -= chol[i * m + k] * rhs[k];
                rhs[i] = s / chol[i * m + i];
            }
            for (i = m - 1; i >= 0; i--) {  /* L^T x = y */
                double s = rhs[i];
                for (k = i + 1; k < m; k++) s -= chol[k * m + i] * rhs[k];
                rhs[i] = s / chol[i * m + i];
            }
            for (i = 0; i < m; i++) x[free_index[i]] = rhs[i];
        }
        for (i = 0; i < n; i++) {  /* H x + g at the held bounds (> 0 lower, < 0 upper), else 0 */
            double s = g[i];
            if (!(at_lower[i] || at_upper[i])) {
                multiplier[i] = 0.0;
                continue;
            }
            for (j = 0; j < n; j++) s += H[i * n + j] * x[j];
            multiplier[i] = s;
        }
        for (i = 0; i < n; i++) {
            new_lower[i] = isfinite(lower[i]) && multiplier[i] + lower[i] > x[i];
            new_upper[i] = isfinite(upper[i]) && x[i] - multiplier[i] > upper[i] && !new_lower[i];
            if (new_lower[i] != at_lower[i] || new_upper[i] != at_upper[i]) same = 0;
        }
        if (same) {
            for (i = 0; i < n; i++) {
                if (at_lower[i] && !(multiplier[i] >= 0.0)) return 0;
                if (at_upper[i] && !(multiplier[i] <= 0.0)) return 0;
            }
            for (i = 0; i < n; i++) {
                if (x[i] < lower[i]) x[i] = lower[i];
                if (x[i] > upper[i]) x[i] = upper[i];
                active[i] = at_lower[i] || at_upper[i];
            }
            return iteration;
        }
        for (i = 0; i < n; i++) {
            at_lower[i] = new_lower[i];
            at_upper[i] = new_upper[i];
        }
    }
    return 0;
}
