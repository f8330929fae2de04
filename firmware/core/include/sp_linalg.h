/* sp_linalg.h - the small dense linear algebra of the ESKF: 3x3 helpers, a Gauss-Jordan
 * inverse with partial pivoting (numpy.linalg.inv is LU with partial pivoting too) and the
 * packed upper-triangle storage of the symmetric covariances kept in the history.
 *
 * Row-major; n x n matrices with a caller-given row stride (ld). No allocation: the caller
 * passes every work array.
 */
#ifndef SP_LINALG_H
#define SP_LINALG_H

#include "sp_status.h"

#if defined(__GNUC__) && !defined(SP_RESTRICT)
#define SP_RESTRICT __restrict__
#elif !defined(SP_RESTRICT)
#define SP_RESTRICT restrict
#endif

/* Before a loop with a small constant trip count: unrolled, so that its arrays live in
 * registers (GCC and Clang; elsewhere a plain loop). */
#if defined(__GNUC__)
#define SP_UNROLL _Pragma("GCC unroll 16")
#else
#define SP_UNROLL
#endif

/* SP_CDEF_BEGIN */
/* C = A * B (3x3). C must not alias A or B. */
void sp_mat3_mul(const double A[9], const double B[9], double C[9]);
/* out = A * v, out = A^T * v (3x3). out must not alias v. */
void sp_mat3_vec(const double A[9], const double v[3], double out[3]);
void sp_mat3t_vec(const double A[9], const double v[3], double out[3]);
/* out = a x b (out may alias neither). */
void sp_cross3(const double a[3], const double b[3], double out[3]);
/* Cross-product matrix [v]x (row-major 3x3). */
void sp_skew3(const double v[3], double S[9]);
/* Ainv = A^-1 for an n x n matrix (row stride n, n <= 8); A is overwritten. SP_E_NUMERIC
 * for a singular or non-finite matrix (Ainv then undefined). */
sp_status_t sp_inv_gauss_jordan(double *A, double *Ainv, int n);
/* Upper triangle (row by row, n(n+1)/2 values) of an n x n matrix with row stride ld. */
void sp_sym_pack(const double *P, int n, int ld, double *packed);
/* Full symmetric n x n matrix (row stride ld) from its packed upper triangle. */
void sp_sym_unpack(const double *packed, int n, int ld, double *P);
/* SP_CDEF_END */

/* y[0..n) += sum over r < nr of coef[r] * rows[r][0..n), the terms added one after another in
 * r order: per element exactly the rounding of a dot product accumulated in that order, but
 * running along contiguous rows (four at a time). y must not overlap any row. */
void sp_add_scaled_rows(double *SP_RESTRICT y, int n, int nr, const double *coef,
                        const double *const *rows);

/* The same sum starting from +0.0 instead of y (as zeroing y first): y = sum_r coef[r] rows[r]. */
void sp_set_scaled_rows(double *SP_RESTRICT y, int n, int nr, const double *coef,
                        const double *const *rows);

/* Rows 0..nrows-1 of the full symmetric n x n matrix (row stride ld) from its packed upper
 * triangle: only the rows a caller needs (nrows = n: the whole matrix). */
void sp_sym_unpack_rows(const double *packed, int n, int nrows, int ld, double *P);

/* Packed upper triangle of P minus A^T B, in place, for A and B of m <= SP_SYM_PROD_MAX_M rows
 * of n (row stride ld), formed on j >= i only (with A = B: a rank-m symmetric downdate). Per
 * element the m products are subtracted one after another in row order. */
#define SP_SYM_PROD_MAX_M 8
void sp_sym_sub_prod(double *packed, int n, int m, const double *A, const double *B, int ld);

/* The leading nb x nb block of the full symmetric n x n matrix (row stride ld) from its packed
 * upper triangle (n's packed rows, only their first nb - i columns read). */
void sp_sym_unpack_lead(const double *packed, int n, int nb, int ld, double *P);

/* The strapdown transition of the ESKF's first 15 error states (theta, p, v, bg, ba), by its
 * nonzero 3 x 3 blocks (the remaining states are constant, their rows of Phi the identity):
 *   theta: I at theta, th_bg at bg
 *   p:     dt/2 v_th at theta, I at p, dt I at v, dt/2 th_bg at ba
 *   v:     v_th at theta, I at v, v_bg at bg, th_bg at ba
 * with th_bg = -dt Rm, v_th = -dt [f]x (zero diagonal), v_bg = dt^2/2 [f]x Rm. */
typedef struct {
    double th_bg[9];
    double v_th[9];
    double v_bg[9];
    double dt;
    double hdt;  /* dt/2 */
} sp_phi_t;

/* out[i][j] = sum over k < 15 of Phi[i][k] in[k][j] for the 9 rows i of theta, p, v and the
 * columns j0 <= j < j1 (in[k], out[i] point so that [j] is column j; out may alias no in row).
 * 51 products per column: u = v_th x_theta + th_bg x_ba is shared by the p and v rows (the p
 * rows' theta and ba blocks are dt/2 times the v rows'). Per element the same operations in the
 * same order on every target and SIMD width. */
void sp_phi_rows(double *const *out, const double *const *in, int j0, int j1,
                 const sp_phi_t *phi);

/* Three rows of n (no two overlapping) replaced by G times them, column by column:
 * r_i[j] <- G[i][0] r0[j] + G[i][1] r1[j] + G[i][2] r2[j] (G row-major 3 x 3), in place. */
void sp_mix3_rows(double *r0, double *r1, double *r2, int n, const double G[9]);

/* Lower Cholesky factor of a symmetric positive definite m x m matrix (m <= 8, row stride m,
 * lower triangle read): S = L L^T, L's upper triangle zeroed, inv_diag[i] = 1 / L[i][i].
 * SP_E_NUMERIC when a pivot is not positive and finite (S not positive definite). */
sp_status_t sp_cholesky(const double *S, int m, double *L, double *inv_diag);

#endif /* SP_LINALG_H */
