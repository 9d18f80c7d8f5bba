/* RLS-2 (2.29) with variable forgetting on the seed's §2.5 plant, written plainly: the hand-written limit that
 * benchmarks/bench_paa.py compares fitting.paa against (same law, same predictor, same record).
 *
 * Plant: Γ(θ) = Mθ with M = [[1,-1,0,0],[0,0,1,-1],[1,1,1,1],[0,0,-1,0]] (data/seed_plant.toml), so Γ'θ = M and
 * J⁺ = M⁻¹ (precomputed). Predictor in closed loop with Landau's CLID controller, excitation at the reference:
 * φ(k) = [−ŷ(k), −ŷ(k−1), û(k), û(k−1)], ε° = y − Γᵀφ, F(k+1) = [F − λ2 FφφᵀF/(λ1 + λ2 φᵀFφ)]/λ1 with the guard,
 * θ̂ += M⁻¹F(k+1)φ ε°, ŷ(k+1) = Γ(θ̂(k+1))ᵀφ, S û = R (r − ŷ).
 *
 * Usage: rls2_seed RECORD.bin N f0 lambda1 lambda0 lambda2 guard th1 th2 th3 th4
 *   RECORD.bin holds N doubles r then N doubles y. Prints the final θ̂ and the seconds of the loop alone.
 * Build: cc -O2 -o rls2_seed rls2_seed.c
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static const double M[4][4] = {{1, -1, 0, 0}, {0, 0, 1, -1}, {1, 1, 1, 1}, {0, 0, -1, 0}};
static const double Rc[3] = {0.8659, -1.2763, 0.5204};
static const double Sc[3] = {1, -0.6283, -0.3717};

static void invert4(const double a[4][4], double out[4][4]) {
    double m[4][8];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 8; j++) m[i][j] = j < 4 ? a[i][j] : (j - 4 == i);
    for (int c = 0; c < 4; c++) {
        int p = c;
        for (int r = c + 1; r < 4; r++)
            if ((m[r][c] < 0 ? -m[r][c] : m[r][c]) > (m[p][c] < 0 ? -m[p][c] : m[p][c])) p = r;
        for (int j = 0; j < 8; j++) { double t = m[c][j]; m[c][j] = m[p][j]; m[p][j] = t; }
        double d = m[c][c];
        for (int j = 0; j < 8; j++) m[c][j] /= d;
        for (int r = 0; r < 4; r++)
            if (r != c) { double f = m[r][c]; for (int j = 0; j < 8; j++) m[r][j] -= f * m[c][j]; }
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) out[i][j] = m[i][j + 4];
}

int main(int argc, char **argv) {
    if (argc != 12) { fprintf(stderr, "usage: rls2_seed RECORD.bin N f0 l1 l0 l2 guard th1 th2 th3 th4\n"); return 2; }
    long N = atol(argv[2]);
    double f0 = atof(argv[3]), lam = atof(argv[4]), l0 = atof(argv[5]), l2 = atof(argv[6]), guard = atof(argv[7]);
    double th[4] = {atof(argv[8]), atof(argv[9]), atof(argv[10]), atof(argv[11])};
    double *data = malloc(2 * N * sizeof(double));
    FILE *f = fopen(argv[1], "rb");
    if (!f || fread(data, sizeof(double), 2 * N, f) != (size_t)(2 * N)) { fprintf(stderr, "cannot read record\n"); return 2; }
    fclose(f);
    const double *r = data, *y = data + N;
    double Mi[4][4];
    invert4(M, Mi);
    double F[4][4] = {{0}};
    for (int i = 0; i < 4; i++) F[i][i] = f0;
    double yh[3] = {0}, uh[3] = {0}, rh[2] = {0};
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < N; k++) {
        double phi[4] = {-yh[0], -yh[1], uh[0], uh[1]}, g[4], Fphi[4], pFp = 0, e0 = y[k];
        for (int i = 0; i < 4; i++) { g[i] = 0; for (int j = 0; j < 4; j++) g[i] += M[i][j] * th[j]; e0 -= g[i] * phi[i]; }
        for (int i = 0; i < 4; i++) { Fphi[i] = 0; for (int j = 0; j < 4; j++) Fphi[i] += F[i][j] * phi[j]; pFp += phi[i] * Fphi[i]; }
        double Fn[4][4], tr = 0, den = lam + l2 * pFp;
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) Fn[i][j] = (F[i][j] - l2 * Fphi[i] * Fphi[j] / den) / lam;
        for (int i = 0; i < 4; i++) tr += Fn[i][i];
        if (tr > 4 * f0 / guard)
            for (int i = 0; i < 4; i++)
                for (int j = 0; j < 4; j++) Fn[i][j] = F[i][j] - l2 * Fphi[i] * Fphi[j] / (1 + l2 * pFp);
        double step[4];
        for (int i = 0; i < 4; i++) { step[i] = 0; for (int j = 0; j < 4; j++) step[i] += Fn[i][j] * phi[j]; step[i] *= e0; }
        for (int i = 0; i < 4; i++) { double s = 0; for (int j = 0; j < 4; j++) s += Mi[i][j] * step[j]; th[i] += s; }
        for (int i = 0; i < 4; i++) for (int j = 0; j < 4; j++) F[i][j] = Fn[i][j];
        lam = l0 * lam + 1 - l0;
        double ypost = 0;
        for (int i = 0; i < 4; i++) { double gi = 0; for (int j = 0; j < 4; j++) gi += M[i][j] * th[j]; ypost += gi * phi[i]; }
        yh[2] = yh[1]; yh[1] = yh[0]; yh[0] = ypost;
        double u = (Rc[0] * r[k] + Rc[1] * rh[0] + Rc[2] * rh[1] - (Rc[0] * yh[0] + Rc[1] * yh[1] + Rc[2] * yh[2])
                    - (Sc[1] * uh[0] + Sc[2] * uh[1])) / Sc[0];
        rh[1] = rh[0]; rh[0] = r[k];
        uh[2] = uh[1]; uh[1] = uh[0]; uh[0] = u;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.17g %.17g %.17g %.17g %.9f\n", th[0], th[1], th[2], th[3],
           (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    free(data);
    return 0;
}
