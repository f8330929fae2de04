/* sp_linalg.c - small dense linear algebra of the ESKF (see sp_linalg.h). */
#include "sp_linalg.h"

#include <math.h>

#if defined(__SSE2__) && !defined(SP_NO_SIMD)
#include <emmintrin.h>
#define SP_HAVE_SSE2 1
#endif
/* GCC/Clang on x86-64: an AVX variant of sp_add_scaled_rows, chosen at run time from the CPU's
 * feature bits (the binding is built for the baseline x86-64, which has SSE2 only). */
#if defined(SP_HAVE_SSE2) && defined(__x86_64__) && defined(__GNUC__) && !defined(SP_NO_AVX)
#include <immintrin.h>
#define SP_HAVE_AVX 1
#endif

void sp_mat3_mul(const double A[9], const double B[9], double C[9])
{
    int i, j;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

void sp_mat3_vec(const double A[9], const double v[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2];
}

void sp_mat3t_vec(const double A[9], const double v[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = A[i] * v[0] + A[3 + i] * v[1] + A[6 + i] * v[2];
}

void sp_cross3(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

void sp_skew3(const double v[3], double S[9])
{
    S[0] = 0.0;   S[1] = -v[2]; S[2] = v[1];
    S[3] = v[2];  S[4] = 0.0;   S[5] = -v[0];
    S[6] = -v[1]; S[7] = v[0];  S[8] = 0.0;
}

sp_status_t sp_inv_gauss_jordan(double *A, double *Ainv, int n)
{
    int i, j, c, p;
    if (n < 1 || n > 8) return SP_E_ARG;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) Ainv[i * n + j] = i == j ? 1.0 : 0.0;
    for (c = 0; c < n; c++) {
        double best = fabs(A[c * n + c]), piv;
        p = c;
        for (i = c + 1; i < n; i++)
            if (fabs(A[i * n + c]) > best) {
                best = fabs(A[i * n + c]);
                p = i;
            }
        if (!(best > 0.0) || !isfinite(best)) return SP_E_NUMERIC;
        if (p != c)
            for (j = 0; j < n; j++) {
                double t = A[c * n + j];
                A[c * n + j] = A[p * n + j];
                A[p * n + j] = t;
                t = Ainv[c * n + j];
                Ainv[c * n + j] = Ainv[p * n + j];
                Ainv[p * n + j] = t;
            }
        piv = A[c * n + c];
        for (j = 0; j < n; j++) {
            A[c * n + j] /= piv;
            Ainv[c * n + j] /= piv;
        }
        for (i = 0; i < n; i++) {
            double f;
            if (i == c) continue;
            f = A[i * n + c];
            if (f == 0.0) continue;
            for (j = 0; j < n; j++) {
                A[i * n + j] -= f * A[c * n + j];
                Ainv[i * n + j] -= f * Ainv[c * n + j];
            }
        }
    }
    for (i = 0; i < n * n; i++)
        if (!isfinite(Ainv[i])) return SP_E_NUMERIC;
    return SP_OK;
}

sp_status_t sp_cholesky(const double *S, int m, double *L, double *inv_diag)
{
    int i, j, k;
    if (m < 1 || m > 8) return SP_E_ARG;
    for (j = 0; j < m; j++) {
        double d = S[j * m + j];
        for (k = 0; k < j; k++) d -= L[j * m + k] * L[j * m + k];
        if (!(d > 0.0) || !isfinite(d)) return SP_E_NUMERIC;
        L[j * m + j] = sqrt(d);
        inv_diag[j] = 1.0 / L[j * m + j];
        for (i = j + 1; i < m; i++) {
            double e = S[i * m + j];
            for (k = 0; k < j; k++) e -= L[i * m + k] * L[j * m + k];
            L[i * m + j] = e * inv_diag[j];
            L[j * m + i] = 0.0;
        }
    }
    return SP_OK;
}

void sp_sym_pack(const double *P, int n, int ld, double *packed)
{
    int i, j, k = 0;
    for (i = 0; i < n; i++)
        for (j = i; j < n; j++) packed[k++] = P[i * ld + j];
}

/* Rows 0..nrows-1 and columns 0..ncols-1 (ncols >= nrows) of the full symmetric matrix from the
 * packed upper triangle of an n x n one: packed row i gives row i from the diagonal on and
 * column i of the rows below. Copies only: bit-exact. */
static void unpack_part(const double *packed, int n, int nrows, int ncols, int ld, double *P)
{
    int i, j;
    for (i = 0; i < nrows; i++) {
        double *SP_RESTRICT row = P + i * ld + i, *SP_RESTRICT col = row + ld;
        const int len = ncols - i, lcol = nrows - i; /* column i is needed in rows < nrows */
        row[0] = packed[0];
        j = 1;
#ifdef SP_HAVE_SSE2
        for (; j + 4 <= lcol; j += 4, col += 4 * ld) {
            const __m128d v0 = _mm_loadu_pd(packed + j), v1 = _mm_loadu_pd(packed + j + 2);
            _mm_storeu_pd(row + j, v0);
            _mm_storeu_pd(row + j + 2, v1);
            _mm_storel_pd(col, v0);
            _mm_storeh_pd(col + ld, v0);
            _mm_storel_pd(col + 2 * ld, v1);
            _mm_storeh_pd(col + 3 * ld, v1);
        }
#endif
        for (; j < lcol; j++, col += ld) {
            const double v = packed[j];
            row[j] = v;
            *col = v;
        }
#ifdef SP_HAVE_SSE2
        for (; j + 2 <= len; j += 2) _mm_storeu_pd(row + j, _mm_loadu_pd(packed + j));
#endif
        for (; j < len; j++) row[j] = packed[j];
        packed += n - i;
    }
}

void sp_sym_unpack(const double *packed, int n, int ld, double *P)
{
    unpack_part(packed, n, n, n, ld, P);
}

void sp_sym_unpack_rows(const double *packed, int n, int nrows, int ld, double *P)
{
    unpack_part(packed, n, nrows, n, ld, P);
}

void sp_sym_unpack_lead(const double *packed, int n, int nb, int ld, double *P)
{
    unpack_part(packed, n, nb, nb, ld, P);
}

/* sp_phi_rows on one chunk of columns at j (type T: a vector of doubles or a double; LD/ST its
 * unaligned load and store, BC a broadcast). x[k] = in[k][j..]; row r of theta, p, v each. */
#define SP_PHI_ROW(T, ST, BC, r, a, b)                                                     \
    do {                                                                                   \
        const double *g_ = phi->th_bg + 3 * (r), *s_ = phi->v_th + 3 * (r);                 \
        const double *q_ = phi->v_bg + 3 * (r);                                            \
        const T u_ = BC(s_[a]) * x[a] + BC(s_[b]) * x[b] + BC(g_[0]) * x[12]              \
                     + BC(g_[1]) * x[13] + BC(g_[2]) * x[14];                              \
        ST(out[r] + j, x[r] + BC(g_[0]) * x[9] + BC(g_[1]) * x[10] + BC(g_[2]) * x[11]);   \
        ST(out[6 + (r)] + j, x[6 + (r)] + u_ + BC(q_[0]) * x[9] + BC(q_[1]) * x[10]        \
                                 + BC(q_[2]) * x[11]);                                     \
        ST(out[3 + (r)] + j, x[3 + (r)] + BC(phi->dt) * x[6 + (r)] + BC(phi->hdt) * u_);   \
    } while (0)
#define SP_PHI_CHUNK(T, LD, ST, BC)                                                        \
    do {                                                                                   \
        T x[15];                                                                           \
        int k_;                                                                            \
        SP_UNROLL for (k_ = 0; k_ < 15; k_++) x[k_] = LD(in[k_] + j);                      \
        SP_PHI_ROW(T, ST, BC, 0, 1, 2);                                                    \
        SP_PHI_ROW(T, ST, BC, 1, 0, 2);                                                    \
        SP_PHI_ROW(T, ST, BC, 2, 0, 1);                                                    \
    } while (0)
#define SP_LD1(p) (*(p))
#define SP_ST1(p, v) (*(p) = (v))
#define SP_BC1(s) (s)
#ifdef SP_HAVE_SSE2
/* GCC/Clang vector extensions: elementwise IEEE-754 operations on unaligned doubles */
typedef double sp_v4d __attribute__((vector_size(32), aligned(8), may_alias));
typedef double sp_v2d __attribute__((vector_size(16), aligned(8), may_alias));
#define SP_LD4(p) (*(const sp_v4d *)(const void *)(p))
#define SP_ST4(p, v) (*(sp_v4d *)(void *)(p) = (v))
#define SP_BC4(s) ((sp_v4d){(s), (s), (s), (s)})
#define SP_LD2(p) (*(const sp_v2d *)(const void *)(p))
#define SP_ST2(p, v) (*(sp_v2d *)(void *)(p) = (v))
#define SP_BC2(s) ((sp_v2d){(s), (s)})
#define SP_PHI_BODY                                                                        \
    int j = j0;                                                                            \
    for (; j + 4 <= j1; j += 4) SP_PHI_CHUNK(sp_v4d, SP_LD4, SP_ST4, SP_BC4);              \
    for (; j + 2 <= j1; j += 2) SP_PHI_CHUNK(sp_v2d, SP_LD2, SP_ST2, SP_BC2);              \
    for (; j < j1; j++) SP_PHI_CHUNK(double, SP_LD1, SP_ST1, SP_BC1)
#else
#define SP_PHI_BODY                                                                        \
    int j = j0;                                                                            \
    for (; j < j1; j++) SP_PHI_CHUNK(double, SP_LD1, SP_ST1, SP_BC1)
#endif

/* restrict: the stores into the out rows touch neither phi nor the pointer arrays */
#ifdef SP_HAVE_AVX
__attribute__((target("avx"))) static void phi_rows_avx(double *const *SP_RESTRICT out,
                                                        const double *const *SP_RESTRICT in,
                                                        int j0, int j1,
                                                        const sp_phi_t *SP_RESTRICT phi)
{
    SP_PHI_BODY;
}
#endif

static void phi_rows_base(double *const *SP_RESTRICT out, const double *const *SP_RESTRICT in,
                          int j0, int j1, const sp_phi_t *SP_RESTRICT phi)
{
    SP_PHI_BODY;
}

void sp_phi_rows(double *const *out, const double *const *in, int j0, int j1,
                 const sp_phi_t *phi)
{
#ifdef SP_HAVE_AVX
    if (__builtin_cpu_supports("avx")) {
        phi_rows_avx(out, in, j0, j1, phi);
        return;
    }
#endif
    phi_rows_base(out, in, j0, j1, phi);
}

/* The row-sum kernels: y[0..n) (+)= sum over r < nr of coef[r] * rows[r][0..n), the terms added
 * one after another in r order, in groups of 4, then 2, then 1 rows per pass over y. With init
 * the first group starts from +0.0 instead of y (what zeroing y first would give). Every variant
 * does, per element, the same IEEE-754 multiplies and adds in the same order, so all give
 * bit-identical results. The group functions are inlined with a constant init. */
#define SP_INLINE static inline __attribute__((always_inline))
#ifdef SP_HAVE_AVX
/* Four elements per instruction (AVX without FMA: each lane does the same multiply and add, in
 * the same order, as the scalar code). */
#define SP_AVX __attribute__((target("avx")))
SP_INLINE SP_AVX void avx_group4(double *SP_RESTRICT y, int n, const double *coef,
                                 const double *const *rows, const int init)
{
    const double c0 = coef[0], c1 = coef[1], c2 = coef[2], c3 = coef[3];
    const double *SP_RESTRICT r0 = rows[0], *SP_RESTRICT r1 = rows[1];
    const double *SP_RESTRICT r2 = rows[2], *SP_RESTRICT r3 = rows[3];
    const __m256d v0 = _mm256_set1_pd(c0), v1 = _mm256_set1_pd(c1);
    const __m256d v2 = _mm256_set1_pd(c2), v3 = _mm256_set1_pd(c3);
    int j;
    for (j = 0; j + 4 <= n; j += 4) {
        __m256d acc = init ? _mm256_setzero_pd() : _mm256_loadu_pd(y + j);
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v0, _mm256_loadu_pd(r0 + j)));
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v1, _mm256_loadu_pd(r1 + j)));
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v2, _mm256_loadu_pd(r2 + j)));
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v3, _mm256_loadu_pd(r3 + j)));
        _mm256_storeu_pd(y + j, acc);
    }
    if (j + 2 <= n) {
        __m128d acc = init ? _mm_setzero_pd() : _mm_loadu_pd(y + j);
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v0), _mm_loadu_pd(r0 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v1), _mm_loadu_pd(r1 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v2), _mm_loadu_pd(r2 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v3), _mm_loadu_pd(r3 + j)));
        _mm_storeu_pd(y + j, acc);
        j += 2;
    }
    if (j < n)
        y[j] = ((((init ? 0.0 : y[j]) + c0 * r0[j]) + c1 * r1[j]) + c2 * r2[j]) + c3 * r3[j];
}

SP_INLINE SP_AVX void avx_group2(double *SP_RESTRICT y, int n, const double *coef,
                                 const double *const *rows, const int init)
{
    const double c0 = coef[0], c1 = coef[1];
    const double *SP_RESTRICT r0 = rows[0], *SP_RESTRICT r1 = rows[1];
    const __m256d v0 = _mm256_set1_pd(c0), v1 = _mm256_set1_pd(c1);
    int j;
    for (j = 0; j + 4 <= n; j += 4) {
        __m256d acc = init ? _mm256_setzero_pd() : _mm256_loadu_pd(y + j);
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v0, _mm256_loadu_pd(r0 + j)));
        acc = _mm256_add_pd(acc, _mm256_mul_pd(v1, _mm256_loadu_pd(r1 + j)));
        _mm256_storeu_pd(y + j, acc);
    }
    if (j + 2 <= n) {
        __m128d acc = init ? _mm_setzero_pd() : _mm_loadu_pd(y + j);
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v0), _mm_loadu_pd(r0 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(_mm256_castpd256_pd128(v1), _mm_loadu_pd(r1 + j)));
        _mm_storeu_pd(y + j, acc);
        j += 2;
    }
    if (j < n) y[j] = ((init ? 0.0 : y[j]) + c0 * r0[j]) + c1 * r1[j];
}

SP_INLINE SP_AVX void avx_group1(double *SP_RESTRICT y, int n, double c0,
                                 const double *SP_RESTRICT r0, const int init)
{
    const __m256d v0 = _mm256_set1_pd(c0);
    int j;
    for (j = 0; j + 4 <= n; j += 4)
        _mm256_storeu_pd(y + j, _mm256_add_pd(init ? _mm256_setzero_pd() : _mm256_loadu_pd(y + j),
                                              _mm256_mul_pd(v0, _mm256_loadu_pd(r0 + j))));
    if (j + 2 <= n) {
        _mm_storeu_pd(y + j, _mm_add_pd(init ? _mm_setzero_pd() : _mm_loadu_pd(y + j),
                                        _mm_mul_pd(_mm256_castpd256_pd128(v0),
                                                   _mm_loadu_pd(r0 + j))));
        j += 2;
    }
    if (j < n) y[j] = (init ? 0.0 : y[j]) + c0 * r0[j];
}

static SP_AVX void rows_avx(double *SP_RESTRICT y, int n, int nr, const double *coef,
                            const double *const *rows, int init)
{
    int r = 0;
    if (init) { /* the first group, from zero */
        if (nr >= 4) {
            avx_group4(y, n, coef, rows, 1);
            r = 4;
        } else if (nr >= 2) {
            avx_group2(y, n, coef, rows, 1);
            r = 2;
        } else if (nr == 1) {
            avx_group1(y, n, coef[0], rows[0], 1);
            r = 1;
        } else {
            int j;
            for (j = 0; j < n; j++) y[j] = 0.0;
        }
    }
    for (; r + 4 <= nr; r += 4) avx_group4(y, n, coef + r, rows + r, 0);
    for (; r + 2 <= nr; r += 2) avx_group2(y, n, coef + r, rows + r, 0);
    for (; r < nr; r++) avx_group1(y, n, coef[r], rows[r], 0);
}
#endif

/* The SSE2 path (every x86-64 has it) computes two elements per instruction; other targets (the
 * Cortex-M7 has a scalar FPU) use the scalar loops. */
SP_INLINE void group4(double *SP_RESTRICT y, int n, const double *coef,
                      const double *const *rows, const int init)
{
    const double c0 = coef[0], c1 = coef[1], c2 = coef[2], c3 = coef[3];
    const double *SP_RESTRICT r0 = rows[0], *SP_RESTRICT r1 = rows[1];
    const double *SP_RESTRICT r2 = rows[2], *SP_RESTRICT r3 = rows[3];
    int j = 0;
#ifdef SP_HAVE_SSE2
    const __m128d v0 = _mm_set1_pd(c0), v1 = _mm_set1_pd(c1);
    const __m128d v2 = _mm_set1_pd(c2), v3 = _mm_set1_pd(c3);
    for (; j + 2 <= n; j += 2) {
        __m128d acc = init ? _mm_setzero_pd() : _mm_loadu_pd(y + j);
        acc = _mm_add_pd(acc, _mm_mul_pd(v0, _mm_loadu_pd(r0 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(v1, _mm_loadu_pd(r1 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(v2, _mm_loadu_pd(r2 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(v3, _mm_loadu_pd(r3 + j)));
        _mm_storeu_pd(y + j, acc);
    }
#endif
    for (; j < n; j++)
        y[j] = ((((init ? 0.0 : y[j]) + c0 * r0[j]) + c1 * r1[j]) + c2 * r2[j]) + c3 * r3[j];
}

SP_INLINE void group2(double *SP_RESTRICT y, int n, const double *coef,
                      const double *const *rows, const int init)
{
    const double c0 = coef[0], c1 = coef[1];
    const double *SP_RESTRICT r0 = rows[0], *SP_RESTRICT r1 = rows[1];
    int j = 0;
#ifdef SP_HAVE_SSE2
    const __m128d v0 = _mm_set1_pd(c0), v1 = _mm_set1_pd(c1);
    for (; j + 2 <= n; j += 2) {
        __m128d acc = init ? _mm_setzero_pd() : _mm_loadu_pd(y + j);
        acc = _mm_add_pd(acc, _mm_mul_pd(v0, _mm_loadu_pd(r0 + j)));
        acc = _mm_add_pd(acc, _mm_mul_pd(v1, _mm_loadu_pd(r1 + j)));
        _mm_storeu_pd(y + j, acc);
    }
#endif
    for (; j < n; j++) y[j] = ((init ? 0.0 : y[j]) + c0 * r0[j]) + c1 * r1[j];
}

SP_INLINE void group1(double *SP_RESTRICT y, int n, double c0, const double *SP_RESTRICT r0,
                      const int init)
{
    int j = 0;
#ifdef SP_HAVE_SSE2
    const __m128d v0 = _mm_set1_pd(c0);
    for (; j + 2 <= n; j += 2)
        _mm_storeu_pd(y + j, _mm_add_pd(init ? _mm_setzero_pd() : _mm_loadu_pd(y + j),
                                        _mm_mul_pd(v0, _mm_loadu_pd(r0 + j))));
#endif
    for (; j < n; j++) y[j] = (init ? 0.0 : y[j]) + c0 * r0[j];
}

static void rows_kernel(double *SP_RESTRICT y, int n, int nr, const double *coef,
                        const double *const *rows, int init)
{
    int r = 0;
#ifdef SP_HAVE_AVX
    if (__builtin_cpu_supports("avx")) {
        rows_avx(y, n, nr, coef, rows, init);
        return;
    }
#endif
    if (init) { /* the first group, from zero */
        if (nr >= 4) {
            group4(y, n, coef, rows, 1);
            r = 4;
        } else if (nr >= 2) {
            group2(y, n, coef, rows, 1);
            r = 2;
        } else if (nr == 1) {
            group1(y, n, coef[0], rows[0], 1);
            r = 1;
        } else {
            int j;
            for (j = 0; j < n; j++) y[j] = 0.0;
        }
    }
    for (; r + 4 <= nr; r += 4) group4(y, n, coef + r, rows + r, 0);
    for (; r + 2 <= nr; r += 2) group2(y, n, coef + r, rows + r, 0);
    for (; r < nr; r++) group1(y, n, coef[r], rows[r], 0);
}

void sp_add_scaled_rows(double *SP_RESTRICT y, int n, int nr, const double *coef,
                        const double *const *rows)
{
    rows_kernel(y, n, nr, coef, rows, 0);
}

void sp_set_scaled_rows(double *SP_RESTRICT y, int n, int nr, const double *coef,
                        const double *const *rows)
{
    rows_kernel(y, n, nr, coef, rows, 1);
}

/* sp_sym_sub_prod: per packed row i, y[j] = P[i][j] - sum_a A[a][i] B[a][j] for j >= i, the m
 * products subtracted in row order (x - a b is x + (-a) b exactly: rows_kernel's rounding, bit
 * for bit), in chunks of one type T (see sp_phi_rows) and then one element at a time; M: the
 * number of rows, a constant where the caller can make it one (U: SP_UNROLL then). */
#define SP_SUB_LOOP(T, W, LD, ST, BC, M, U)                                                \
    for (; j + (W) <= len; j += (W)) {                                                     \
        T acc_ = LD(y + j);                                                                \
        int a_;                                                                            \
        U for (a_ = 0; a_ < (M); a_++) acc_ = acc_ - BC(A[a_ * ld + i]) * LD(b + a_ * ld + j); \
        ST(y + j, acc_);                                                                   \
    }
#ifdef SP_HAVE_SSE2
#define SP_SUB_ROW(M, U)                                                                   \
    do {                                                                                   \
        SP_SUB_LOOP(sp_v4d, 4, SP_LD4, SP_ST4, SP_BC4, M, U)                               \
        SP_SUB_LOOP(double, 1, SP_LD1, SP_ST1, SP_BC1, M, U)                               \
    } while (0)
#else
#define SP_SUB_ROW(M, U)                                                                   \
    do {                                                                                   \
        SP_SUB_LOOP(double, 1, SP_LD1, SP_ST1, SP_BC1, M, U)                               \
    } while (0)
#endif
#define SP_SUB_BODY                                                                        \
    int i;                                                                                 \
    for (i = 0; i < n; i++) {                                                              \
        double *SP_RESTRICT y = packed;                                                    \
        const double *SP_RESTRICT b = B + i;                                               \
        const int len = n - i;                                                             \
        int j = 0;                                                                         \
        switch (m) { /* the measurement sizes of the ESKF, unrolled */                     \
        case 1: SP_SUB_ROW(1, SP_UNROLL); break;                                           \
        case 2: SP_SUB_ROW(2, SP_UNROLL); break;                                           \
        case 3: SP_SUB_ROW(3, SP_UNROLL); break;                                           \
        case 6: SP_SUB_ROW(6, SP_UNROLL); break;                                           \
        default: SP_SUB_ROW(m, ); break;                                                   \
        }                                                                                  \
        packed += len;                                                                     \
    }

#ifdef SP_HAVE_AVX
__attribute__((target("avx"))) static void sub_prod_avx(double *SP_RESTRICT packed, int n,
                                                        int m, const double *SP_RESTRICT A,
                                                        const double *SP_RESTRICT B, int ld)
{
    SP_SUB_BODY
}
#endif

static void sub_prod_base(double *SP_RESTRICT packed, int n, int m, const double *SP_RESTRICT A,
                          const double *SP_RESTRICT B, int ld)
{
    SP_SUB_BODY
}

void sp_sym_sub_prod(double *packed, int n, int m, const double *A, const double *B, int ld)
{
    if (m < 0 || m > SP_SYM_PROD_MAX_M) return;
#ifdef SP_HAVE_AVX
    if (__builtin_cpu_supports("avx")) {
        sub_prod_avx(packed, n, m, A, B, ld);
        return;
    }
#endif
    sub_prod_base(packed, n, m, A, B, ld);
}

/* sp_mix3_rows: (r0, r1, r2)[j] <- G (r0, r1, r2)[j], column by column in place (each column is
 * read whole before it is written), in chunks of one type T (see sp_phi_rows). */
#define SP_MIX3_LOOP(T, W, LD, ST, BC)                                                     \
    for (; j + (W) <= n; j += (W)) {                                                       \
        const T x0 = LD(r0 + j), x1 = LD(r1 + j), x2 = LD(r2 + j);                         \
        ST(r0 + j, BC(G[0]) * x0 + BC(G[1]) * x1 + BC(G[2]) * x2);                         \
        ST(r1 + j, BC(G[3]) * x0 + BC(G[4]) * x1 + BC(G[5]) * x2);                         \
        ST(r2 + j, BC(G[6]) * x0 + BC(G[7]) * x1 + BC(G[8]) * x2);                         \
    }
#ifdef SP_HAVE_SSE2
#define SP_MIX3_BODY                                                                       \
    int j = 0;                                                                             \
    SP_MIX3_LOOP(sp_v4d, 4, SP_LD4, SP_ST4, SP_BC4)                                        \
    SP_MIX3_LOOP(double, 1, SP_LD1, SP_ST1, SP_BC1)
#else
#define SP_MIX3_BODY                                                                       \
    int j = 0;                                                                             \
    SP_MIX3_LOOP(double, 1, SP_LD1, SP_ST1, SP_BC1)
#endif

#ifdef SP_HAVE_AVX
__attribute__((target("avx"))) static void mix3_avx(double *SP_RESTRICT r0,
                                                    double *SP_RESTRICT r1,
                                                    double *SP_RESTRICT r2, int n,
                                                    const double *SP_RESTRICT G)
{
    SP_MIX3_BODY
}
#endif

static void mix3_base(double *SP_RESTRICT r0, double *SP_RESTRICT r1, double *SP_RESTRICT r2,
                      int n, const double *SP_RESTRICT G)
{
    SP_MIX3_BODY
}

void sp_mix3_rows(double *r0, double *r1, double *r2, int n, const double G[9])
{
#ifdef SP_HAVE_AVX
    if (__builtin_cpu_supports("avx")) {
        mix3_avx(r0, r1, r2, n, G);
        return;
    }
#endif
    mix3_base(r0, r1, r2, n, G);
}
