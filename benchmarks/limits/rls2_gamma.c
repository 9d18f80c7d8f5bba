/* RLS-2 (2.29) with variable forgetting for any SISO grey-box model, written plainly: the hand-written limit for a
 * model whose Γ(θ) is nonlinear (benchmarks/bench_paa.py, the continuous-time focus actuator with exact ZOH).
 *
 * Γ(θ) and Γ'θ come from CasADi's generated C of the model's gamma_function (linked in as gamma_jac(), and gamma_val()
 * for Γ alone); everything else is the law and the closed-loop predictor of fitting.paa.run_numpy, per sample:
 *   φ(k) = [−ŷ(k) … −ŷ(k−n+1), û(k−d) … û(k−d−n+1)],  ε° = y − Γᵀφ,
 *   F(k+1) = [F − FφφᵀF/(λ1/λ2 + φᵀFφ)]/λ1 (the guard: F − λ2FφφᵀF/(1 + λ2φᵀFφ) when tr F(k+1) > 2n·f0/α),
 *   θ̂ += D⁻¹(JsᵀJs + δI)⁻¹Jsᵀ F(k+1)φ ε° (Js = J D⁻¹, D the column norms), θ̂ clipped to the bounds,
 *   ŷ(k+1) = Γ(θ̂(k+1))ᵀφ,  S û = T r − R ŷ.
 *
 * Usage: rls2_gamma CONFIG.bin — ints N n d d0 nR nS nT ny nu nr, doubles f0 λ1 λ0 λ2 α δ, θ̂(0), lower, upper, R, S,
 * T, then r(N) and y(N). Prints the final θ̂ and the seconds of the loop alone.
 * Build: cc -O2 rls2_gamma.c gamma.c -lm (gamma.c: CasADi CodeGenerator output with gamma_jac and gamma_val).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef long long casadi_int;
int gamma_jac(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int gamma_jac_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int gamma_val(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int gamma_val_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

static double *read_doubles(FILE *f, long n) {
    double *p = malloc((n > 0 ? n : 1) * sizeof(double));
    if (n > 0 && fread(p, sizeof(double), n, f) != (size_t)n) { fprintf(stderr, "short config\n"); exit(2); }
    return p;
}

/* x = A⁻¹b for a d×d system by Gaussian elimination with partial pivoting (A and b are overwritten). */
static void solve(int d, double *A, double *b, double *x) {
    for (int c = 0; c < d; c++) {
        int p = c;
        for (int r = c + 1; r < d; r++) if (fabs(A[r * d + c]) > fabs(A[p * d + c])) p = r;
        if (p != c) {
            for (int j = 0; j < d; j++) { double t = A[c * d + j]; A[c * d + j] = A[p * d + j]; A[p * d + j] = t; }
            double t = b[c]; b[c] = b[p]; b[p] = t;
        }
        for (int r = c + 1; r < d; r++) {
            double f = A[r * d + c] / A[c * d + c];
            for (int j = c; j < d; j++) A[r * d + j] -= f * A[c * d + j];
            b[r] -= f * b[c];
        }
    }
    for (int r = d - 1; r >= 0; r--) {
        double s = b[r];
        for (int j = r + 1; j < d; j++) s -= A[r * d + j] * x[j];
        x[r] = s / A[r * d + r];
    }
}

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: rls2_gamma CONFIG.bin\n"); return 2; }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { fprintf(stderr, "cannot open %s\n", argv[1]); return 2; }
    long long head[10];
    if (fread(head, sizeof(long long), 10, f) != 10) { fprintf(stderr, "short config\n"); return 2; }
    long N = head[0];
    int n = head[1], d = head[2], d0 = head[3], nR = head[4], nS = head[5], nT = head[6], ny = head[7], nu = head[8],
        nr = head[9], m = 2 * n;
    double *gains = read_doubles(f, 6), *th = read_doubles(f, d0), *lo = read_doubles(f, d0), *hi = read_doubles(f, d0);
    double *Rc = read_doubles(f, nR), *Sc = read_doubles(f, nS), *Tc = read_doubles(f, nT);
    double *r = read_doubles(f, N), *y = read_doubles(f, N);
    fclose(f);
    double f0 = gains[0], lam = gains[1], l0 = gains[2], l2 = gains[3], guard = gains[4], rcond = gains[5];

    casadi_int na, nres, niw, nw, na2, nres2, niw2, nw2;
    gamma_jac_work(&na, &nres, &niw, &nw);
    gamma_val_work(&na2, &nres2, &niw2, &nw2);
    if (na2 > na) na = na2;
    if (nres2 > nres) nres = nres2;
    if (niw2 > niw) niw = niw2;
    if (nw2 > nw) nw = nw2;
    const double **arg = malloc((na + 1) * sizeof(double *));
    double **res = malloc((nres + 1) * sizeof(double *));
    casadi_int *iw = malloc((niw + 1) * sizeof(casadi_int));
    double *w = malloc((nw + 1) * sizeof(double));
    double *g = calloc(m, sizeof(double)), *J = calloc(m * d0, sizeof(double)); /* J column-major, m × d0 */
    double *F = calloc(m * m, sizeof(double)), *Fn = calloc(m * m, sizeof(double));
    double *phi = calloc(m, sizeof(double)), *Fphi = calloc(m, sizeof(double)), *step = calloc(m, sizeof(double));
    double *col = calloc(d0, sizeof(double)), *A = calloc(d0 * d0, sizeof(double)), *b = calloc(d0, sizeof(double));
    double *dx = calloc(d0, sizeof(double));
    double *yh = calloc(ny, sizeof(double)), *uh = calloc(nu, sizeof(double)), *rh = calloc(nr, sizeof(double));
    for (int i = 0; i < m; i++) F[i * m + i] = f0;

    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < N; k++) {
        arg[0] = th; res[0] = g; res[1] = J;
        gamma_jac(arg, res, iw, w, 0);
        for (int i = 0; i < n; i++) { phi[i] = -yh[i]; phi[n + i] = uh[d + i]; }
        double e0 = y[k], pFp = 0, tr = 0;
        for (int i = 0; i < m; i++) e0 -= g[i] * phi[i];
        for (int i = 0; i < m; i++) {
            double s = 0;
            for (int j = 0; j < m; j++) s += F[i * m + j] * phi[j];
            Fphi[i] = s;
            pFp += phi[i] * s;
        }
        double den = lam / l2 + pFp;
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++) Fn[i * m + j] = (F[i * m + j] - Fphi[i] * Fphi[j] / den) / lam;
        for (int i = 0; i < m; i++) tr += Fn[i * m + i];
        if (tr > m * f0 / guard)
            for (int i = 0; i < m; i++)
                for (int j = 0; j < m; j++) Fn[i * m + j] = F[i * m + j] - l2 * Fphi[i] * Fphi[j] / (1 + l2 * pFp);
        memcpy(F, Fn, m * m * sizeof(double));
        for (int i = 0; i < m; i++) {
            double s = 0;
            for (int j = 0; j < m; j++) s += F[i * m + j] * phi[j];
            step[i] = s * e0;
        }
        for (int j = 0; j < d0; j++) {
            double s = 0;
            for (int i = 0; i < m; i++) s += J[j * m + i] * J[j * m + i];
            col[j] = sqrt(s) + 1e-300;
        }
        for (int a = 0; a < d0; a++) {
            double s = 0;
            for (int i = 0; i < m; i++) s += J[a * m + i] / col[a] * step[i];
            b[a] = s;
            for (int c = 0; c < d0; c++) {
                double t = 0;
                for (int i = 0; i < m; i++) t += J[a * m + i] / col[a] * (J[c * m + i] / col[c]);
                A[a * d0 + c] = t + (a == c ? rcond : 0);
            }
        }
        solve(d0, A, b, dx);
        for (int j = 0; j < d0; j++) {
            double v = th[j] + dx[j] / col[j];
            th[j] = v < lo[j] ? lo[j] : (v > hi[j] ? hi[j] : v);
        }
        lam = l0 * lam + 1 - l0;
        arg[0] = th; res[0] = g;
        gamma_val(arg, res, iw, w, 0);
        double ypost = 0;
        for (int i = 0; i < m; i++) ypost += g[i] * phi[i];
        for (int i = ny - 1; i > 0; i--) yh[i] = yh[i - 1];
        yh[0] = ypost;
        double u = 0;
        for (int i = 0; i < nT; i++) u += Tc[i] * (i == 0 ? r[k] : rh[i - 1]);
        for (int i = 0; i < nR; i++) u -= Rc[i] * yh[i];
        for (int i = 1; i < nS; i++) u -= Sc[i] * uh[i - 1];
        u /= Sc[0];
        for (int i = nr - 1; i > 0; i--) rh[i] = rh[i - 1];
        rh[0] = r[k];
        for (int i = nu - 1; i > 0; i--) uh[i] = uh[i - 1];
        uh[0] = u;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    for (int j = 0; j < d0; j++) printf("%.17g ", th[j]);
    printf("%.9f\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    return 0;
}
