/* The fast A-layer solver as one fused CPU kernel: smallest eigenpair of symmetric 4x4 matrices and
 * its analytic backward. Same method and fallback criterion as the pure-torch path
 * (rotlearn/so3/fast_eig.py, whose module docstring explains every step); here each sample is
 * computed in double precision whatever the input dtype, in blocks of BLOCK samples transposed to
 * "structure of arrays" so that the compiler vectorises the per-sample code across samples.
 *
 * Input layout: theta (n, 10) row-major, the entries a00 a01 a02 a03 a11 a12 a13 a22 a23 a33 of a
 * symmetric matrix (the upper triangle row by row, which is also the lower triangle column by column).
 * Built and loaded by rotlearn/so3/fast_eig_cpu.py (gcc -O3 -fopenmp, ctypes).
 */
#include <float.h>
#include <math.h>
#include <stdint.h>

#define INLINE inline __attribute__((always_inline))
#define BLOCK 64
#define LAGUERRE_STEPS 4
#define LEFT_START (-0.87)  /* < -sqrt(3)/2: left of every eigenvalue of a trace-0, unit-norm 4x4 matrix */
#define ROUND_C0 8.0
#define GAP_MARGIN_C 64.0

/* what pads a block's unused lanes: diag(1, 2, 3, 4), well conditioned, min-eigenvector e_0 */
static const double PAD_THETA[10] = {1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 3.0, 0.0, 4.0};

/* flags written per sample */
#define FLAG_OK 0
#define FLAG_FALLBACK 1 /* the fast path's error bound exceeds the tolerance: recompute exactly */
#define FLAG_NONFINITE 2 /* an input entry is NaN or +-Inf */

typedef struct {
    double a00, a01, a02, a03, a11, a12, a13, a22, a23, a33;
} sym4;

typedef struct {
    double s0, s1, s2, s3, s4, s5, c0, c1, c2, c3, c4, c5;
} minors4;

/* the 2x2 minors of rows (0, 1) and of rows (2, 3) */
static INLINE minors4 minors(sym4 A) {
    minors4 m;
    m.s0 = A.a00 * A.a11 - A.a01 * A.a01;
    m.s1 = A.a00 * A.a12 - A.a01 * A.a02;
    m.s2 = A.a00 * A.a13 - A.a01 * A.a03;
    m.s3 = A.a01 * A.a12 - A.a11 * A.a02;
    m.s4 = A.a01 * A.a13 - A.a11 * A.a03;
    m.s5 = A.a02 * A.a13 - A.a12 * A.a03;
    m.c0 = A.a02 * A.a13 - A.a03 * A.a12;
    m.c1 = A.a02 * A.a23 - A.a03 * A.a22;
    m.c2 = A.a02 * A.a33 - A.a03 * A.a23;
    m.c3 = A.a12 * A.a23 - A.a13 * A.a22;
    m.c4 = A.a12 * A.a33 - A.a13 * A.a23;
    m.c5 = A.a22 * A.a33 - A.a23 * A.a23;
    return m;
}

static INLINE double det4(minors4 m) {
    return m.s0 * m.c5 - m.s1 * m.c4 + m.s2 * m.c3 + m.s3 * m.c2 - m.s4 * m.c1 + m.s5 * m.c0;
}

/* the adjugate (symmetric for symmetric A) */
static INLINE sym4 adjugate(sym4 A, minors4 m) {
    sym4 B;
    B.a00 = A.a11 * m.c5 - A.a12 * m.c4 + A.a13 * m.c3;
    B.a11 = A.a00 * m.c5 - A.a02 * m.c2 + A.a03 * m.c1;
    B.a22 = A.a33 * m.s0 - A.a13 * m.s2 + A.a03 * m.s4;
    B.a33 = A.a22 * m.s0 - A.a12 * m.s1 + A.a02 * m.s3;
    B.a01 = A.a02 * m.c4 - A.a01 * m.c5 - A.a03 * m.c3;
    B.a02 = A.a13 * m.s5 - A.a23 * m.s4 + A.a33 * m.s3;
    B.a03 = A.a22 * m.s4 - A.a12 * m.s5 - A.a23 * m.s3;
    B.a12 = A.a23 * m.s2 - A.a03 * m.s5 - A.a33 * m.s1;
    B.a13 = A.a02 * m.s5 - A.a22 * m.s2 + A.a23 * m.s1;
    B.a23 = A.a12 * m.s2 - A.a02 * m.s4 - A.a23 * m.s0;
    return B;
}

static INLINE void symvec(sym4 A, const double v[4], double y[4]) {
    y[0] = A.a00 * v[0] + A.a01 * v[1] + A.a02 * v[2] + A.a03 * v[3];
    y[1] = A.a01 * v[0] + A.a11 * v[1] + A.a12 * v[2] + A.a13 * v[3];
    y[2] = A.a02 * v[0] + A.a12 * v[1] + A.a22 * v[2] + A.a23 * v[3];
    y[3] = A.a03 * v[0] + A.a13 * v[1] + A.a23 * v[2] + A.a33 * v[3];
}

static INLINE double dot4(const double u[4], const double v[4]) {
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2] + u[3] * v[3];
}

static INLINE void normalize4(double v[4]) {
    double inv = 1.0 / sqrt(dot4(v, v));
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) v[k] *= inv;
}

/* S - rho I + q q^T */
static INLINE sym4 shift_deflate(sym4 S, double rho, const double q[4]) {
    sym4 M;
    M.a00 = S.a00 - rho + q[0] * q[0];
    M.a01 = S.a01 + q[0] * q[1];
    M.a02 = S.a02 + q[0] * q[2];
    M.a03 = S.a03 + q[0] * q[3];
    M.a11 = S.a11 - rho + q[1] * q[1];
    M.a12 = S.a12 + q[1] * q[2];
    M.a13 = S.a13 + q[1] * q[3];
    M.a22 = S.a22 - rho + q[2] * q[2];
    M.a23 = S.a23 + q[2] * q[3];
    M.a33 = S.a33 - rho + q[3] * q[3];
    return M;
}

/* The normalised matrix Ah = (A / mx - t I) / f: trace 0, unit Frobenius norm.
 * mx = max |a_ij|, t = tr(A / mx) / 4, f = ||A / mx - t I||_F. Returns 0 if an entry is not finite. */
static INLINE int normalise(const double a[10], sym4 *S, double *mx, double *t, double *f) {
    int finite = 1;
    double m = 0.0;
    _Pragma("GCC unroll 16") for (int k = 0; k < 10; k++) {
        double x = fabs(a[k]);
        finite &= (x <= DBL_MAX);
        m = x > m ? x : m;
    }
    double s = 1.0 / m;
    double d0 = a[0] * s, d1 = a[4] * s, d2 = a[7] * s, d3 = a[9] * s;
    double tt = 0.25 * ((d0 + d1) + (d2 + d3));
    sym4 T = {d0 - tt, a[1] * s, a[2] * s, a[3] * s, d1 - tt, a[5] * s, a[6] * s, d2 - tt, a[8] * s, d3 - tt};
    double ff = sqrt(T.a00 * T.a00 + T.a11 * T.a11 + T.a22 * T.a22 + T.a33 * T.a33
                     + 2.0 * (T.a01 * T.a01 + T.a02 * T.a02 + T.a03 * T.a03 + T.a12 * T.a12 + T.a13 * T.a13 + T.a23 * T.a23));
    double inv_f = 1.0 / ff;
    S->a00 = T.a00 * inv_f; S->a01 = T.a01 * inv_f; S->a02 = T.a02 * inv_f; S->a03 = T.a03 * inv_f;
    S->a11 = T.a11 * inv_f; S->a12 = T.a12 * inv_f; S->a13 = T.a13 * inv_f;
    S->a22 = T.a22 * inv_f; S->a23 = T.a23 * inv_f; S->a33 = T.a33 * inv_f;
    *mx = m;
    *t = tt;
    *f = ff;
    return finite;
}

/* e3 (sum of the principal 3x3 minors) and e4 = det of S: p(x) = x^4 - x^2/2 - e3 x + e4 */
static INLINE void charpoly(sym4 S, double *e3, double *e4) {
    minors4 m = minors(S);
    sym4 B = adjugate(S, m);
    *e3 = (B.a00 + B.a11) + (B.a22 + B.a33);
    *e4 = det4(m);
}

/* Laguerre steps on p from LEFT_START, left of every root: monotone increase to the smallest root,
 * cubic once close. */
static INLINE double laguerre_min(double e3, double e4) {
    double x = LEFT_START;
    _Pragma("GCC unroll 16") for (int k = 0; k < LAGUERRE_STEPS; k++) {
        double x2 = x * x;
        double p = ((x2 - 0.5) * x - e3) * x + e4;
        double dp = (4.0 * x2 - 1.0) * x - e3;
        double disc = 3.0 * dp * dp - 4.0 * p * (12.0 * x2 - 1.0);
        disc = disc > 0.0 ? disc : 0.0;
        double denom = dp - sqrt(3.0 * disc) - 1e-300; /* |denom| >= |p'| */
        x -= 4.0 * p / denom;
    }
    return x;
}

/* The backward's gap guard eps in normalised units: (gap_eps_rel ||A||_F + 1e-30) / (mx f), where
 * ||A||_F = mx sqrt(f^2 + 4 t^2). */
static INLINE double guard_eps(double gap_eps_rel, double mx, double t, double f) {
    double tf = t / f;
    return gap_eps_rel * sqrt(1.0 + 4.0 * tf * tf) + 1e-30 / (mx * f);
}

/* A Newton step of the gap bound, max(num - m, 0) / (den + m) with the round-off margin m, 0 where
 * that denominator is not positive: where both are at round-off level (a triple smallest
 * eigenvalue) the bound stays 0. NaN stays NaN. */
static INLINE double safe_step(double num, double den) {
    double m = GAP_MARGIN_C * DBL_EPSILON;
    double n = num - m;
    n = n > 0.0 ? n : (n == n ? 0.0 : n);
    den += m;
    return den > 0.0 ? n / den : (den == den ? 0.0 : den);
}

/* One sample of the forward pass; see fast_eig.py steps 1-5. */
static INLINE void forward_one(const double a[10], double tol, double gap_eps_rel, double q[4], double *l1, uint8_t *flag) {
    sym4 S;
    double mx, t, f;
    int finite = normalise(a, &S, &mx, &t, &f);
    double e3, e4;
    charpoly(S, &e3, &e4);
    double lam = laguerre_min(e3, e4);

    /* first estimate: the adjugate column of S - lam I with the largest diagonal entry */
    sym4 M1 = S;
    M1.a00 -= lam; M1.a11 -= lam; M1.a22 -= lam; M1.a33 -= lam;
    sym4 B = adjugate(M1, minors(M1));
    int first01 = B.a00 >= B.a11, first23 = B.a22 >= B.a33;
    double da = first01 ? B.a00 : B.a11, db = first23 ? B.a22 : B.a33;
    int use_a = da >= db;
    double v[4];
    if (use_a) {
        v[0] = first01 ? B.a00 : B.a01; v[1] = first01 ? B.a01 : B.a11;
        v[2] = first01 ? B.a02 : B.a12; v[3] = first01 ? B.a03 : B.a13;
    } else {
        v[0] = first23 ? B.a02 : B.a03; v[1] = first23 ? B.a12 : B.a13;
        v[2] = first23 ? B.a22 : B.a23; v[3] = first23 ? B.a23 : B.a33;
    }
    normalize4(v);

    /* one Newton correction with the deflated matrix S - rho I + v v^T */
    double y[4], r[4];
    symvec(S, v, y);
    double rho1 = dot4(v, y);
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) r[k] = y[k] - rho1 * v[k];
    sym4 N = shift_deflate(S, rho1, v);
    minors4 mn = minors(N);
    double inv_det = 1.0 / det4(mn);
    double d[4];
    symvec(adjugate(N, mn), r, d);
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) q[k] = v[k] - d[k] * inv_det;
    normalize4(q);

    /* final Rayleigh quotient, residual, lower bound on the gap, error estimate */
    symvec(S, q, y);
    double rho = dot4(q, y);
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) r[k] = y[k] - rho * q[k];
    double res = sqrt(dot4(r, r));
    double rho2 = rho * rho;
    double k1 = (4.0 * rho2 - 1.0) * rho - e3, k2 = 6.0 * rho2 - 0.5, k3 = 4.0 * rho;
    double gap = safe_step(-k1, k2);
    double cub = ((gap + k3) * gap + k2) * gap + k1;
    double dcub = (3.0 * gap + 2.0 * k3) * gap + k2;
    gap += safe_step(-cub, dcub);
    int ok = (res + ROUND_C0 * DBL_EPSILON) <= tol * gap; /* false for NaN */
    ok &= (res <= DBL_MAX);
    /* where the backward's gap guard exceeds 1 in normalised units (norms below ~1e-30, huge shifts
     * with a large gap_eps_rel) it dominates every gap and its closed form would overflow: exact path */
    ok &= guard_eps(gap_eps_rel, mx, t, f) <= 1.0;

    double sign = q[3] < 0.0 ? -1.0 : 1.0;
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) q[k] *= sign;
    *l1 = (rho * f + t) * mx;
    *flag = finite ? (ok ? FLAG_OK : FLAG_FALLBACK) : FLAG_NONFINITE;
}

/* One sample of the backward pass: dL/dtheta for dL/dq = g (or none) and dL/dl1 = gl.
 * q is the forward's (sign-fixed) answer; see fast_eig.py "Backward". */
static INLINE void backward_one(const double a[10], const double qin[4], const double g[4], int has_g, double gl,
                                double gap_eps_rel, double out[10]) {
    sym4 S;
    double mx, t, f;
    normalise(a, &S, &mx, &t, &f);
    double q[4] = {qin[0], qin[1], qin[2], qin[3]};
    normalize4(q);
    double y[4], u[4];
    symvec(S, q, y);
    double rho = dot4(q, y);
    double eps = guard_eps(gap_eps_rel, mx, t, f);
    double qg = dot4(q, g);
    double pg[4];
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) pg[k] = g[k] - qg * q[k];
    /* u = (M' + eps^2 M'^{-1})^{-1} Pg, M' = S - rho I + q q^T */
    sym4 M = shift_deflate(S, rho, q);
    minors4 mm = minors(M);
    double kk = eps * eps / det4(mm);
    sym4 B = adjugate(M, mm);
    sym4 K = {M.a00 + kk * B.a00, M.a01 + kk * B.a01, M.a02 + kk * B.a02, M.a03 + kk * B.a03,
              M.a11 + kk * B.a11, M.a12 + kk * B.a12, M.a13 + kk * B.a13,
              M.a22 + kk * B.a22, M.a23 + kk * B.a23, M.a33 + kk * B.a33};
    minors4 mk = minors(K);
    double coef = -1.0 / (mx * f * det4(mk)); /* dL/dA = -sym(u q^T) in the input's units */
    coef = has_g ? coef : 0.0; /* no dL/dq: only the l1 term (and no 0 * inf) */
    symvec(adjugate(K, mk), pg, u);
    _Pragma("GCC unroll 16") for (int k = 0; k < 4; k++) u[k] *= coef;
    /* dL/dA = sym(u q^T) + gl q q^T; theta_ij fills A_ij and A_ji */
    out[0] = u[0] * q[0] + gl * q[0] * q[0];
    out[1] = u[0] * q[1] + u[1] * q[0] + 2.0 * gl * q[0] * q[1];
    out[2] = u[0] * q[2] + u[2] * q[0] + 2.0 * gl * q[0] * q[2];
    out[3] = u[0] * q[3] + u[3] * q[0] + 2.0 * gl * q[0] * q[3];
    out[4] = u[1] * q[1] + gl * q[1] * q[1];
    out[5] = u[1] * q[2] + u[2] * q[1] + 2.0 * gl * q[1] * q[2];
    out[6] = u[1] * q[3] + u[3] * q[1] + 2.0 * gl * q[1] * q[3];
    out[7] = u[2] * q[2] + gl * q[2] * q[2];
    out[8] = u[2] * q[3] + u[3] * q[2] + 2.0 * gl * q[2] * q[3];
    out[9] = u[3] * q[3] + gl * q[3] * q[3];
}

/* Drivers, double precision: theta (n, 10) row-major. Each block of BLOCK samples is transposed to
 * "structure of arrays" so that the compiler vectorises the per-sample code across its samples
 * (a plain loop: GCC vectorises it, "omp simd" on it defeats the vectoriser). The last, partial block
 * is padded with a well-conditioned matrix whose results are not written. */
static INLINE void load_block(const double *src, int64_t i0, int64_t m, int width, const double *pad,
                              double dst[][BLOCK]) {
    for (int j = 0; j < BLOCK; j++)
        for (int k = 0; k < width; k++) dst[k][j] = j < m ? src[(i0 + j) * width + k] : pad[k];
}

void rl_min_eig4_forward(const double *theta, double *q_out, double *l1_out, uint8_t *flag, int64_t n,
                         double tol, double gap_eps_rel, int threads) {
    int64_t nblocks = (n + BLOCK - 1) / BLOCK;
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int64_t b = 0; b < nblocks; b++) {
        int64_t i0 = b * BLOCK, m = n - i0 < BLOCK ? n - i0 : BLOCK;
        double a[10][BLOCK], q[4][BLOCK], l1[BLOCK];
        uint8_t fl[BLOCK];
        load_block(theta, i0, m, 10, PAD_THETA, a);
        for (int j = 0; j < BLOCK; j++) {
            double aj[10] = {a[0][j], a[1][j], a[2][j], a[3][j], a[4][j], a[5][j], a[6][j], a[7][j], a[8][j], a[9][j]};
            double qj[4];
            forward_one(aj, tol, gap_eps_rel, qj, &l1[j], &fl[j]);
            q[0][j] = qj[0]; q[1][j] = qj[1]; q[2][j] = qj[2]; q[3][j] = qj[3];
        }
        for (int64_t j = 0; j < m; j++) {
            for (int k = 0; k < 4; k++) q_out[(i0 + j) * 4 + k] = q[k][j];
            l1_out[i0 + j] = l1[j];
            flag[i0 + j] = fl[j];
        }
    }
}

/* grad (n, 10) = dL/dtheta for dL/dq = gq (n, 4; NULL: zero) and dL/dl1 = gl (n; NULL: zero), at the
 * forward's answers q (n, 4). */
void rl_min_eig4_backward(const double *theta, const double *q_in, const double *gq, const double *gl, double *grad,
                          int64_t n, double gap_eps_rel, int threads) {
    static const double pad_q[4] = {1.0, 0.0, 0.0, 0.0}, zeros[4] = {0.0, 0.0, 0.0, 0.0};
    int64_t nblocks = (n + BLOCK - 1) / BLOCK;
    int has_g = gq != 0;
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int64_t b = 0; b < nblocks; b++) {
        int64_t i0 = b * BLOCK, m = n - i0 < BLOCK ? n - i0 : BLOCK;
        double a[10][BLOCK], q[4][BLOCK], g[4][BLOCK], l[1][BLOCK], out[10][BLOCK];
        load_block(theta, i0, m, 10, PAD_THETA, a);
        load_block(q_in, i0, m, 4, pad_q, q);
        if (has_g) load_block(gq, i0, m, 4, zeros, g);
        else for (int j = 0; j < BLOCK; j++) g[0][j] = g[1][j] = g[2][j] = g[3][j] = 0.0;
        if (gl) load_block(gl, i0, m, 1, zeros, l);
        else for (int j = 0; j < BLOCK; j++) l[0][j] = 0.0;
        for (int j = 0; j < BLOCK; j++) {
            double aj[10] = {a[0][j], a[1][j], a[2][j], a[3][j], a[4][j], a[5][j], a[6][j], a[7][j], a[8][j], a[9][j]};
            double qj[4] = {q[0][j], q[1][j], q[2][j], q[3][j]}, gj[4] = {g[0][j], g[1][j], g[2][j], g[3][j]};
            double oj[10];
            backward_one(aj, qj, gj, has_g, l[0][j], gap_eps_rel, oj);
            for (int k = 0; k < 10; k++) out[k][j] = oj[k];
        }
        for (int64_t j = 0; j < m; j++)
            for (int k = 0; k < 10; k++) grad[(i0 + j) * 10 + k] = out[k][j];
    }
}
