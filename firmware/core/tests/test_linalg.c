/* test_linalg.c - the ESKF's small linear algebra: 3x3 helpers, the Gauss-Jordan inverse
 * (including a pivot swap and a singular matrix), the Cholesky factor the Kalman update
 * solves with, the row kernel of the covariance products and the packed symmetric storage. */
#include <math.h>

#include "sp_linalg.h"
#include "sp_test.h"

SP_TEST(test_cross_skew_and_products_agree)
{
    const double a[3] = {1.0, -2.0, 0.5}, b[3] = {0.3, 4.0, -1.0};
    double c[3], S[9], Sb[3], St[3];
    int i;
    sp_cross3(a, b, c);
    sp_skew3(a, S);
    sp_mat3_vec(S, b, Sb);
    for (i = 0; i < 3; i++) SP_CHECK_NEAR(c[i], Sb[i], 1e-15);
    sp_mat3t_vec(S, b, St); /* [a]x^T b = -a x b */
    for (i = 0; i < 3; i++) SP_CHECK_NEAR(St[i], -c[i], 1e-15);
    SP_CHECK_NEAR(c[0], -2.0 * -1.0 - 0.5 * 4.0, 0.0);
}

SP_TEST(test_inverse_of_spd_and_pivoting_matrices)
{
    double A[36], M[36], Ainv[36];
    int n = 6, i, j, k;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) M[i * n + j] = A[i * n + j] = 1.0 / (1.0 + i + j) + (i == j ? 1.0 : 0.0);
    A[0] = M[0] = 0.0; /* forces a row swap on the first column */
    SP_CHECK_INT(sp_inv_gauss_jordan(A, Ainv, n), SP_OK);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (k = 0; k < n; k++) acc += M[i * n + k] * Ainv[k * n + j];
            SP_CHECK_NEAR(acc, i == j ? 1.0 : 0.0, 1e-13);
        }
}

SP_TEST(test_singular_matrix_is_a_numeric_error)
{
    double A[4] = {1.0, 2.0, 2.0, 4.0}, Ainv[4];
    double B[4] = {1.0, NAN, 0.0, 1.0};
    SP_CHECK_INT(sp_inv_gauss_jordan(A, Ainv, 2), SP_E_NUMERIC);
    SP_CHECK_INT(sp_inv_gauss_jordan(B, Ainv, 2), SP_E_NUMERIC);
    SP_CHECK_INT(sp_inv_gauss_jordan(B, Ainv, 9), SP_E_ARG);
}

SP_TEST(test_cholesky_reproduces_spd_and_rejects_the_rest)
{
    double S[36], L[36], inv_d[6];
    double bad[4] = {1.0, 2.0, 2.0, 1.0}, nan_m[4] = {NAN, 0.0, 0.0, 1.0};
    int n = 6, i, j, k;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) S[i * n + j] = 1.0 / (1.0 + i + j) + (i == j ? 1e-3 : 0.0);
    SP_CHECK_INT(sp_cholesky(S, n, L, inv_d), SP_OK);
    for (i = 0; i < n; i++) {
        SP_CHECK(L[i * n + i] > 0.0);
        SP_CHECK_NEAR(inv_d[i] * L[i * n + i], 1.0, 1e-15);
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            if (j > i) SP_CHECK_NEAR(L[i * n + j], 0.0, 0.0);
            for (k = 0; k < n; k++) acc += L[i * n + k] * L[j * n + k];
            SP_CHECK_NEAR(acc, S[i * n + j], 1e-15);
        }
    }
    SP_CHECK_INT(sp_cholesky(bad, 2, L, inv_d), SP_E_NUMERIC); /* indefinite */
    SP_CHECK_INT(sp_cholesky(nan_m, 2, L, inv_d), SP_E_NUMERIC);
    SP_CHECK_INT(sp_cholesky(S, 9, L, inv_d), SP_E_ARG);
}

SP_TEST(test_add_scaled_rows_is_the_sequential_sum_bit_for_bit)
{
    static double rows_m[12][19], y[19], ref[19];
    double coef[12];
    const double *rows[12];
    unsigned s = 12345u;
    int n, nr, r, j;
    for (r = 0; r < 12; r++) {
        for (j = 0; j < 19; j++) {
            s = s * 1103515245u + 12345u;
            rows_m[r][j] = ((double)(s >> 8) / 16777216.0 - 0.5) * (1.0 + r);
        }
        coef[r] = 0.37 * r - 1.3;
        rows[r] = rows_m[r];
    }
    for (n = 1; n <= 19; n++) /* every SIMD width and tail (whichever path this CPU takes) */
        for (nr = 0; nr <= 12; nr++) {
            for (j = 0; j < n; j++) {
                y[j] = ref[j] = 0.1 * j - 0.7;
                for (r = 0; r < nr; r++) ref[j] = ref[j] + coef[r] * rows_m[r][j];
            }
            sp_add_scaled_rows(y, n, nr, coef, rows);
            SP_CHECK_BYTES(y, ref, (size_t)n * sizeof(double));
        }
}

SP_TEST(test_set_scaled_rows_is_the_sum_from_zero_bit_for_bit)
{
    static double rows_m[12][19], y[19], ref[19];
    double coef[12];
    const double *rows[12];
    unsigned s = 777u;
    int n, nr, r, j;
    for (r = 0; r < 12; r++) {
        for (j = 0; j < 19; j++) {
            s = s * 1103515245u + 12345u;
            rows_m[r][j] = ((double)(s >> 8) / 16777216.0 - 0.5) * (1.0 + r);
        }
        coef[r] = 1.1 - 0.29 * r;
        rows[r] = rows_m[r];
    }
    for (n = 1; n <= 19; n++)
        for (nr = 0; nr <= 12; nr++) {
            for (j = 0; j < n; j++) {
                y[j] = 1e300; /* overwritten, never read */
                ref[j] = 0.0;
                for (r = 0; r < nr; r++) ref[j] = ref[j] + coef[r] * rows_m[r][j];
            }
            sp_set_scaled_rows(y, n, nr, coef, rows);
            SP_CHECK_BYTES(y, ref, (size_t)n * sizeof(double));
        }
}

SP_TEST(test_unpack_rows_gives_the_leading_full_rows)
{
    static double P[22 * 22], Q[22 * 22], packed[253];
    int n = 22, ld = 22, nrows, i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) P[i * ld + j] = i <= j ? 100.0 * i + j : 100.0 * j + i;
    sp_sym_pack(P, n, ld, packed);
    for (nrows = 0; nrows <= n; nrows++) {
        for (i = 0; i < n * ld; i++) Q[i] = -1.0;
        sp_sym_unpack_rows(packed, n, nrows, ld, Q);
        for (i = 0; i < nrows; i++)
            for (j = 0; j < n; j++) SP_CHECK_NEAR(Q[i * ld + j], P[i * ld + j], 0.0);
        for (i = nrows * ld; i < n * ld; i++) SP_CHECK_NEAR(Q[i], -1.0, 0.0); /* rows below untouched */
    }
}

SP_TEST(test_sym_sub_prod_is_the_upper_triangle_of_p_minus_at_b)
{
    static double P[22 * 22], A[6 * 22], B[6 * 22], packed[253], ref[253];
    int n, m, i, j, a, k;
    unsigned s = 4242u;
    for (i = 0; i < 6 * 22; i++) {
        s = s * 1103515245u + 12345u;
        A[i] = (double)(s >> 8) / 16777216.0 - 0.5;
        s = s * 1103515245u + 12345u;
        B[i] = (double)(s >> 8) / 16777216.0 - 0.5;
    }
    for (n = 1; n <= 22; n++)
        for (m = 1; m <= 6; m++) {
            for (i = 0; i < n; i++)
                for (j = 0; j < n; j++) P[i * 22 + j] = 1.0 / (1.0 + i + j) + (i == j ? 2.0 : 0.0);
            sp_sym_pack(P, n, 22, packed);
            for (i = 0, k = 0; i < n; i++) /* the same subtractions, in row order of A and B */
                for (j = i; j < n; j++, k++) {
                    ref[k] = P[i * 22 + j];
                    for (a = 0; a < m; a++) ref[k] = ref[k] + -A[a * 22 + i] * B[a * 22 + j];
                }
            sp_sym_sub_prod(packed, n, m, A, B, 22);
            SP_CHECK_BYTES(packed, ref, (size_t)k * sizeof(double));
        }
}

/* The dense 9 x 15 matrix of sp_phi_t's blocks (see sp_linalg.h). */
static void phi_dense(const sp_phi_t *f, double F[9][15])
{
    int i, j, r;
    for (i = 0; i < 9; i++)
        for (j = 0; j < 15; j++) F[i][j] = 0.0;
    for (r = 0; r < 3; r++) {
        F[r][r] = F[3 + r][3 + r] = F[6 + r][6 + r] = 1.0;
        F[3 + r][6 + r] = f->dt;
        for (j = 0; j < 3; j++) {
            F[r][9 + j] = f->th_bg[3 * r + j];
            F[3 + r][j] = f->hdt * f->v_th[3 * r + j];
            F[3 + r][12 + j] = f->hdt * f->th_bg[3 * r + j];
            F[6 + r][j] = f->v_th[3 * r + j];
            F[6 + r][9 + j] = f->v_bg[3 * r + j];
            F[6 + r][12 + j] = f->th_bg[3 * r + j];
        }
    }
}

SP_TEST(test_phi_rows_is_the_block_transition_on_every_column_path)
{
    static double M[15][23], out_all[9][23], out_one[9][23];
    double F[9][15], *o_all[9], *o_one[9];
    const double *in[15];
    sp_phi_t f;
    unsigned s = 99u;
    int i, j, k, n = 23;
    for (i = 0; i < 9; i++) {
        s = s * 1103515245u + 12345u;
        f.th_bg[i] = ((double)(s >> 8) / 16777216.0 - 0.5) * 0.01;
        s = s * 1103515245u + 12345u;
        f.v_bg[i] = ((double)(s >> 8) / 16777216.0 - 0.5) * 1e-4;
    }
    for (i = 0; i < 9; i++) f.v_th[i] = 0.0;
    f.v_th[1] = -0.07; f.v_th[2] = 0.02; f.v_th[3] = 0.07;  /* -dt [f]x, zero diagonal */
    f.v_th[5] = -0.09; f.v_th[6] = -0.02; f.v_th[7] = 0.09;
    f.dt = 0.01;
    f.hdt = 0.005;
    for (k = 0; k < 15; k++) {
        for (j = 0; j < n; j++) {
            s = s * 1103515245u + 12345u;
            M[k][j] = (double)(s >> 8) / 16777216.0 - 0.5;
        }
        in[k] = M[k];
    }
    for (i = 0; i < 9; i++) {
        o_all[i] = out_all[i];
        o_one[i] = out_one[i];
    }
    sp_phi_rows(o_all, in, 0, n, &f); /* widest chunks, then the narrower tails */
    for (j = 0; j < n; j++) sp_phi_rows(o_one, in, j, j + 1, &f); /* one column at a time */
    SP_CHECK_BYTES(out_all, out_one, sizeof out_all);
    phi_dense(&f, F);
    for (i = 0; i < 9; i++)
        for (j = 0; j < n; j++) {
            double ref = 0.0;
            for (k = 0; k < 15; k++) ref += F[i][k] * M[k][j];
            SP_CHECK_NEAR(out_all[i][j], ref, 1e-15);
        }
}

SP_TEST(test_mix3_rows_is_g_times_the_rows_bit_for_bit)
{
    static double r[3][21], ref[3][21];
    const double G[9] = {1.0, -2e-4, 3e-5, 2e-4, 1.0, -1e-4, -3e-5, 1e-4, 1.0};
    unsigned s = 5u;
    int n, i, j;
    for (n = 1; n <= 21; n++) { /* every chunk width and tail */
        for (i = 0; i < 3; i++)
            for (j = 0; j < n; j++) {
                s = s * 1103515245u + 12345u;
                r[i][j] = (double)(s >> 8) / 16777216.0 - 0.5;
            }
        for (i = 0; i < 3; i++)
            for (j = 0; j < n; j++)
                ref[i][j] = G[3 * i] * r[0][j] + G[3 * i + 1] * r[1][j] + G[3 * i + 2] * r[2][j];
        sp_mix3_rows(r[0], r[1], r[2], n, G);
        for (i = 0; i < 3; i++) SP_CHECK_BYTES(r[i], ref[i], (size_t)n * sizeof(double));
    }
}

SP_TEST(test_packed_symmetric_round_trip)
{
    static double P[19 * 19], Q[19 * 19], packed[190];
    int n = 19, i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) P[i * n + j] = i <= j ? 100.0 * i + j : 100.0 * j + i;
    sp_sym_pack(P, n, n, packed);
    SP_CHECK_NEAR(packed[0], 0.0, 0.0);
    SP_CHECK_NEAR(packed[189], 1818.0, 0.0);
    SP_CHECK_NEAR(packed[19], 101.0, 0.0); /* row 1 starts with the diagonal */
    sp_sym_unpack(packed, n, n, Q);
    for (i = 0; i < n * n; i++) SP_CHECK_NEAR(Q[i], P[i], 0.0);
    n = 16; /* the vehicle's dimension in the filter's 19-wide work rows */
    sp_sym_pack(P, n, 19, packed);
    sp_sym_unpack(packed, n, 19, Q);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) SP_CHECK_NEAR(Q[i * 19 + j], P[i * 19 + j], 0.0);
}

SP_TEST_MAIN("test_linalg", SP_CASE(test_cross_skew_and_products_agree),
             SP_CASE(test_inverse_of_spd_and_pivoting_matrices),
             SP_CASE(test_singular_matrix_is_a_numeric_error),
             SP_CASE(test_cholesky_reproduces_spd_and_rejects_the_rest),
             SP_CASE(test_add_scaled_rows_is_the_sequential_sum_bit_for_bit),
             SP_CASE(test_set_scaled_rows_is_the_sum_from_zero_bit_for_bit),
             SP_CASE(test_unpack_rows_gives_the_leading_full_rows),
             SP_CASE(test_sym_sub_prod_is_the_upper_triangle_of_p_minus_at_b),
             SP_CASE(test_phi_rows_is_the_block_transition_on_every_column_path),
             SP_CASE(test_mix3_rows_is_g_times_the_rows_bit_for_bit),
             SP_CASE(test_packed_symmetric_round_trip))
