/* One Bierman UDU^T update of the augmented multiple-model least squares
 * (Shi & Ni, Table 1 steps 2-7), the arithmetic of
 * cmmvib.ident.udls.MultipleModelLeastSquares.update in C.
 *
 * Python calls it once per sample through ctypes (cmmvib.ident.kernel): at the
 * 17 x 17 factors of n_max = 8 the interpreted loops took about 50 us per sample,
 * a third of the controller's time budget; this takes about 1 us.
 *
 * Storage: U is size x size, row-major, unit upper triangular (only the strictly
 * upper part is read or written); D holds the diagonal.
 */

#include <math.h>

/* Returns 1 when the update was applied (or adapt is 0 and the sample was only
 * evaluated), 0 when the identifiability check rejected it (U and D unchanged).
 *
 * f[j]   a-priori prediction error of column j: phi_j + sum_{i<j} U_ij phi_i
 * inc[j] loss increment lambda f_j^2 / alpha_{j-1}
 * *largest  largest tentative D_jj(t) (inf when not finite)
 * work   scratch of 3 * size doubles
 */
int cmmvib_udls_update(int size, double lambda, double covariance_limit, double *U, double *D,
                       const double *phi, int adapt, double *f, double *inc, double *largest,
                       double *work) {
    double *g = work;                 /* D f, then the Kalman gain vector of the sweep */
    double *alphas = work + size;     /* alpha_0 .. alpha_{size-1} (alpha_{-1} = lambda) */
    double *tentative = work + 2 * size;
    double alpha = lambda, biggest = -INFINITY, smallest = INFINITY;
    int finite = 1, i, j;

    /* Step 2: f = U^T phi, g = D f. */
    for (j = 0; j < size; j++) {
        double sum = 0.0;  /* summed in the order of the Python reference */
        for (i = 0; i < j; i++) sum += U[i * size + j] * phi[i];
        f[j] = phi[j] + sum;
        g[j] = D[j] * f[j];
    }
    /* Steps 3-4 and 7: alpha_j, the tentative D_jj(t) and the loss increments. */
    for (j = 0; j < size; j++) {
        double next = alpha + f[j] * g[j];
        double value = D[j] * alpha / (next * lambda);
        tentative[j] = value;
        inc[j] = lambda * f[j] * f[j] / alpha;
        if (!isfinite(value)) finite = 0;
        if (value > biggest) biggest = value;
        if (value < smallest) smallest = value;
        alphas[j] = alpha;  /* alpha_{j-1} */
        alpha = next;
    }
    if (!isfinite(alpha)) finite = 0;
    *largest = finite ? biggest : INFINITY;
    if (!adapt) return 1;
    if (!(finite && biggest <= covariance_limit && smallest > 0.0)) return 0;
    /* Steps 5-6: Bierman's column sweep; the gains use the old U_ij. */
    /* g[0..j-1] is the running gain vector k; g[j] still holds D_j f_j. */
    for (j = 1; j < size; j++) {
        double factor = -f[j] / alphas[j];
        double gj = g[j];
        for (i = 0; i < j; i++) {
            double old = U[i * size + j];
            U[i * size + j] = old + g[i] * factor;
            g[i] += old * gj;
        }
    }
    for (j = 0; j < size; j++) D[j] = tentative[j];
    return 1;
}
