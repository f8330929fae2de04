/* test_eskf.c - sp_eskf against the Python reference ESKF on a short simulated pole run
 * (vectors/eskf_pole.h, written by gen_eskf_vectors.py), its defaults against EskfOptions, and
 * its bad-input rules (refused, counted, state untouched). One static filter (~110 kB): the
 * M7 image has 128 kB of RAM. */
#include <math.h>
#include <string.h>

#include "sp_eskf.h"
#include "sp_quat.h"
#include "sp_test.h"
#include "vectors/eskf_pole.h"

static sp_eskf_t F;
static sp_eskf_settings_t S;

static void sample(int k, double g[3], double a[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        g[i] = (double)v_imu[k][i] * V_GYRO_LSB;
        a[i] = (double)v_imu[k][3 + i] * V_ACCEL_LSB;
    }
}

static double t_of(int k)
{
    return V_T0 + (double)k * V_DT;
}

/* Run the vector stream up to (excluding) sample k_end; checks every stored check point. */
static int run_vectors(int k_end, int *checked, double *worst)
{
    int k, j = 0, c = 0;
    double g[3], a[3];
    *worst = 0.0;
    for (k = 0; k < k_end; k++) {
        sample(k, g, a);
        if (sp_eskf_update_imu(&F, t_of(k), g, a) != SP_OK) return 0;
        while (j < V_N_RTS && v_rts[j][5] <= (double)k) {
            (void)sp_eskf_update_rts(&F, v_rts[j][0], v_rts[j][1], v_rts[j][2], v_rts[j][3],
                                     v_rts[j][4], v_helmert_scale, v_helmert_R, v_helmert_t, 0);
            j++;
        }
        if (c < V_N_CHECKS && (int)v_checks[c][0] == k) {
            double x[SP_ESKF_NX];
            sp_eskf_diag_t d;
            int i;
            if (sp_eskf_state(&F, x, NULL) != SP_OK) return 0;
            (void)sp_eskf_diagnostics(&F, &d);
            for (i = 0; i < 4; i++)
                if (fabs(x[i] - v_checks[c][1 + i]) > *worst) *worst = fabs(x[i] - v_checks[c][1 + i]);
            if (fabs(d.heading_sigma_rad - v_checks[c][5]) > *worst)
                *worst = fabs(d.heading_sigma_rad - v_checks[c][5]);
            if (fabs(d.time_offset_s - v_checks[c][6]) > *worst)
                *worst = fabs(d.time_offset_s - v_checks[c][6]);
            if ((double)d.valid != v_checks[c][7]) return 0;
            c++;
        }
    }
    *checked = c;
    return 1;
}

static void init_filter(void)
{
    sp_eskf_default_settings(&S);
    S.calibration.n_samples = V_CAL_SAMPLES;
    (void)sp_eskf_init(&F, &S, v_lever_prism, v_lever_poi);
}

SP_TEST(test_defaults_are_eskf_options)
{
    sp_eskf_settings_t s;
    sp_eskf_default_settings(&s);
    SP_CHECK_INT(s.mode, SP_ESKF_MODE_POLE);
    SP_CHECK_NEAR(s.gravity_m_s2, 9.80665, 0.0);
    SP_CHECK_INT(s.calibration.n_samples, 1000);
    SP_CHECK_NEAR(s.rts_noise.angle_sigma_rad, 4.84813681109536e-06, 1e-20);
    SP_CHECK_NEAR(s.process.gyro_scale_uncertainty, 1.5e-3, 0.0);
    SP_CHECK_NEAR(s.process.accel_bias_rw_m_s2_rts, 2e-3, 0.0);
    SP_CHECK_INT(s.constraints.interval_samples, 5);
    SP_CHECK_NEAR(s.initial.heading_floor_rad, 0.008726646259971648, 1e-18);
    SP_CHECK_NEAR(s.validity.poi_sigma_m, 3e-3, 0.0);
    SP_CHECK_INT(s.heading_init.min_epochs, 8);
    SP_CHECK_NEAR(s.heading_init.max_sigma_rad, 0.017453292519943295, 1e-18);
    SP_CHECK_NEAR(s.history_s, 0.3, 0.0);
    SP_CHECK_NEAR(s.gate_nis, 16.27, 0.0);
    SP_CHECK_INT(s.max_consecutive_rejections, 5);
    SP_CHECK_NEAR(s.rejection_span_s, 2.0, 0.0);
    SP_CHECK_INT(s.pole_reseed, 1);
    SP_CHECK_NEAR(s.pole_reseed_tolerance_m, 0.1, 0.0);
    SP_CHECK_INT(s.estimate_time_offset, 1);
    SP_CHECK_NEAR(s.gyro_full_scale_rad_s, 5.235987755982989, 1e-15);
    SP_CHECK_INT(sp_eskf_check_settings(&s), SP_OK);
}

SP_TEST(test_bad_settings_are_refused_and_leave_the_filter_alone)
{
    sp_eskf_settings_t s;
    const double nan3[3] = {NAN, 0.0, 0.0};
    init_filter();
    F.k = 1234;
    sp_eskf_default_settings(&s);
    s.history_s = 0.0;
    SP_CHECK_INT(sp_eskf_init(&F, &s, v_lever_prism, v_lever_poi), SP_E_ARG);
    sp_eskf_default_settings(&s);
    s.mode = 7;
    SP_CHECK_INT(sp_eskf_init(&F, &s, v_lever_prism, v_lever_poi), SP_E_ARG);
    sp_eskf_default_settings(&s);
    s.calibration.gyro_abs_limit_rad_s = -1.0;
    SP_CHECK_INT(sp_eskf_init(&F, &s, v_lever_prism, v_lever_poi), SP_E_ARG);
    sp_eskf_default_settings(&s);
    SP_CHECK_INT(sp_eskf_init(&F, &s, nan3, v_lever_poi), SP_E_ARG);
    SP_CHECK_INT(F.k, 1234);
}

SP_TEST(test_pole_run_equals_the_python_reference)
{
    int checked = 0;
    double worst = 0.0, x[SP_ESKF_NX];
    const sp_eskf_slot_t *newest;
    int i;
    init_filter();
    SP_CHECK(run_vectors(V_N, &checked, &worst));
    SP_CHECK_INT(checked, V_N_CHECKS);
    SP_CHECK(worst <= 1e-9);
    SP_CHECK(F.has_heading);
    SP_CHECK_NEAR(F.heading.psi_rad, v_heading_psi, 1e-9);
    SP_CHECK_INT(F.counters.rts_accepted, V_RTS_ACCEPTED);
    SP_CHECK_INT(F.counters.rts_for_heading, V_RTS_FOR_HEADING);
    SP_CHECK_INT(F.counters.rts_ignored, V_RTS_IGNORED);
    SP_CHECK_INT(F.counters.rts_rejected_nis, V_RTS_REJECTED);
    SP_CHECK_INT(sp_eskf_state(&F, x, NULL), SP_OK);
    for (i = 0; i < SP_ESKF_NX; i++) SP_CHECK_NEAR(x[i], v_x_end[i], 1e-9);
    /* the diagonal of the packed upper triangle of the newest slot (no n x n copy on the stack) */
    newest = &F.slots[(F.head + F.count - 1) % SP_ESKF_MAX_SLOTS];
    SP_CHECK_INT(F.n, V_NE);
    for (i = 0; i < V_NE; i++)
        SP_CHECK_NEAR(newest->P[i * V_NE - i * (i - 1) / 2], v_P_diag_end[i], 1e-12);
    SP_CHECK(sp_eskf_ready(&F));
}

SP_TEST(test_before_the_start_nothing_is_returned)
{
    double g[3], a[3], rpy[3], q[4];
    sp_eskf_diag_t d;
    init_filter();
    SP_CHECK_INT(sp_eskf_update_rts(&F, 1.0, 1.03, 10.0, 1.0, 1.6, v_helmert_scale, v_helmert_R,
                                    v_helmert_t, 0), SP_E_NOT_READY);
    SP_CHECK_INT(F.counters.rts_ignored, 1);
    sample(0, g, a);
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_of(0), g, a), SP_OK);
    SP_CHECK_INT(sp_eskf_attitude_rad(&F, rpy), SP_E_NOT_READY);
    SP_CHECK(isnan(rpy[0]));
    SP_CHECK_INT(sp_eskf_attitude_at(&F, t_of(0), q), SP_E_NOT_READY);
    SP_CHECK_INT(sp_eskf_diagnostics(&F, &d), SP_E_NOT_READY);
    SP_CHECK(!sp_eskf_initialised(&F) && !sp_eskf_ready(&F));
    SP_CHECK(isnan(sp_eskf_time_offset_sigma_s(&F)));
}

SP_TEST(test_bad_input_is_refused_counted_and_leaves_the_state)
{
    int checked = 0, i;
    double worst, g[3], a[3], x0[SP_ESKF_NX], x1[SP_ESKF_NX], t_last, q[4];
    init_filter();
    SP_CHECK(run_vectors(V_N - 50, &checked, &worst));
    SP_CHECK(sp_eskf_initialised(&F));
    SP_CHECK_INT(sp_eskf_state(&F, x0, NULL), SP_OK);
    t_last = t_of(V_N - 51);
    sample(V_N - 50, g, a);
    g[1] = NAN;
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last + V_DT, g, a), SP_E_NAN);
    sample(V_N - 50, g, a);
    SP_CHECK_INT(sp_eskf_update_imu(&F, NAN, g, a), SP_E_NAN);
    a[2] = -80.0;
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last + V_DT, g, a), SP_E_SATURATED);
    sample(V_N - 50, g, a);
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last, g, a), SP_E_TIME_BACKWARDS);
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last - 0.2, g, a), SP_E_TIME_BACKWARDS);
    SP_CHECK_INT(sp_eskf_update_rts(&F, t_last, t_last, NAN, 1.0, 1.6, v_helmert_scale,
                                    v_helmert_R, v_helmert_t, 0), SP_E_NAN);
    SP_CHECK_INT(sp_eskf_update_rts(&F, t_last, t_last, 10.0, 1.0, INFINITY, v_helmert_scale,
                                    v_helmert_R, v_helmert_t, 0), SP_E_NAN);
    SP_CHECK_INT(sp_eskf_update_rts(&F, t_last, t_last, 0.0, 1.0, 1.6, v_helmert_scale,
                                    v_helmert_R, v_helmert_t, 0), SP_E_NAN);
    SP_CHECK_INT(sp_eskf_update_rts(&F, t_last - 1.0, t_last, 10.0, 1.0, 1.6, v_helmert_scale,
                                    v_helmert_R, v_helmert_t, 0), SP_E_TOO_OLD);
    SP_CHECK_INT(sp_eskf_state(&F, x1, NULL), SP_OK);
    for (i = 0; i < 20; i++) SP_CHECK(x1[i] == x0[i]);
    SP_CHECK_INT(F.counters.imu_nonfinite, 2);
    SP_CHECK_INT(F.counters.imu_saturated, 1);
    SP_CHECK_INT(F.counters.imu_time_backwards, 2);
    SP_CHECK_INT(F.counters.rts_too_old, 1);
    SP_CHECK_INT(sp_eskf_attitude_at(&F, t_last - 1.0, q), SP_E_TOO_OLD);
    SP_CHECK_INT(sp_eskf_attitude_at(&F, t_last + 0.2, q), SP_E_TOO_OLD);
    SP_CHECK_INT(sp_eskf_attitude_at(&F, NAN, q), SP_E_NAN);
    SP_CHECK_INT(sp_eskf_attitude_at(&F, t_last - 0.105, q), SP_OK);
    /* a good sample after all that is used as usual */
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last + V_DT, g, a), SP_OK);
    /* a 2 s gap: not integrated, the history re-anchored, output invalid for settle_s */
    SP_CHECK_INT(sp_eskf_update_imu(&F, t_last + 2.0, g, a), SP_E_TIME_JUMP);
    SP_CHECK_INT(F.count, 1);
    SP_CHECK(!sp_eskf_ready(&F));
    SP_CHECK_INT(sp_eskf_state(&F, x1, NULL), SP_OK);
    for (i = 0; i < 20; i++) SP_CHECK(isfinite(x1[i]));
}

SP_TEST(test_reset_yaw_sets_the_heading_and_keeps_the_tilt)
{
    int checked = 0;
    double worst, before[3], after[3];
    init_filter();
    SP_CHECK(run_vectors(V_N, &checked, &worst));
    SP_CHECK_INT(sp_eskf_attitude_rad(&F, before), SP_OK);
    SP_CHECK_INT(sp_eskf_reset_yaw(&F, 1.25), SP_OK);
    SP_CHECK_INT(sp_eskf_reset_yaw(&F, NAN), SP_E_NAN);
    SP_CHECK_INT(sp_eskf_attitude_rad(&F, after), SP_OK);
    SP_CHECK_NEAR(after[2], 1.25, 1e-12);
    SP_CHECK_INT(F.count, 1);
    SP_CHECK(!sp_eskf_ready(&F)); /* settle timer restarted */
    {
        sp_eskf_diag_t d;
        SP_CHECK_INT(sp_eskf_diagnostics(&F, &d), SP_OK);
        SP_CHECK_NEAR(d.heading_sigma_rad, S.initial.heading_floor_rad, 1e-15);
    }
    /* roll and pitch of the same body: the tilt (R[2][*]) is unchanged */
    {
        double Rb[9], Ra[9];
        int i;
        sp_quat_R_zyx(before[0], before[1], before[2], Rb);
        sp_quat_R_zyx(after[0], after[1], after[2], Ra);
        for (i = 6; i < 9; i++) SP_CHECK_NEAR(Ra[i], Rb[i], 1e-12);
    }
}

SP_TEST_MAIN("test_eskf", SP_CASE(test_defaults_are_eskf_options),
             SP_CASE(test_bad_settings_are_refused_and_leave_the_filter_alone),
             SP_CASE(test_pole_run_equals_the_python_reference),
             SP_CASE(test_before_the_start_nothing_is_returned),
             SP_CASE(test_bad_input_is_refused_counted_and_leaves_the_state),
             SP_CASE(test_reset_yaw_sets_the_heading_and_keeps_the_tilt))
