/* sp_eskf.c - the error-state Kalman filter (see sp_eskf.h); reference
 * src/prism_ecu/fusion/eskf.py, eskf_core.py, eskf_run.py, operation for operation where the
 * rounding matters. Matrices are row-major with row stride SP_ESKF_NE; the covariance of each
 * history slot is stored as its packed upper triangle (it is symmetric after every update). */
#include "sp_eskf.h"

#include <math.h>
#include <string.h>

#include "sp_linalg.h"
#include "sp_quat.h"
#include "sp_rotation.h"

/* Largest configured mount angle (5 deg): beyond it the small-angle mount model does not hold. */
#define SP_ESKF_MOUNT_LIMIT_RAD 0.08726646259971647

#define NE SP_ESKF_NE
#define IQ 0  /* nominal state offsets */
#define IP 4
#define IV 7
#define IBG 10
#define IBA 13
#define IC 16
#define ITAU 19
#define IMU 20 /* mounting misalignment mu (rotation vector) */
#define ETH 0 /* error state offsets */
#define EPP 3
#define EVV 6
#define EBG 9
#define EBA 12
#define EC 15
#define PI_ 3.14159265358979323846

/* --- settings ------------------------------------------------------------------------------ */

void sp_eskf_default_settings(sp_eskf_settings_t *s)
{
    memset(s, 0, sizeof *s);
    s->mode = SP_ESKF_MODE_POLE;
    s->gravity_m_s2 = 9.80665;
    s->calibration.n_samples = 1000;
    s->calibration.gyro_motion_threshold_rad_s = 0.01;
    s->calibration.gyro_abs_limit_rad_s = 0.05;
    s->calibration.accel_motion_threshold_m_s2 = 0.1;
    s->rts_noise.distance_sigma_m = 1e-3;
    s->rts_noise.distance_sigma_ppm = 1.5;
    s->rts_noise.angle_sigma_rad = PI_ / (180.0 * 3600.0);
    s->process.gyro_noise_rad_s_rthz = 3e-5;
    s->process.gyro_scale_uncertainty = 1.5e-3;
    s->process.gyro_scale_correlation_s = 0.5;
    s->process.accel_noise_m_s2_rthz = 5e-3;
    s->process.gyro_bias_rw_rad_s_rts = 5e-7;
    s->process.accel_bias_rw_m_s2_rts = 2e-3;
    s->process.poi_rw_m_rts = 1e-5;
    s->process.time_offset_rw_s_rts = 1e-4;
    s->process.mount_rw_rad_rts = 1e-5;
    s->constraints.pole_position_m = 5e-4;
    s->constraints.pole_velocity_m_s = 5e-3;
    s->constraints.vehicle_lateral_m_s = 0.02;
    s->constraints.vehicle_vertical_m_s = 0.3;
    s->constraints.interval_samples = 5;
    s->initial.tilt_rad = 2e-3;
    s->initial.heading_factor = 2.0;
    s->initial.heading_floor_rad = 0.5 * PI_ / 180.0;
    s->initial.position_m = 0.02;
    s->initial.velocity_m_s = 0.05;
    s->initial.gyro_bias_rad_s = 1e-5;
    s->initial.accel_bias_m_s2 = 0.03;
    s->initial.poi_m = 0.005;
    s->initial.time_offset_s = 0.05;
    s->initial.mount_rad = 0.25 * PI_ / 180.0;
    s->initial.vehicle_mount_roll_rad = 0.01 * PI_ / 180.0;
    s->validity.heading_sigma_rad = 0.5 * PI_ / 180.0;
    s->validity.poi_sigma_m = 3e-3;
    s->validity.gyro_bias_sigma_rad_s = 3e-5;
    s->validity.accel_bias_sigma_m_s2 = 0.02;
    s->validity.settle_s = 2.0;
    sp_heading_default_settings(&s->heading_init);
    s->estimate_time_offset = 1;
    s->estimate_mount_misalignment = 1;
    s->epoch_jitter_s = 0.0;
    s->history_s = 0.3;
    s->gate_nis = 16.27;
    s->max_consecutive_rejections = 5;
    s->rejection_span_s = 2.0;
    s->pole_reseed = 1;
    s->max_dt_s = 1.0;
    s->gyro_full_scale_rad_s = 300.0 * PI_ / 180.0;
    s->accel_full_scale_m_s2 = 80.0;
    s->vehicle_mount_states = 0;
    s->pole_reseed_tolerance_m = 0.1;
}

sp_status_t sp_eskf_check_settings(const sp_eskf_settings_t *s)
{
    const sp_eskf_calibration_t *c;
    if (s == NULL) return SP_E_ARG;
    c = &s->calibration;
    if (s->mode < SP_ESKF_MODE_POLE || s->mode > SP_ESKF_MODE_FREE) return SP_E_ARG;
    if (!(s->history_s > 0.0) || s->constraints.interval_samples < 1) return SP_E_ARG;
    if (!(s->epoch_jitter_s >= 0.0)) return SP_E_ARG;
    if (!(s->rejection_span_s >= 0.0)) return SP_E_ARG;
    if (!(isfinite(s->pole_reseed_tolerance_m) && s->pole_reseed_tolerance_m > 0.0))
        return SP_E_ARG;
    if (c->n_samples < 1 || !(c->gyro_motion_threshold_rad_s > 0.0)
        || !(c->gyro_abs_limit_rad_s > 0.0) || !(c->accel_motion_threshold_m_s2 > 0.0))
        return SP_E_ARG;
    if (!(s->max_dt_s >= 0.0) || !(s->gyro_full_scale_rad_s >= 0.0)
        || !(s->accel_full_scale_m_s2 >= 0.0))
        return SP_E_ARG;
    if (s->heading_init.min_epochs < 1 || s->heading_init.still_samples < 1) return SP_E_ARG;
    {
        int i, any = 0;
        for (i = 0; i < 5; i++) {
            double a = i < 3 ? s->vehicle_mount_rpy_rad[i] : s->vehicle_gyro_tilt_rad[i - 3];
            if (!isfinite(a) || fabs(a) > SP_ESKF_MOUNT_LIMIT_RAD) return SP_E_ARG;
            any |= a != 0.0;
        }
        if (any && s->mode != SP_ESKF_MODE_VEHICLE) return SP_E_ARG;
    }
    return SP_OK;
}

/* --- small helpers ------------------------------------------------------------------------- */

static sp_eskf_slot_t *slot_at(sp_eskf_t *f, int i)
{
    return &f->slots[(f->head + i) % SP_ESKF_MAX_SLOTS];
}

static const sp_eskf_slot_t *cslot_at(const sp_eskf_t *f, int i)
{
    return &f->slots[(f->head + i) % SP_ESKF_MAX_SLOTS];
}

static int pidx(int n, int i, int j) /* packed upper-triangle index, i <= j */
{
    return i * n - i * (i - 1) / 2 + (j - i);
}

static double pdiag(const sp_eskf_t *f, const sp_eskf_slot_t *s, int i)
{
    return s->P[pidx(f->n, i, i)];
}

static double max3(double a, double b, double c)
{
    double m = a;
    if (b > m) m = b;
    if (c > m) m = c;
    return m;
}

static int finite3(const double v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

/* --- IMU mounting misalignment (pole mode): the nominal quaternion is that of the IMU axes;
 * the configured (lever-arm) axes are R_cfg = R_imu * Exp(mu)^T ------------------------------ */

static const double Q_IDENTITY[4] = {1.0, 0.0, 0.0, 0.0};

/* What depends on mu alone, computed once per state and shared by the lever arms, output
 * attitudes and Jacobians derived from it (the same operations as before, done once, so the
 * results are the same bits): e = Exp(mu) as sp_quat_exp gives it, M its rotation matrix through
 * the normalised q = 1 (x) e that sp_quat_times_exp(identity, mu) gives, J the first-order right
 * Jacobian I - 1/2 [mu]x. on = 0 without the mount states (nothing else is set then). */
typedef struct {
    int on;
    double e[4];
    double M[9];
    double J[9];
} mount_rot_t;

static void mount_rot(const sp_eskf_t *f, const double *x, mount_rot_t *m)
{
    double q[4], Smu[9];
    int i;
    m->on = f->mount;
    if (!m->on) return;
    sp_quat_exp(x[IMU], x[IMU + 1], x[IMU + 2], m->e);
    sp_quat_mul_normalised(Q_IDENTITY, m->e, q);
    sp_quat_to_R(q, m->M);
    sp_skew3(x + IMU, Smu);
    for (i = 0; i < 9; i++) m->J[i] = (i % 4 == 0 ? 1.0 : 0.0) - 0.5 * Smu[i];
}

/* A configured lever arm in IMU axes, Exp(mu)^T * L (L itself without the mount states). */
static inline void lever_imu_m(const mount_rot_t *m, const double L[3], double out[3])
{
    if (!m->on) {
        memcpy(out, L, 3 * sizeof(double));
        return;
    }
    sp_mat3t_vec(m->M, L, out);
}

static void lever_imu(const sp_eskf_t *f, const double *x, const double L[3], double out[3])
{
    mount_rot_t m;
    mount_rot(f, x, &m);
    lever_imu_m(&m, L, out);
}

/* Attitude of the configured body axes, q_imu (x) Exp(-mu) (q_imu without the mount states);
 * Exp(-mu) is Exp(mu) with its vector part negated, exactly (th is the same, s * -r == -(s * r)). */
static inline void output_quat_m(const mount_rot_t *m, const double *x, double q[4])
{
    double c[4];
    if (!m->on) {
        memcpy(q, x + IQ, 4 * sizeof(double));
        return;
    }
    c[0] = m->e[0];
    c[1] = -m->e[1];
    c[2] = -m->e[2];
    c[3] = -m->e[3];
    sp_quat_mul_normalised(x + IQ, c, q);
}

static void output_quat(const sp_eskf_t *f, const double *x, double q[4])
{
    mount_rot_t m;
    mount_rot(f, x, &m);
    output_quat_m(&m, x, q);
}

/* d(lever in IMU axes)/d(dmu) = [L_imu]x * J_r with the first-order right Jacobian
 * J_r = I - 1/2 [mu]x (the injection adds dmu to the rotation vector); returns A * [L]x * J_r. */
static void mount_jacobian(const mount_rot_t *m, const double A[9], const double L_imu[3],
                           double out[9])
{
    double SL[9], AS[9];
    sp_skew3(L_imu, SL);
    sp_mat3_mul(A, SL, AS);
    sp_mat3_mul(AS, m->J, out);
}

/* --- outputs of one slot ------------------------------------------------------------------- */

static double pget(const sp_eskf_t *f, const sp_eskf_slot_t *s, int i, int j)
{
    return s->P[i <= j ? pidx(f->n, i, j) : pidx(f->n, j, i)];
}

/* 3x3 covariance of the output attitude's error (configured axes): with the mounting
 * misalignment dtheta_out = dtheta - R J_r dmu, i.e. Ptt - Ptm A^T - A Pmt + A Pmm A^T.
 * R: the slot's attitude matrix, m: mount_rot of the slot. The 3-term sums are written out
 * (same terms, same order as the loops they replace: x = 0.0, then += each product). */
static void attitude_cov(const sp_eskf_t *f, const sp_eskf_slot_t *s, const double R[9],
                         const mount_rot_t *m, double C[9])
{
    double A[9], Ptm[9], Pmm[9], X[9], Y[9];
    int i, j;
    C[0] = s->P[0]; /* the attitude block: packed rows 0, 1, 2 start at 0, n, 2n - 1 */
    C[1] = C[3] = s->P[1];
    C[2] = C[6] = s->P[2];
    C[4] = s->P[f->n];
    C[5] = C[7] = s->P[f->n + 1];
    C[8] = s->P[2 * f->n - 1];
    if (!m->on) return;
    sp_mat3_mul(R, m->J, A);
    for (i = 0; i < 3; i++) { /* packed row i from column mu on; row mu + i from its diagonal */
        const double *pt = s->P + pidx(f->n, i, f->mu);
        const double *pm = s->P + pidx(f->n, f->mu + i, f->mu + i);
        for (j = 0; j < 3; j++) Ptm[3 * i + j] = pt[j];
        for (j = i; j < 3; j++) Pmm[3 * i + j] = Pmm[3 * j + i] = pm[j - i];
    }
    for (i = 0; i < 3; i++) /* X = Ptm A^T, Y = A Pmm */
        for (j = 0; j < 3; j++) {
            const double *t = Ptm + 3 * i, *ai = A + 3 * i, *aj = A + 3 * j;
            double x = 0.0, y = 0.0;
            x += t[0] * aj[0];
            x += t[1] * aj[1];
            x += t[2] * aj[2];
            y += ai[0] * Pmm[j];
            y += ai[1] * Pmm[3 + j];
            y += ai[2] * Pmm[6 + j];
            X[3 * i + j] = x;
            Y[3 * i + j] = y;
        }
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) {
            const double *yi = Y + 3 * i, *aj = A + 3 * j;
            double yat = 0.0;
            yat += yi[0] * aj[0];
            yat += yi[1] * aj[1];
            yat += yi[2] * aj[2];
            C[3 * i + j] = C[3 * i + j] - X[3 * i + j] - X[3 * j + i] + yat;
        }
}

/* R: the slot's attitude matrix (sp_quat_to_R of its quaternion), m: its mount rotation. */
static double poi_sigma_m(const sp_eskf_t *f, const sp_eskf_slot_t *s, const double R[9],
                          const mount_rot_t *m)
{
    double L[3], Li[3], rl[3], S[9], P3[9], SP[9], tr;
    int i;
    for (i = 0; i < 3; i++) L[i] = f->lever_arm_imu_to_poi_m[i] - f->lever_arm_imu_to_prism_m[i];
    lever_imu_m(m, L, Li);
    sp_mat3_vec(R, Li, rl);
    sp_skew3(rl, S);
    attitude_cov(f, s, R, m, P3);
    /* trace of S P3 S^T, S = [R L]x: the sums of the 3 x 3 products without the terms of S's
     * zero diagonal (which add exact zeros): SP[i][j] = sum over c != i of S[i][c] P3[c][j] */
    SP[1] = S[1] * P3[4] + S[2] * P3[7];
    SP[2] = S[1] * P3[5] + S[2] * P3[8];
    SP[3] = S[3] * P3[0] + S[5] * P3[6];
    SP[5] = S[3] * P3[2] + S[5] * P3[8];
    SP[6] = S[6] * P3[0] + S[7] * P3[3];
    SP[7] = S[6] * P3[1] + S[7] * P3[4];
    tr = SP[1] * S[1];
    tr += SP[2] * S[2];
    tr += SP[3] * S[3];
    tr += SP[5] * S[5];
    tr += SP[6] * S[6];
    tr += SP[7] * S[7];
    return sqrt(tr > 0.0 ? tr : 0.0);
}

/* Diagnostics of slot s; R gets its attitude matrix (reused by the caller); m: mount_rot of s. */
static void slot_diag(const sp_eskf_t *f, const sp_eskf_slot_t *s, sp_eskf_diag_t *d,
                      double R[9], const mount_rot_t *m)
{
    const sp_eskf_validity_t *v = &f->settings.validity;
    double d0 = pdiag(f, s, 0), d1 = pdiag(f, s, 1), d2 = pdiag(f, s, 2);
    double gb = max3(pdiag(f, s, 9), pdiag(f, s, 10), pdiag(f, s, 11));
    double ab = max3(pdiag(f, s, 12), pdiag(f, s, 13), pdiag(f, s, 14));
    double ps;
    sp_quat_to_R(s->x + IQ, R);
    ps = poi_sigma_m(f, s, R, m); /* of the configured axes (attitude_cov) */
    d->heading_sigma_rad = sqrt(d2); /* heading and tilt: of the filter's (IMU) axes */
    d->tilt_sigma_rad = sqrt(d0 > d1 ? d0 : d1);
    d->poi_attitude_sigma_m = ps;
    d->time_offset_s = s->x[ITAU];
    d->time_offset_sigma_s = f->time_offset ? sqrt(pdiag(f, s, f->tau)) : 0.0;
    d->gyro_bias_sigma_rad_s = sqrt(gb);
    d->accel_bias_sigma_m_s2 = sqrt(ab);
    d->valid = !s->suspect && s->t_s - f->t_start_s >= v->settle_s
               && d2 <= v->heading_sigma_rad * v->heading_sigma_rad
               && gb <= v->gyro_bias_sigma_rad_s * v->gyro_bias_sigma_rad_s
               && ab <= v->accel_bias_sigma_m_s2 * v->accel_bias_sigma_m_s2
               && ps <= v->poi_sigma_m;
}

/* A slot leaves the history (or the recording ends): its state is final. */
static void finalise(sp_eskf_t *f, sp_eskf_slot_t *s, int release)
{
    sp_eskf_sink_t *o = f->sink;
    int r;
    if (o != NULL) {
        sp_eskf_diag_t d;
        double R[9], rl[3], Lpoi[3], qo[4];
        mount_rot_t m; /* one Exp(mu) for every output of the slot (xe below shares its mu) */
        int i;
        mount_rot(f, s->x, &m);
        slot_diag(f, s, &d, R, &m);
        lever_imu_m(&m, f->lever_arm_imu_to_poi_m, Lpoi);
        if (s->k >= 0 && s->k < o->n_samples) {
            int64_t k = s->k;
            output_quat_m(&m, s->x, qo);
            if (o->quat != NULL)
                for (i = 0; i < 4; i++) o->quat[4 * k + i] = qo[i];
            if (o->valid != NULL) o->valid[k] = (uint8_t)(d.valid ? 1 : 0);
            if (o->diag != NULL) {
                double *row = o->diag + SP_ESKF_N_DIAG * k;
                row[0] = d.heading_sigma_rad;
                row[1] = d.tilt_sigma_rad;
                row[2] = d.poi_attitude_sigma_m;
                row[3] = d.time_offset_s;
                row[4] = d.time_offset_sigma_s;
                row[5] = d.gyro_bias_sigma_rad_s;
                row[6] = d.accel_bias_sigma_m_s2;
            }
            if (o->poi != NULL) {
                sp_mat3_vec(R, Lpoi, rl);
                for (i = 0; i < 3; i++) o->poi[3 * k + i] = s->x[IP + i] + rl[i];
            }
        }
        for (r = 0; r < s->n_rts; r++) {
            const sp_eskf_rts_t *rec = &f->rts[s->rts[r]];
            double tau = s->x[ITAU], dt, w[3], phi[3], qe[4], Re[9], e[3], Rl[3], cw[3], Rcw[3];
            double xe[SP_ESKF_NX], qeo[4], Reo[9];
            double *row;
            if (o->rts_cols == NULL || rec->index < 0 || rec->index >= o->n_rts) continue;
            row = o->rts_cols + SP_ESKF_N_RTS_COLS * rec->index;
            dt = rec->t_given_s + tau - s->t_s;
            for (i = 0; i < 3; i++) {
                w[i] = s->gyro_rad_s[i] - s->x[IBG + i];
                phi[i] = w[i] * dt;
            }
            sp_quat_times_exp(s->x + IQ, phi, qe);
            sp_quat_to_R(qe, Re);
            sp_mat3_vec(Re, Lpoi, Rl);
            sp_cross3(w, Lpoi, cw);
            sp_mat3_vec(Re, cw, Rcw);
            memcpy(xe, s->x, sizeof xe);
            memcpy(xe + IQ, qe, sizeof qe);
            output_quat_m(&m, xe, qeo);
            sp_quat_to_R(qeo, Reo);
            sp_quat_euler_zyx_from_R(Reo, e);
            row[0] = 1.0;
            row[1] = rec->nis;
            row[2] = rec->t_given_s + tau;
            row[3] = tau;
            row[4] = d.time_offset_sigma_s;
            row[5] = e[0];
            row[6] = e[1];
            row[7] = e[2];
            for (i = 0; i < 3; i++)
                row[8 + i] = s->x[IP + i] + dt * s->x[IV + i] + Rl[i] + dt * Rcw[i];
        }
    }
    if (release) {
        for (r = 0; r < s->n_rts; r++) f->rts[s->rts[r]].in_use = 0;
        s->n_rts = 0;
    }
}

static void pop_oldest(sp_eskf_t *f)
{
    finalise(f, slot_at(f, 0), 1);
    f->head = (f->head + 1) % SP_ESKF_MAX_SLOTS;
    f->count--;
}

/* A fresh slot at the newest end (the oldest is finalised early if the ring is full). */
static sp_eskf_slot_t *push_slot(sp_eskf_t *f, int64_t k, double t_s, const double gyro[3],
                                 const double accel[3])
{
    sp_eskf_slot_t *s;
    if (f->count == SP_ESKF_MAX_SLOTS) { /* an overflow only if the oldest is still needed */
        if (!(slot_at(f, 0)->t_s < t_s - f->settings.history_s)) f->counters.history_overflow++;
        pop_oldest(f);
    }
    s = slot_at(f, f->count);
    f->count++;
    s->k = k;
    s->t_s = t_s;
    memcpy(s->gyro_rad_s, gyro, sizeof s->gyro_rad_s);
    memcpy(s->accel_m_s2, accel, sizeof s->accel_m_s2);
    s->n_rts = 0;
    s->suspect = f->suspect;
    return s;
}

/* --- maths: propagation, update, measurement models --------------------------------------- */

/* Nominal state and covariance from slot prev to slot s, as eskf/core.py propagate. The
 * transition Phi = I + A dt is block-sparse (error order theta, p, v, bg, ba, then the constant
 * states c, tau, mu): only the rows of theta, p, v (D, 9) differ from the identity, and only in
 * the columns of theta..ba (X, 15); see sp_phi_t for its blocks. With F = Phi[D, X]:
 *   Pn[D, D] = F P[X, X] F^T,  Pn[D, j] = (F P[X, :])[., j] for j >= 9,  Pn[rest] = P[rest],
 * plus Q on the diagonal. So A = F P[X, X] (15 columns) comes from the unpacked 15 x 15 block,
 * the columns of the constant states of F P straight from the packed rows of P (P[k][j] with
 * k < 15 <= j is in packed row k) into the packed rows of Pn, and Pn[D, D] = F A^T (A^T's rows
 * are A's columns: the same kernel), upper triangle kept. Nothing of the constant states is
 * unpacked, multiplied or repacked: their rows are copied. */
/* propagate's work rows fit the work area (a compile-time check: the size is -1 otherwise) */
typedef char sp_eskf_propagate_work_fits[(SP_ESKF_NE * SP_ESKF_NE >= 15 * 16 + 15 * 12
                                          && SP_ESKF_NE >= 16) ? 1 : -1];

static void propagate(sp_eskf_t *f, const sp_eskf_slot_t *prev, sp_eskf_slot_t *s)
{
    sp_eskf_work_t *W = &f->phase.work;
    const sp_eskf_process_noise_t *pn = &f->settings.process;
    const double *x = prev->x;
    double dt = s->t_s - prev->t_s, g = f->settings.gravity_m_s2;
    double R0[9], R1[9], Rm[9], Sf[9], SfRm[9], w[3], phi[3], q1[4], fa[3], fb[3], Ra[3], Rb[3];
    double f_n[3], v1[3], dtm = -dt, hdt2 = (0.5 * dt) * dt, w2, q_att, dd[NE];
    sp_phi_t F;
    int n = f->n, i, j, k;
    /* work rows: the 15 x 15 block of P (stride 16, column 15 zero), A = F P[X, X] (9 x 16),
     * A^T (15 x 12, columns 9..11 zero), F A^T (9 x 12, in the block's place once it is used) */
    double *Xw = W->Pw, *A = W->A, *AT = W->Pw + 15 * 16, *D = W->Pw;
    double *out[9];
    const double *in[15];

    sp_quat_to_R(x + IQ, R0);
    for (i = 0; i < 3; i++) {
        w[i] = 0.5 * (prev->gyro_rad_s[i] + s->gyro_rad_s[i]) - x[IBG + i];
        phi[i] = w[i] * dt;
    }
    sp_quat_times_exp(x + IQ, phi, q1);
    sp_quat_to_R(q1, R1);
    for (i = 0; i < 3; i++) {
        fa[i] = prev->accel_m_s2[i] - x[IBA + i];
        fb[i] = s->accel_m_s2[i] - x[IBA + i];
    }
    sp_mat3_vec(R0, fa, Ra);
    sp_mat3_vec(R1, fb, Rb);
    for (i = 0; i < 3; i++) f_n[i] = 0.5 * (Ra[i] + Rb[i]);
    for (i = 0; i < 3; i++) v1[i] = x[IV + i] + dt * f_n[i];
    v1[2] -= dt * g;
    memcpy(s->x, x, sizeof s->x);
    memcpy(s->x + IQ, q1, sizeof q1);
    for (i = 0; i < 3; i++) s->x[IP + i] = x[IP + i] + (0.5 * dt) * (x[IV + i] + v1[i]);
    memcpy(s->x + IV, v1, sizeof v1);

    for (i = 0; i < 9; i++) Rm[i] = 0.5 * (R0[i] + R1[i]);
    sp_skew3(f_n, Sf);
    sp_mat3_mul(Sf, Rm, SfRm);
    for (i = 0; i < 9; i++) {
        F.th_bg[i] = dtm * Rm[i];   /* Phi[theta, bg] = Phi[v, ba] */
        F.v_th[i] = dtm * Sf[i];    /* Phi[v, theta] */
        F.v_bg[i] = hdt2 * SfRm[i]; /* Phi[v, bg] */
    }
    F.dt = dt;
    F.hdt = 0.5 * dt;

    { /* the 15 x 15 block: its packed rows' heads copied, the lower triangle mirrored (fixed
       * sizes: unrolled into plain moves) */
        const double *SP_RESTRICT pk = prev->P;
        double *SP_RESTRICT xw = Xw;
        SP_UNROLL for (k = 0; k < 15; pk += n - k, k++) {
            double *SP_RESTRICT row = xw + 17 * k; /* Xw[k][k..15) */
            SP_UNROLL for (j = 0; j < 15 - k; j++) row[j] = pk[j];
            xw[16 * k + 15] = 0.0;
            in[k] = Xw + 16 * k;
        }
        SP_UNROLL for (k = 1; k < 15; k++) SP_UNROLL for (j = 0; j < k; j++) xw[16 * k + j] = xw[16 * j + k];
    }
    SP_UNROLL for (i = 0; i < 9; i++) out[i] = A + 16 * i;
    sp_phi_rows(out, in, 0, 16, &F); /* A = F P[X, X] (column 15: zeros) */
    SP_UNROLL for (k = 0, j = 0; k < 15; j += n - k, k++) in[k] = prev->P + j - k; /* P[k][.] */
    SP_UNROLL for (i = 0, j = 0; i < 9; j += n - i, i++) out[i] = s->P + j - i;    /* Pn[i][.] */
    sp_phi_rows(out, in, 15, n, &F); /* Pn[D, constant states] */
    {
        const double *SP_RESTRICT a = A;
        double *SP_RESTRICT t = AT;
        for (i = 0; i < 9; i++) {
            double *SP_RESTRICT o = out[i];
            SP_UNROLL for (j = 9; j < 15; j++) o[j] = a[16 * i + j]; /* Pn[D, biases] = A */
            SP_UNROLL for (k = 0; k < 15; k++) t[12 * k + i] = a[16 * i + k];
        }
        SP_UNROLL for (k = 0; k < 15; k++) {
            t[12 * k + 9] = t[12 * k + 10] = t[12 * k + 11] = 0.0;
            in[k] = AT + 12 * k;
        }
    }
    {
        double *o[9];
        SP_UNROLL for (i = 0; i < 9; i++) o[i] = D + 12 * i;
        sp_phi_rows(o, in, 0, 12, &F); /* F A^T = Pn[D, D] */
    }
    SP_UNROLL for (i = 0; i < 9; i++) {
        double *SP_RESTRICT Pi = out[i];
        const double *SP_RESTRICT d = D + 12 * i;
        SP_UNROLL for (j = i; j < 9; j++) Pi[j] = d[j];
    }
    k = pidx(n, 9, 9);
    memcpy(s->P + k, prev->P + k, (size_t)(pidx(n, n - 1, n - 1) + 1 - k) * sizeof(double));

    /* + Q (diagonal) */
    w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    q_att = pn->gyro_noise_rad_s_rthz * pn->gyro_noise_rad_s_rthz
            + pn->gyro_scale_uncertainty * pn->gyro_scale_uncertainty * w2
                  * pn->gyro_scale_correlation_s;
    for (i = 0; i < n; i++) dd[i] = 0.0;
    for (i = 0; i < 3; i++) {
        dd[ETH + i] = q_att * dt;
        dd[EVV + i] = pn->accel_noise_m_s2_rthz * pn->accel_noise_m_s2_rthz * dt;
        dd[EBG + i] = pn->gyro_bias_rw_rad_s_rts * pn->gyro_bias_rw_rad_s_rts * dt;
        dd[EBA + i] = pn->accel_bias_rw_m_s2_rts * pn->accel_bias_rw_m_s2_rts * dt;
        if (f->pole) dd[EC + i] = pn->poi_rw_m_rts * pn->poi_rw_m_rts * dt;
    }
    if (f->time_offset) dd[f->tau] = pn->time_offset_rw_s_rts * pn->time_offset_rw_s_rts * dt;
    if (f->mount)
        for (i = 0; i < 3; i++) dd[f->mu + i] = pn->mount_rw_rad_rts * pn->mount_rw_rad_rts * dt;
    {
        double *SP_RESTRICT Pn = s->P;
        SP_UNROLL for (i = 0, k = 0; i < 15; k += n - i, i++) Pn[k] += dd[i];
        for (; i < n; k += n - i, i++) Pn[k] += dd[i];
    }
}

static void inject(const sp_eskf_t *f, double *x, const double *dx)
{
    double q[4];
    int i;
    sp_quat_exp_times(dx + ETH, x + IQ, q);
    memcpy(x + IQ, q, sizeof q);
    for (i = 0; i < 3; i++) {
        x[IP + i] += dx[EPP + i];
        x[IV + i] += dx[EVV + i];
        x[IBG + i] += dx[EBG + i];
        x[IBA + i] += dx[EBA + i];
        if (f->pole) x[IC + i] += dx[EC + i];
    }
    if (f->time_offset) x[ITAU] += dx[f->tau];
    if (f->mount)
        for (i = 0; i < 3; i++) x[IMU + i] += dx[f->mu + i];
}

/* The attitude reset after an injection of dtheta: P <- G P G^T with G = I - 1/2 [dtheta]x on
 * the first block, i.e. packed rows 0..2 only (theta's rows and, by symmetry, its columns): their
 * parts right of the block are G times the old ones (column by column, in place), the 3 x 3
 * block becomes G B G^T. */
static void attitude_reset(double *P, int n, const double dth[3])
{
    double Sk[9], G3[9], B3[9], T3[9], *row[3];
    int i, j;
    sp_skew3(dth, Sk);
    for (i = 0; i < 9; i++) G3[i] = (i % 4 == 0 ? 1.0 : 0.0) - 0.5 * Sk[i];
    row[0] = P; /* row[i][j] = P[i][j] for j >= i */
    row[1] = P + n - 1;
    row[2] = P + 2 * n - 3;
    for (i = 0; i < 3; i++)
        for (j = i; j < 3; j++) B3[3 * i + j] = B3[3 * j + i] = row[i][j];
    sp_mix3_rows(row[0] + 3, row[1] + 3, row[2] + 3, n - 3, G3);
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            T3[3 * i + j] = G3[3 * i] * B3[j] + G3[3 * i + 1] * B3[3 + j]
                            + G3[3 * i + 2] * B3[6 + j];
    for (i = 0; i < 3; i++)
        for (j = i; j < 3; j++)
            row[i][j] = T3[3 * i] * G3[3 * j] + T3[3 * i + 1] * G3[3 * j + 1]
                        + T3[3 * i + 2] * G3[3 * j + 2];
}

/* Kalman update of slot s with innovation y[m], Jacobian W->H (m x n rows, stride NE), noise
 * Rn (m x m). With use_gate, an innovation whose NIS exceeds gate is rejected (slot untouched).
 *
 * With S = H P H^T + R = L L^T (Cholesky), Z = L^-1 (H P) and z = L^-1 y:
 *   dx = K y = Z^T z,   NIS = y^T S^-1 y = |z|^2,   P+ = P - K S K^T = P - Z^T Z.
 * That is the m sequential scalar updates in closed form (for a full R as well: S is factored
 * as a whole, so its correlations are exact), and for the optimal gain it is the Joseph form
 * (I - KH) P (I - KH)^T + K R K^T of the reference, exactly: (I - KH) P (I - KH)^T + K R K^T =
 * P - K H P - P H^T K^T + K S K^T, and K S = P H^T. P+ is formed on the packed upper triangle
 * only (symmetric by construction), with m products per element. Only the rows of P that H
 * reaches are unpacked (H P needs them); a zero entry of H costs nothing. An S that is not
 * positive definite to working precision (the Cholesky refuses it) is inverted as
 * numpy.linalg.inv would, and P+ = P - K (H P). */
static sp_status_t kalman_update(sp_eskf_t *f, sp_eskf_slot_t *s, const double *y, int m,
                                 const double *Rn, int use_gate, double gate, double *nis_out)
{
    sp_eskf_work_t *W = &f->phase.work;
    double *Pw = W->Pw, *H = W->H, *HP = W->HP, *Z = W->M, *Kt = W->K, *P = s->P;
    double *hv = W->K; /* the nonzeros of H, row a at hv + a * NE (K^T of the fallback later) */
    double dx[NE], S0[36], z[6], nis;
    int n = f->n, j, a, b, c, nh[6], nrows = 0;
    unsigned char hi[6][NE];
    const double *rows[NE];

    for (a = 0; a < m; a++) { /* the nonzeros of H, row by row */
        const double *Ha = H + a * NE;
        nh[a] = 0;
        for (j = 0; j < n; j++)
            if (Ha[j] != 0.0) {
                hv[a * NE + nh[a]] = Ha[j];
                hi[a][nh[a]++] = (unsigned char)j;
            }
        if (nh[a] > 0 && hi[a][nh[a] - 1] + 1 > nrows) nrows = hi[a][nh[a] - 1] + 1;
    }
    sp_sym_unpack_rows(P, n, nrows, NE, Pw);
    /* H P (= (P H^T)^T, P being symmetric): row a is a sum of rows of P, one per nonzero of H */
    for (a = 0; a < m; a++) {
        for (c = 0; c < nh[a]; c++) rows[c] = Pw + hi[a][c] * NE;
        sp_set_scaled_rows(HP + a * NE, n, nh[a], hv + a * NE, rows);
    }
    /* S = H (H P)^T + R, lower triangle mirrored (S is symmetric) */
    for (a = 0; a < m; a++)
        for (b = 0; b <= a; b++) {
            const double *HPb = HP + b * NE, *va = hv + a * NE;
            const unsigned char *ia = hi[a];
            double acc = 0.0;
            for (c = 0; c < nh[a]; c++) acc += va[c] * HPb[ia[c]];
            S0[a * m + b] = S0[b * m + a] = acc + Rn[a * m + b];
        }
    if (sp_cholesky(S0, m, W->S, W->Sinv) == SP_OK) {
        const double *L = W->S, *inv_d = W->Sinv;
        nis = 0.0;
        for (a = 0; a < m; a++) { /* z = L^-1 y */
            double acc = y[a];
            for (b = 0; b < a; b++) acc -= L[a * m + b] * z[b];
            z[a] = acc * inv_d[a];
            nis += z[a] * z[a];
        }
        *nis_out = nis;
        if (!isfinite(nis)) {
            f->counters.numeric_failures++;
            return SP_E_NUMERIC;
        }
        if (use_gate && nis > gate) return SP_E_REJECTED;
        for (a = 0; a < m; a++) { /* Z = L^-1 (H P): Z_a = (HP_a - sum_b<a L_ab Z_b) / L_aa */
            double coef[6];
            coef[0] = inv_d[a];
            rows[0] = HP + a * NE;
            for (b = 0; b < a; b++) {
                coef[1 + b] = -L[a * m + b] * inv_d[a];
                rows[1 + b] = Z + b * NE;
            }
            sp_set_scaled_rows(Z + a * NE, n, a + 1, coef, rows);
        }
        for (a = 0; a < m; a++) rows[a] = Z + a * NE;
        sp_set_scaled_rows(dx, n, m, z, rows); /* dx = Z^T z */
        sp_sym_sub_prod(P, n, m, Z, Z, NE);    /* P - Z^T Z */
    } else {
        double *Sinv = W->Sinv, yS[6];
        memcpy(W->S, S0, (size_t)(m * m) * sizeof(double));
        if (sp_inv_gauss_jordan(W->S, Sinv, m) != SP_OK) {
            f->counters.numeric_failures++;
            return SP_E_NUMERIC;
        }
        nis = 0.0;
        for (a = 0; a < m; a++) {
            double acc = 0.0;
            for (b = 0; b < m; b++) acc += y[b] * Sinv[b * m + a];
            yS[a] = acc;
        }
        for (a = 0; a < m; a++) nis += yS[a] * y[a];
        *nis_out = nis;
        if (!isfinite(nis)) {
            f->counters.numeric_failures++;
            return SP_E_NUMERIC;
        }
        if (use_gate && nis > gate) return SP_E_REJECTED;
        /* K = P H^T S^-1, stored transposed: row a of K^T is sum_b Sinv[b][a] (H P)_b */
        for (a = 0; a < m; a++) rows[a] = HP + a * NE;
        for (a = 0; a < m; a++) {
            double coef[6];
            for (b = 0; b < m; b++) coef[b] = Sinv[b * m + a];
            sp_set_scaled_rows(Kt + a * NE, n, m, coef, rows);
        }
        for (a = 0; a < m; a++) rows[a] = Kt + a * NE;
        sp_set_scaled_rows(dx, n, m, y, rows); /* dx = K y */
        sp_sym_sub_prod(P, n, m, Kt, HP, NE);  /* P - K (H P) */
    }
    attitude_reset(P, n, dx + ETH);
    inject(f, s->x, dx);
    return SP_OK;
}

static sp_status_t rts_update(sp_eskf_t *f, sp_eskf_slot_t *s, sp_eskf_rts_t *rec, int use_gate)
{
    sp_eskf_work_t *W = &f->phase.work;
    const double *x = s->x;
    double R[9], rl[3], w[3], cw[3], Rcw[3], vp[3], y[3], cov[9], dt_extra, nis = NAN, j2, L[3];
    mount_rot_t m;
    int n = f->n, i, j;
    sp_status_t st;
    mount_rot(f, x, &m);
    lever_imu_m(&m, f->lever_arm_imu_to_prism_m, L);
    dt_extra = rec->t_given_s + x[ITAU] - s->t_s;
    for (i = 0; i < 3; i++) w[i] = s->gyro_rad_s[i] - x[IBG + i];
    sp_quat_to_R(x + IQ, R);
    sp_mat3_vec(R, L, rl);
    sp_cross3(w, L, cw);
    sp_mat3_vec(R, cw, Rcw);
    for (i = 0; i < 3; i++) vp[i] = x[IV + i] + Rcw[i];
    for (i = 0; i < 3; i++) y[i] = rec->z_n_m[i] - ((x[IP + i] + rl[i]) + dt_extra * vp[i]);
    memset(W->H, 0, 3 * NE * sizeof(double));
    for (i = 0; i < 3; i++) {
        double Srl[9];
        sp_skew3(rl, Srl);
        for (j = 0; j < 3; j++) W->H[i * NE + ETH + j] = -Srl[3 * i + j];
        W->H[i * NE + EPP + i] = 1.0;
        W->H[i * NE + EVV + i] = dt_extra;
        if (f->time_offset) W->H[i * NE + f->tau] = vp[i];
    }
    if (f->mount) { /* (R [L]x + dt_extra R [w]x [L]x) J_r */
        double Sw[9], RSw[9], J1[9], J2[9];
        sp_skew3(w, Sw);
        sp_mat3_mul(R, Sw, RSw);
        mount_jacobian(&m, R, L, J1);
        mount_jacobian(&m, RSw, L, J2);
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++)
                W->H[i * NE + f->mu + j] = J1[3 * i + j] + dt_extra * J2[3 * i + j];
    }
    (void)n;
    memcpy(cov, rec->cov_n_m2, sizeof cov);
    if (rec->epoch_from_arrival && f->settings.epoch_jitter_s > 0.0) {
        j2 = f->settings.epoch_jitter_s * f->settings.epoch_jitter_s;
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) cov[3 * i + j] = cov[3 * i + j] + j2 * (vp[i] * vp[j]);
    }
    memcpy(f->last_y, y, sizeof f->last_y);
    if (rec->reset) { /* a forced pull (vehicle): position uncorrelated, its variance the
                         innovation's square, so the pull moves the position, not the
                         attitude and biases (filter.py FORCED_PULL_MIN_VAR_M2) */
        double y2 = y[0] * y[0] + y[1] * y[1] + y[2] * y[2];
        if (y2 < SP_ESKF_FORCED_PULL_MIN_VAR_M2) y2 = SP_ESKF_FORCED_PULL_MIN_VAR_M2;
        for (i = EPP; i < EPP + 3; i++) {
            for (j = 0; j < f->n; j++) s->P[i <= j ? pidx(f->n, i, j) : pidx(f->n, j, i)] = 0.0;
            s->P[pidx(f->n, i, i)] = y2;
        }
    }
    st = kalman_update(f, s, y, 3, cov, use_gate, f->settings.gate_nis, &nis);
    rec->nis = nis;
    return st;
}

static void constrain(sp_eskf_t *f, sp_eskf_slot_t *s)
{
    const sp_eskf_constraint_noise_t *c = &f->settings.constraints;
    sp_eskf_work_t *W = &f->phase.work;
    const double *x = s->x;
    double R[9], w[3], y[6], Rn[36], nis, L[3];
    mount_rot_t m;
    int i, j;
    if (f->settings.mode == SP_ESKF_MODE_FREE || s->k % c->interval_samples) return;
    mount_rot(f, x, &m); /* pole mode, and vehicle mode with vehicle_mount_states */
    lever_imu_m(&m, f->lever_arm_imu_to_poi_m, L);
    for (i = 0; i < 3; i++) w[i] = s->gyro_rad_s[i] - x[IBG + i];
    sp_quat_to_R(x + IQ, R);
    if (f->settings.mode == SP_ESKF_MODE_POLE) {
        double rl[3], cw[3], rwl[3], Srl[9], Srwl[9], SL[9], RSL[9];
        sp_mat3_vec(R, L, rl);
        sp_cross3(w, L, cw);
        sp_mat3_vec(R, cw, rwl);
        sp_skew3(rl, Srl);
        sp_skew3(rwl, Srwl);
        sp_skew3(L, SL);
        sp_mat3_mul(R, SL, RSL);
        memset(W->H, 0, 6 * NE * sizeof(double));
        for (i = 0; i < 3; i++) {
            y[i] = -((x[IP + i] + rl[i]) - x[IC + i]);
            y[3 + i] = -(x[IV + i] + rwl[i]);
            for (j = 0; j < 3; j++) {
                W->H[i * NE + ETH + j] = -Srl[3 * i + j];
                W->H[(3 + i) * NE + ETH + j] = -Srwl[3 * i + j];
                W->H[(3 + i) * NE + EBG + j] = RSL[3 * i + j];
            }
            W->H[i * NE + EPP + i] = 1.0;
            W->H[i * NE + EC + i] = -1.0;
            W->H[(3 + i) * NE + EVV + i] = 1.0;
        }
        if (f->mount) { /* R [L]x J_r and R [w]x [L]x J_r */
            double Sw[9], RSw[9], J1[9], J2[9];
            sp_skew3(w, Sw);
            sp_mat3_mul(R, Sw, RSw);
            mount_jacobian(&m, R, L, J1);
            mount_jacobian(&m, RSw, L, J2);
            for (i = 0; i < 3; i++)
                for (j = 0; j < 3; j++) {
                    W->H[i * NE + f->mu + j] = J1[3 * i + j];
                    W->H[(3 + i) * NE + f->mu + j] = J2[3 * i + j];
                }
        }
        memset(Rn, 0, sizeof Rn);
        for (i = 0; i < 3; i++) {
            Rn[i * 6 + i] = c->pole_position_m * c->pole_position_m;
            Rn[(3 + i) * 6 + 3 + i] = c->pole_velocity_m_s * c->pole_velocity_m_s;
        }
        (void)kalman_update(f, s, y, 6, Rn, 0, 0.0, &nis);
    } else {
        double Rtv[3], cw[3], Sv[9], RtSv[9], SL[9];
        int a, k;
        sp_mat3t_vec(R, x + IV, Rtv);
        sp_cross3(w, L, cw);
        sp_skew3(x + IV, Sv);
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++)
                RtSv[3 * i + j] = R[i] * Sv[j] + R[3 + i] * Sv[3 + j] + R[6 + i] * Sv[6 + j];
        sp_skew3(L, SL);
        memset(W->H, 0, 2 * NE * sizeof(double));
        if (m.on) {
            /* the velocity turned into the configured (vehicle) axes, M (R^T v + w x L) with
             * M = Exp(mu); its rows 1, 2 of M H3, H3 = [R^T [v]x, R^T, [L]x, ([w]x [L]x - [vb]x) J_r]
             * over (dtheta, dv, dbg, dmu) */
            double vb[3], Svb[9], Sw[9], SwSL[9], D[9], Hm[9];
            for (i = 0; i < 3; i++) vb[i] = Rtv[i] + cw[i];
            sp_skew3(vb, Svb);
            sp_skew3(w, Sw);
            sp_mat3_mul(Sw, SL, SwSL);
            for (i = 0; i < 9; i++) D[i] = SwSL[i] - Svb[i];
            sp_mat3_mul(D, m.J, Hm);
            for (a = 0; a < 2; a++) {
                const double *Mk = m.M + 3 * (a + 1);
                y[a] = -(Mk[0] * vb[0] + Mk[1] * vb[1] + Mk[2] * vb[2]);
                for (j = 0; j < 3; j++) {
                    double th = 0.0, vv = 0.0, bg = 0.0, mu = 0.0;
                    for (i = 0; i < 3; i++) {
                        th += Mk[i] * RtSv[3 * i + j];
                        vv += Mk[i] * R[3 * j + i];
                        bg += Mk[i] * SL[3 * i + j];
                        mu += Mk[i] * Hm[3 * i + j];
                    }
                    W->H[a * NE + ETH + j] = th;
                    W->H[a * NE + EVV + j] = vv;
                    W->H[a * NE + EBG + j] = bg;
                    W->H[a * NE + f->mu + j] = mu;
                }
            }
        } else {
            for (a = 0; a < 2; a++) {
                k = a + 1;
                y[a] = -(Rtv[k] + cw[k]);
                for (j = 0; j < 3; j++) {
                    W->H[a * NE + ETH + j] = RtSv[3 * k + j];
                    W->H[a * NE + EVV + j] = R[3 * j + k];
                    W->H[a * NE + EBG + j] = SL[3 * k + j];
                }
            }
        }
        Rn[0] = c->vehicle_lateral_m_s * c->vehicle_lateral_m_s;
        Rn[1] = 0.0;
        Rn[2] = 0.0;
        Rn[3] = c->vehicle_vertical_m_s * c->vehicle_vertical_m_s;
        (void)kalman_update(f, s, y, 2, Rn, 0, 0.0, &nis);
    }
}

static void repropagate(sp_eskf_t *f, int i0)
{
    int j, r;
    for (j = i0 + 1; j < f->count; j++) {
        sp_eskf_slot_t *prev = slot_at(f, j - 1), *s = slot_at(f, j);
        propagate(f, prev, s);
        constrain(f, s);
        for (r = 0; r < s->n_rts; r++) (void)rts_update(f, s, &f->rts[s->rts[r]], 0);
    }
}

/* --- calibration (the paper's, as fusion/acf.py GyroBiasCalibrator) ----------------------- */

static void calib_restart(sp_eskf_t *f)
{
    f->cal_n = 0;
    memset(f->cal_sum_gyro, 0, sizeof f->cal_sum_gyro);
    memset(f->cal_sum_accel, 0, sizeof f->cal_sum_accel);
}

static int calib_update(sp_eskf_t *f, const double g[3], const double a[3])
{
    const sp_eskf_calibration_t *p = &f->settings.calibration;
    double peak = 0.0;
    int i, motion = 0;
    for (i = 0; i < 3; i++)
        if (fabs(g[i]) > peak) peak = fabs(g[i]);
    if (peak > p->gyro_abs_limit_rad_s) {
        motion = 1;
    } else if (f->cal_n > 0) {
        double dg = 0.0, da = 0.0;
        for (i = 0; i < 3; i++) {
            double e = fabs(g[i] - f->cal_sum_gyro[i] / (double)f->cal_n);
            if (e > dg) dg = e;
        }
        if (dg > p->gyro_motion_threshold_rad_s) {
            motion = 1;
        } else {
            for (i = 0; i < 3; i++) {
                double e = fabs(a[i] - f->cal_sum_accel[i] / (double)f->cal_n);
                if (e > da) da = e;
            }
            if (da > p->accel_motion_threshold_m_s2) motion = 1;
        }
    }
    if (motion) {
        f->counters.calibration_restarts++;
        calib_restart(f);
        if (peak > p->gyro_abs_limit_rad_s) return 0;
    }
    f->cal_n++;
    for (i = 0; i < 3; i++) {
        f->cal_sum_gyro[i] += g[i];
        f->cal_sum_accel[i] += a[i];
    }
    if (f->cal_n >= p->n_samples) {
        for (i = 0; i < 3; i++) {
            f->gyro_bias_rad_s[i] = f->cal_sum_gyro[i] / (double)f->cal_n;
            f->mean_accel_m_s2[i] = f->cal_sum_accel[i] / (double)f->cal_n;
        }
        f->calibrated = 1;
        return 1;
    }
    return 0;
}

/* --- public API ---------------------------------------------------------------------------- */

sp_status_t sp_eskf_init(sp_eskf_t *f, const sp_eskf_settings_t *settings,
                         const double lever_arm_imu_to_prism_m[3],
                         const double lever_arm_imu_to_poi_m[3])
{
    if (f == NULL || lever_arm_imu_to_prism_m == NULL || lever_arm_imu_to_poi_m == NULL)
        return SP_E_ARG;
    if (sp_eskf_check_settings(settings) != SP_OK) return SP_E_ARG;
    if (!finite3(lever_arm_imu_to_prism_m) || !finite3(lever_arm_imu_to_poi_m)) return SP_E_ARG;
    memset(f, 0, sizeof *f);
    f->settings = *settings;
    memcpy(f->lever_arm_imu_to_prism_m, lever_arm_imu_to_prism_m, 3 * sizeof(double));
    memcpy(f->lever_arm_imu_to_poi_m, lever_arm_imu_to_poi_m, 3 * sizeof(double));
    f->pole = settings->mode == SP_ESKF_MODE_POLE;
    f->time_offset = settings->estimate_time_offset ? 1 : 0;
    f->mount = settings->estimate_mount_misalignment
                       && (f->pole || (settings->mode == SP_ESKF_MODE_VEHICLE
                                       && settings->vehicle_mount_states)) ? 1 : 0;
    f->n = 15 + 3 * f->pole + f->time_offset + 3 * f->mount;
    f->tau = 15 + 3 * f->pole;
    f->mu = 15 + 3 * f->pole + f->time_offset;
    f->k = -1;
    f->t_start_s = NAN;
    f->sink = NULL;
    {
        const double *m = settings->vehicle_mount_rpy_rad, *g = settings->vehicle_gyro_tilt_rad;
        f->has_mount_cfg = m[0] != 0.0 || m[1] != 0.0 || m[2] != 0.0 || g[0] != 0.0
                           || g[1] != 0.0;
        if (f->has_mount_cfg) {
            double T[9];
            int r, c;
            sp_rot_euler_zyx_to_R(m[0], m[1], m[2], f->R_mount_cfg);
            sp_rot_euler_zyx_to_R(g[0], g[1], 0.0, T);
            for (r = 0; r < 3; r++)
                for (c = 0; c < 3; c++)
                    f->R_gyro_cfg[3 * r + c] = f->R_mount_cfg[3 * r] * T[c]
                                               + f->R_mount_cfg[3 * r + 1] * T[3 + c]
                                               + f->R_mount_cfg[3 * r + 2] * T[6 + c];
        }
    }
    return SP_OK;
}

int32_t sp_eskf_initialised(const sp_eskf_t *f)
{
    return f->started && f->count > 0;
}

int32_t sp_eskf_ready(const sp_eskf_t *f)
{
    sp_eskf_diag_t d;
    double R[9];
    mount_rot_t m;
    if (!sp_eskf_initialised(f)) return 0;
    mount_rot(f, cslot_at(f, f->count - 1)->x, &m);
    slot_diag(f, cslot_at(f, f->count - 1), &d, R, &m);
    return d.valid;
}

static void start_filter(sp_eskf_t *f, const sp_heading_solution_t *sol, double t_given_s,
                         const double z_n_m[3])
{
    const sp_heading_t *h = &f->phase.heading;
    const sp_eskf_initial_t *in = &f->settings.initial;
    double best = INFINITY, Rz[9], Rq[9], R[9], x[SP_ESKF_NX], dd[NE], t, hsig;
    int i, j, ibest = 0, n = f->n, count = h->count;
    const sp_heading_sample_t *s0;
    for (i = 0; i < count; i++) {
        double e = fabs(sp_heading_sample(h, i)->t_s - t_given_s);
        if (e < best) {
            best = e;
            ibest = i;
        }
    }
    s0 = sp_heading_sample(h, ibest);
    t = s0->t_s;
    sp_quat_rot_z(sol->psi_rad, Rz);
    sp_quat_to_R(s0->q, Rq);
    sp_mat3_mul(Rz, Rq, R);
    memset(x, 0, sizeof x);
    sp_quat_from_R(R, x + IQ);
    memcpy(x + IBG, h->gyro_bias_rad_s, 3 * sizeof(double)); /* = calibration, or the state's
                                                                 bias after a restart */
    if (f->pole) {
        double rl[3], gw[3], cw[3], Rcw[3];
        sp_mat3_vec(R, f->lever_arm_imu_to_poi_m, rl);
        for (i = 0; i < 3; i++) gw[i] = s0->gyro_rad_s[i] - h->gyro_bias_rad_s[i];
        sp_cross3(gw, f->lever_arm_imu_to_poi_m, cw);
        sp_mat3_vec(R, cw, Rcw);
        for (i = 0; i < 3; i++) {
            x[IC + i] = sol->offset_n_m[i];
            x[IP + i] = sol->offset_n_m[i] - rl[i];
            x[IV + i] = -Rcw[i];
        }
    } else {
        double rl[3];
        sp_mat3_vec(Rz, s0->v_n_m_s, x + IV);
        sp_mat3_vec(R, f->lever_arm_imu_to_prism_m, rl);
        for (i = 0; i < 3; i++) x[IP + i] = (z_n_m[i] - rl[i]) + (t - t_given_s) * x[IV + i];
    }
    /* InitialUncertainty.variances */
    hsig = in->heading_factor * sol->sigma_rad;
    if (in->heading_floor_rad > hsig) hsig = in->heading_floor_rad;
    for (i = 0; i < 3; i++) {
        dd[ETH + i] = in->tilt_rad * in->tilt_rad;
        dd[EPP + i] = in->position_m * in->position_m;
        dd[EVV + i] = in->velocity_m_s * in->velocity_m_s;
        dd[EBG + i] = in->gyro_bias_rad_s * in->gyro_bias_rad_s;
        dd[EBA + i] = in->accel_bias_m_s2 * in->accel_bias_m_s2;
        if (f->pole) dd[EC + i] = in->poi_m * in->poi_m;
    }
    dd[2] = hsig * hsig;
    if (f->reseeded) { /* after a pole_reseed: the tilt carried from the walk is rougher */
        dd[ETH] *= SP_ESKF_RESEED_TILT_FACTOR * SP_ESKF_RESEED_TILT_FACTOR;
        dd[ETH + 1] *= SP_ESKF_RESEED_TILT_FACTOR * SP_ESKF_RESEED_TILT_FACTOR;
        f->reseeded = 0;
    }
    if (f->time_offset) dd[f->tau] = in->time_offset_s * in->time_offset_s;
    if (f->mount) {
        for (i = 0; i < 3; i++) dd[f->mu + i] = in->mount_rad * in->mount_rad;
        if (!f->pole) /* vehicle: the roll of the mount is not observable, held */
            dd[f->mu] = in->vehicle_mount_roll_rad * in->vehicle_mount_roll_rad;
    }
    f->heading = *sol;
    f->has_heading = 1;
    f->t_start_s = t;
    if (f->mount && f->has_mount_kept) memcpy(x + IMU, f->mount_kept_mu, 3 * sizeof(double));
    for (j = ibest; j < count; j++) { /* read every sample before the work area reuses it */
        const sp_heading_sample_t *sj = sp_heading_sample(h, j);
        sp_eskf_slot_t *s = push_slot(f, sj->k, sj->t_s, sj->gyro_rad_s, sj->accel_m_s2);
        memcpy(s->x, x, sizeof x);
        memset(s->P, 0, sizeof s->P);
        for (i = 0; i < n; i++) s->P[pidx(n, i, i)] = dd[i];
        if (f->mount && f->has_mount_kept) {
            int a, b;
            for (a = 0; a < 3; a++)
                for (b = a; b < 3; b++)
                    s->P[pidx(n, f->mu + a, f->mu + b)] = f->mount_kept_P[3 * a + b];
        }
    }
    f->searching = 0;
    f->started = 1;
    repropagate(f, 0);
}

static void finalise_all_but_newest(sp_eskf_t *f)
{
    while (f->count > 1) pop_oldest(f);
}

/* The stated heading as the heading search's solution for a start at the epoch t_given_s
 * (ErrorStateKalmanFilter._prior_solution): psi0 turns the zero-yaw attitude of the sample
 * start_filter starts at onto the stated yaw; start_filter inflates a closed-form sigma by
 * heading_factor, a stated one is taken as it is (then floored). */
static void start_from_prior(sp_eskf_t *f, double t_given_s, const double z_n_m[3])
{
    const sp_heading_t *h = &f->phase.heading;
    const sp_heading_sample_t *s0;
    sp_heading_solution_t sol;
    double best = INFINITY, x[SP_ESKF_NX], qo[4], R[9], Rz[9], RR[9], m[3], psi;
    int i, ibest = 0;
    for (i = 0; i < h->count; i++) { /* the sample start_filter picks */
        double e = fabs(sp_heading_sample(h, i)->t_s - t_given_s);
        if (e < best) {
            best = e;
            ibest = i;
        }
    }
    s0 = sp_heading_sample(h, ibest);
    memset(x, 0, sizeof x);
    memcpy(x + IQ, s0->q, 4 * sizeof(double));
    if (f->mount && f->has_mount_kept) memcpy(x + IMU, f->mount_kept_mu, 3 * sizeof(double));
    output_quat(f, x, qo);
    sp_quat_to_R(qo, R);
    psi = f->heading_prior_yaw_rad - atan2(R[3], R[0]);
    psi = atan2(sin(psi), cos(psi));
    sp_quat_rot_z(psi, Rz);
    sp_quat_to_R(s0->q, R);
    sp_mat3_mul(Rz, R, RR);
    sp_mat3_vec(RR, h->lever_arm_prism_minus_poi_m, m);
    memset(&sol, 0, sizeof sol);
    sol.psi_rad = psi;
    sol.sigma_rad = f->heading_prior_sigma_rad / f->settings.initial.heading_factor;
    for (i = 0; i < 3; i++) sol.offset_n_m[i] = z_n_m[i] - m[i];
    f->has_heading_prior = 0;
    start_filter(f, &sol, t_given_s, z_n_m);
}

sp_status_t sp_eskf_update_heading(sp_eskf_t *f, double yaw_rad, double sigma_rad)
{
    sp_eskf_work_t *W;
    sp_eskf_slot_t *s;
    mount_rot_t mr;
    double qo[4], R[9], c2, d, y[1], Rn[1], hrow[3], nis;
    int i, j;
    if (!isfinite(yaw_rad) || !isfinite(sigma_rad)) return SP_E_NAN;
    if (!(sigma_rad > 0.0)) return SP_E_ARG;
    if (!sp_eskf_initialised(f)) {
        f->has_heading_prior = 1;
        f->heading_prior_yaw_rad = yaw_rad;
        f->heading_prior_sigma_rad = sigma_rad;
        return SP_OK;
    }
    finalise_all_but_newest(f);
    s = slot_at(f, 0);
    W = &f->phase.work;
    mount_rot(f, s->x, &mr);
    output_quat_m(&mr, s->x, qo);
    sp_quat_to_R(qo, R);
    c2 = R[0] * R[0] + R[3] * R[3];
    d = yaw_rad - atan2(R[3], R[0]);
    y[0] = atan2(sin(d), cos(d));
    /* psi = atan2(R10, R00) of R_out = Exp(dth_out) R_out: d psi / d dth_out =
     * (-R20 R00 / c2, -R20 R10 / c2, 1) */
    hrow[0] = -R[6] * R[0] / c2;
    hrow[1] = -R[6] * R[3] / c2;
    hrow[2] = 1.0;
    memset(W->H, 0, NE * sizeof(double));
    for (i = 0; i < 3; i++) W->H[ETH + i] = hrow[i];
    if (f->mount) { /* dth_out = dth - R_imu J_r dmu */
        double Ri[9], A[9];
        sp_quat_to_R(s->x + IQ, Ri);
        sp_mat3_mul(Ri, mr.J, A);
        for (j = 0; j < 3; j++)
            W->H[f->mu + j] = -(hrow[0] * A[j] + hrow[1] * A[3 + j] + hrow[2] * A[6 + j]);
    }
    Rn[0] = sigma_rad * sigma_rad;
    return kalman_update(f, s, y, 1, Rn, 0, 0.0, &nis);
}

sp_status_t sp_eskf_update_imu(sp_eskf_t *f, double t_s, const double gyro_in[3],
                               const double accel_in[3])
{
    const sp_eskf_settings_t *o = &f->settings;
    const double *gyro_rad_s = gyro_in, *accel_m_s2 = accel_in;
    double gyro_cfg[3], accel_cfg[3];
    int i, jump;
    f->k++;
    if (!isfinite(t_s) || !finite3(gyro_rad_s) || !finite3(accel_m_s2)) {
        f->counters.imu_nonfinite++;
        return SP_E_NAN;
    }
    for (i = 0; i < 3; i++)
        if ((o->gyro_full_scale_rad_s > 0.0 && fabs(gyro_rad_s[i]) >= o->gyro_full_scale_rad_s)
            || (o->accel_full_scale_m_s2 > 0.0 && fabs(accel_m_s2[i]) >= o->accel_full_scale_m_s2)) {
            f->counters.imu_saturated++;
            return SP_E_SATURATED;
        }
    if (f->has_t_last && !(t_s > f->t_last_s)) {
        f->counters.imu_time_backwards++;
        return SP_E_TIME_BACKWARDS;
    }
    if (f->has_mount_cfg) { /* the configured mount: into the configured axes, R_mount v */
        const double *R = f->R_mount_cfg, *Rg = f->R_gyro_cfg;
        for (i = 0; i < 3; i++) {
            gyro_cfg[i] = Rg[3 * i] * gyro_in[0] + Rg[3 * i + 1] * gyro_in[1]
                          + Rg[3 * i + 2] * gyro_in[2];
            accel_cfg[i] = R[3 * i] * accel_in[0] + R[3 * i + 1] * accel_in[1]
                           + R[3 * i + 2] * accel_in[2];
        }
        gyro_rad_s = gyro_cfg;
        accel_m_s2 = accel_cfg;
    }
    jump = f->has_t_last && o->max_dt_s > 0.0 && t_s - f->t_last_s > o->max_dt_s;
    f->has_t_last = 1;
    f->t_last_s = t_s;
    if (jump) {
        f->counters.imu_time_jump++;
        f->gap_since_accept = 1;
    }
    if (jump && f->searching) { /* the zero-yaw integration cannot bridge a gap: recalibrate */
        f->searching = 0;
        f->calibrated = 0;
        f->counters.calibration_restarts++;
        calib_restart(f);
    }
    if (!f->calibrated) {
        if (calib_update(f, gyro_rad_s, accel_m_s2)) {
            const double *m = f->mean_accel_m_s2;
            double roll = atan2(m[1], m[2]), pitch = atan2(-m[0], sqrt(m[1] * m[1] + m[2] * m[2]));
            (void)sp_heading_init(&f->phase.heading, &o->heading_init, f->pole,
                                  f->lever_arm_imu_to_prism_m, f->lever_arm_imu_to_poi_m, roll,
                                  pitch, f->gyro_bias_rad_s, o->gravity_m_s2);
            f->searching = 1;
            (void)sp_heading_update(&f->phase.heading, f->k, t_s, gyro_rad_s, accel_m_s2);
        }
        return jump ? SP_E_TIME_JUMP : SP_OK;
    }
    if (!f->started) {
        (void)sp_heading_update(&f->phase.heading, f->k, t_s, gyro_rad_s, accel_m_s2);
        return SP_OK;
    }
    {
        sp_eskf_slot_t *prev = slot_at(f, f->count - 1), *s;
        if (jump) { /* not integrated across the gap: re-anchor with the last state */
            while (f->count > 1) pop_oldest(f);
            s = push_slot(f, f->k, t_s, gyro_rad_s, accel_m_s2);
            prev = slot_at(f, 0);
            memcpy(s->x, prev->x, sizeof s->x);
            memcpy(s->P, prev->P, sizeof s->P);
            pop_oldest(f); /* the whole old history is final */
            f->t_start_s = t_s;
        } else {
            s = push_slot(f, f->k, t_s, gyro_rad_s, accel_m_s2);
            prev = slot_at(f, f->count - 2);
            propagate(f, prev, s);
        }
        constrain(f, s);
        while (f->count > 1 && slot_at(f, 0)->t_s < t_s - o->history_s) pop_oldest(f);
    }
    return jump ? SP_E_TIME_JUMP : SP_OK;
}

/* pole_reseed, after a rejection: does its innovation agree (within the tolerance) with the
   first of the coherent run? If not, that run starts again from this one. A tip set down
   elsewhere displaces every RTS point by the same vector however the rod turns; a wrong
   attitude or a wrong prism standing still while the rod turns do not (as filter.py). */
static void track_tip(sp_eskf_t *f, double t_meas, const double z_n_m[3])
{
    const sp_eskf_settings_t *o = &f->settings;
    const double *y = f->last_y, tol = o->pole_reseed_tolerance_m;
    double d[3], dz;
    int i;
    for (i = 0; i < 3; i++) d[i] = y[i] - f->tip_y[i];
    if (f->tip_n == 0 || sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) > tol) {
        memcpy(f->tip_y, y, sizeof f->tip_y);
        f->tip_t_s = t_meas;
        f->tip_n = 1;
        memcpy(f->tip_z, z_n_m, sizeof f->tip_z);
        f->tip_motion_m = 0.0;
    } else { /* the RTS points must move too: a wrong prism stands still */
        f->tip_n++;
        for (i = 0; i < 3; i++) d[i] = z_n_m[i] - f->tip_z[i];
        dz = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if (dz > f->tip_motion_m) f->tip_motion_m = dz;
    }
    /* 3 tolerances or more, no IMU gap: the tip may be moving (not pulled) */
    f->moving = o->pole_reseed && f->pole && !f->gap_since_accept
                && sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) >= 3.0 * tol;
}

/* After a rejection at slot: with pole_reseed in pole mode any rejection, in every mode a run
   the gate may be suspended for (max_consecutive_rejections), makes the samples from its epoch
   on not valid until one is accepted (filter.py _mark_not_valid) */
static void mark_not_valid(sp_eskf_t *f, int slot)
{
    const sp_eskf_settings_t *o = &f->settings;
    int i;
    if ((o->pole_reseed && f->pole) || f->rejections >= o->max_consecutive_rejections) {
        f->suspect = 1;
        for (i = slot; i < f->count; i++) slot_at(f, i)->suspect = 1;
    }
}

/* The rejections say the tip was set down elsewhere: >= 3 of them, spanning half of
   rejection_span_s, agree on one displacement >= 3 tolerances while their RTS points moved by a
   tolerance or more (not a wrong prism standing still), and no IMU gap since the last
   update within the gate (a gap converges back through forced updates instead). */
static int tip_moved(const sp_eskf_t *f, double t_meas)
{
    const sp_eskf_settings_t *o = &f->settings;
    const double *y = f->tip_y;
    return !f->gap_since_accept && f->tip_n >= 3 && t_meas - f->tip_t_s >= 0.5 * o->rejection_span_s
           && f->tip_motion_m >= o->pole_reseed_tolerance_m
           && sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) >= 3.0 * o->pole_reseed_tolerance_m;
}

/* More than half of rejection_span_s since the last rejection: the run's span counts again
   (a span of 0, forcing after the count alone, has no gaps). As filter.py _rts_gap. */
static int rts_gap(const sp_eskf_t *f, double t_meas)
{
    double span = f->settings.rejection_span_s;
    return span > 0.0 && t_meas - f->last_rejection_t_s > 0.5 * span;
}

static sp_status_t apply_delayed(sp_eskf_t *f, sp_eskf_rts_t *rec)
{
    const sp_eskf_settings_t *o = &f->settings;
    double tau = slot_at(f, f->count - 1)->x[ITAU], t_meas = rec->t_given_s + tau, half;
    int lo = 0, hi = f->count, i, use_gate;
    sp_eskf_slot_t *s;
    sp_status_t st;
    while (lo < hi) { /* bisect_left: first slot with t >= t_meas */
        int mid = (lo + hi) / 2;
        if (slot_at(f, mid)->t_s < t_meas)
            lo = mid + 1;
        else
            hi = mid;
    }
    i = lo;
    if (i > 0 && (i == f->count || t_meas - slot_at(f, i - 1)->t_s < slot_at(f, i)->t_s - t_meas))
        i--;
    half = f->count > 1 ? 0.5 * (slot_at(f, 1)->t_s - slot_at(f, 0)->t_s) : 0.01;
    if (t_meas < slot_at(f, 0)->t_s - half) {
        f->counters.rts_too_old++;
        return SP_E_TOO_OLD;
    }
    s = slot_at(f, i);
    if (s->n_rts >= SP_ESKF_RTS_PER_SLOT) {
        f->counters.rts_overflow++;
        return SP_E_BUFFER;
    }
    /* gate suspended only after max_consecutive_rejections spanning >= rejection_span_s */
    use_gate = f->rejections < o->max_consecutive_rejections
               || t_meas - f->first_rejection_t_s < o->rejection_span_s
               || rts_gap(f, t_meas);
    if (!use_gate && f->moving) { /* pole_reseed: a new point, or still carried: not pulled */
        if (tip_moved(f, t_meas)) {
            double L_prism[3], L_poi[3];
            memcpy(L_prism, f->lever_arm_imu_to_prism_m, sizeof L_prism);
            memcpy(L_poi, f->lever_arm_imu_to_poi_m, sizeof L_poi);
            f->counters.rts_rejected_nis++;
            f->counters.pole_reseeds++;
            (void)sp_eskf_restart(f, L_prism, L_poi);
            f->reseeded = 1;
            return SP_E_REJECTED;
        }
        /* not seen set down anywhere for that long: lost, pull it back */
        use_gate = t_meas - f->first_rejection_t_s
                   < SP_ESKF_RESEED_WAIT_SPANS * o->rejection_span_s;
    }
    if (!use_gate && !f->pole) rec->reset = 1; /* lost: move the position (rts_update) */
    st = rts_update(f, s, rec, use_gate);
    if (st != SP_OK) {
        if (st == SP_E_REJECTED) {
            if (f->rejections == 0 || rts_gap(f, t_meas))
                f->first_rejection_t_s = t_meas; /* an RTS gap: the span counts from here */
            f->last_rejection_t_s = t_meas;
            f->rejections++;
            f->counters.rts_rejected_nis++;
            track_tip(f, t_meas, rec->z_n_m);
            mark_not_valid(f, i);
        }
        return st;
    }
    f->rejections = 0;
    f->tip_n = 0;
    f->moving = 0;
    /* a forced pull (vehicle) stays not valid until an update passes the gate: it moved the
       state by metres and its covariance did not grow */
    if (use_gate || f->pole) f->suspect = 0;
    if (use_gate) f->gap_since_accept = 0; /* back within the gate: converged back */
    f->counters.rts_accepted++;
    rec->in_use = 1;
    s->rts[s->n_rts++] = (int32_t)(rec - f->rts);
    repropagate(f, i);
    return SP_OK;
}

sp_status_t sp_eskf_update_rts(sp_eskf_t *f, double t_epoch_s, double t_arrival_s, double D_m,
                               double Hz_rad, double V_rad, double helmert_scale,
                               const double helmert_R[9], const double helmert_t_m[3],
                               int32_t epoch_from_arrival)
{
    const sp_eskf_rts_noise_t *nz = &f->settings.rts_noise;
    sp_eskf_rts_t tmp, *rec = &tmp;
    double Rh, p[3], Rp[3], sH, cH, sV, cV, sD, J[9], M[9], sig[3];
    int i, j, c;
    int64_t index = f->n_rts_seen++;
    if (!(isfinite(t_epoch_s) && isfinite(D_m) && D_m > 0.0 && isfinite(Hz_rad)
          && isfinite(V_rad))) {
        f->counters.rts_ignored++;
        return SP_E_NAN;
    }
    if (!f->searching && !f->started) {
        f->counters.rts_ignored++;
        return SP_E_NOT_READY;
    }
    if (f->started) { /* a free pool entry for the record, if it is kept */
        for (i = 0; i < SP_ESKF_MAX_RTS; i++)
            if (!f->rts[i].in_use) break;
        if (i == SP_ESKF_MAX_RTS) {
            f->counters.rts_overflow++;
            return SP_E_BUFFER;
        }
        rec = &f->rts[i];
    }
    Rh = D_m * sin(V_rad);
    p[0] = Rh * sin(Hz_rad);
    p[1] = Rh * cos(Hz_rad);
    p[2] = D_m * cos(V_rad);
    sp_mat3_vec(helmert_R, p, Rp);
    memset(rec, 0, sizeof *rec);
    rec->index = index;
    rec->t_given_s = t_epoch_s;
    rec->t_arrival_s = t_arrival_s;
    rec->epoch_from_arrival = epoch_from_arrival != 0;
    rec->reset = 0;
    rec->nis = NAN;
    for (i = 0; i < 3; i++) rec->z_n_m[i] = helmert_scale * Rp[i] + helmert_t_m[i];
    sH = sin(Hz_rad);
    cH = cos(Hz_rad);
    sV = sin(V_rad);
    cV = cos(V_rad);
    sD = nz->distance_sigma_m + 1e-6 * nz->distance_sigma_ppm * D_m;
    J[0] = sV * sH; J[1] = D_m * sV * cH;  J[2] = D_m * cV * sH;
    J[3] = sV * cH; J[4] = -D_m * sV * sH; J[5] = D_m * cV * cH;
    J[6] = cV;      J[7] = 0.0;            J[8] = -D_m * sV;
    sig[0] = sD;
    sig[1] = nz->angle_sigma_rad;
    sig[2] = nz->angle_sigma_rad;
    for (i = 0; i < 9; i++) J[i] = J[i] * sig[i % 3];
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) {
            double acc = 0.0;
            for (c = 0; c < 3; c++) acc += helmert_R[3 * i + c] * J[3 * c + j];
            M[3 * i + j] = helmert_scale * acc;
        }
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            rec->cov_n_m2[3 * i + j] = M[3 * i] * M[3 * j] + M[3 * i + 1] * M[3 * j + 1]
                                       + M[3 * i + 2] * M[3 * j + 2];
    if (!f->started) {
        sp_heading_solution_t sol;
        if (f->has_heading_prior) { /* a stated heading: no motion needed */
            start_from_prior(f, rec->t_given_s, rec->z_n_m);
            return SP_OK;
        }
        sp_heading_add_rts(&f->phase.heading, rec->t_given_s, rec->z_n_m);
        f->counters.rts_for_heading++;
        if (sp_heading_solution(&f->phase.heading, &sol) == SP_OK)
            start_filter(f, &sol, rec->t_given_s, rec->z_n_m);
        return SP_OK;
    }
    return apply_delayed(f, rec);
}

sp_status_t sp_eskf_attitude_rad(const sp_eskf_t *f, double rpy_rad[3])
{
    double R[9], q[4];
    if (!sp_eskf_initialised(f)) {
        rpy_rad[0] = rpy_rad[1] = rpy_rad[2] = NAN;
        return SP_E_NOT_READY;
    }
    output_quat(f, cslot_at(f, f->count - 1)->x, q);
    sp_quat_to_R(q, R);
    sp_quat_euler_zyx_from_R(R, rpy_rad);
    return SP_OK;
}

sp_status_t sp_eskf_attitude_at(const sp_eskf_t *f, double t_s, double q[4])
{
    int lo = 0, hi, i, j;
    const sp_eskf_slot_t *s, *nx;
    if (!sp_eskf_initialised(f)) return SP_E_NOT_READY;
    if (!isfinite(t_s)) return SP_E_NAN;
    hi = f->count;
    while (lo < hi) { /* bisect_right */
        int mid = (lo + hi) / 2;
        if (t_s < cslot_at(f, mid)->t_s)
            hi = mid;
        else
            lo = mid + 1;
    }
    i = lo - 1;
    if (i < 0) return SP_E_TOO_OLD;
    s = cslot_at(f, i);
    if (i == f->count - 1) {
        double phi[3], xe[SP_ESKF_NX];
        if (t_s - s->t_s > 0.05) return SP_E_TOO_OLD;
        for (j = 0; j < 3; j++) phi[j] = (s->gyro_rad_s[j] - s->x[IBG + j]) * (t_s - s->t_s);
        memcpy(xe, s->x, sizeof xe);
        sp_quat_times_exp(s->x + IQ, phi, xe + IQ);
        output_quat(f, xe, q);
        return SP_OK;
    }
    nx = cslot_at(f, i + 1);
    {
        double qa[4], qb[4];
        output_quat(f, s->x, qa);
        output_quat(f, nx->x, qb);
        sp_quat_slerp(qa, qb, (t_s - s->t_s) / (nx->t_s - s->t_s), q);
    }
    return SP_OK;
}

sp_status_t sp_eskf_reset_yaw(sp_eskf_t *f, double yaw_rad)
{
    sp_eskf_slot_t *s;
    double R[9], Rz[9], Rn[9], qo[4], *Pw;
    int n = f->n, i;
    if (!isfinite(yaw_rad)) return SP_E_NAN;
    if (!sp_eskf_initialised(f)) return SP_E_NOT_READY;
    finalise_all_but_newest(f);
    s = slot_at(f, 0);
    output_quat(f, s->x, qo); /* the yaw of the configured axes is set */
    sp_quat_to_R(qo, R);
    sp_quat_rot_z(yaw_rad - atan2(R[3], R[0]), Rz);
    sp_quat_to_R(s->x + IQ, R);
    sp_mat3_mul(Rz, R, Rn);
    sp_quat_from_R(Rn, s->x + IQ);
    Pw = f->phase.work.Pw;
    sp_sym_unpack(s->P, n, NE, Pw);
    for (i = 0; i < n; i++) {
        Pw[2 * NE + i] = 0.0;
        Pw[i * NE + 2] = 0.0;
    }
    Pw[2 * NE + 2] = f->settings.initial.heading_floor_rad * f->settings.initial.heading_floor_rad;
    sp_sym_pack(Pw, n, NE, s->P);
    f->t_start_s = s->t_s;
    return SP_OK;
}

sp_status_t sp_eskf_restart(sp_eskf_t *f, const double lever_arm_imu_to_prism_m[3],
                            const double lever_arm_imu_to_poi_m[3])
{
    double q[4], R[9], bias[3], roll, pitch;
    int i;
    if (f == NULL || lever_arm_imu_to_prism_m == NULL || lever_arm_imu_to_poi_m == NULL)
        return SP_E_ARG;
    if (!finite3(lever_arm_imu_to_prism_m) || !finite3(lever_arm_imu_to_poi_m)) return SP_E_ARG;
    for (i = 0; i < 3; i++) {
        f->lever_arm_imu_to_prism_m[i] = lever_arm_imu_to_prism_m[i];
        f->lever_arm_imu_to_poi_m[i] = lever_arm_imu_to_poi_m[i];
    }
    f->rejections = 0;
    f->tip_n = 0;
    f->moving = 0;
    f->suspect = 0;
    f->reseeded = 0;
    if (!f->calibrated || !(f->searching || f->started)) return SP_OK;
    if (f->started) {
        sp_eskf_slot_t *s = slot_at(f, f->count - 1);
        memcpy(q, s->x + IQ, sizeof q);
        memcpy(bias, s->x + IBG, sizeof bias);
        if (f->mount) { /* the mount is the same hardware: keep its estimate */
            int a, b;
            memcpy(f->mount_kept_mu, s->x + IMU, sizeof f->mount_kept_mu);
            for (a = 0; a < 3; a++)
                for (b = 0; b < 3; b++)
                    f->mount_kept_P[3 * a + b] = pget(f, s, f->mu + a, f->mu + b);
            f->has_mount_kept = 1;
        }
        while (f->count > 0) pop_oldest(f);
        f->started = 0;
    } else {
        memcpy(q, f->phase.heading.q, sizeof q);
        memcpy(bias, f->phase.heading.gyro_bias_rad_s, sizeof bias);
    }
    sp_quat_to_R(q, R);
    roll = atan2(R[7], R[8]);
    pitch = atan2(-R[6], sqrt(R[7] * R[7] + R[8] * R[8]));
    (void)sp_heading_init(&f->phase.heading, &f->settings.heading_init, f->pole,
                          f->lever_arm_imu_to_prism_m, f->lever_arm_imu_to_poi_m, roll, pitch,
                          bias, f->settings.gravity_m_s2);
    f->searching = 1;
    return SP_OK;
}

sp_status_t sp_eskf_diagnostics(const sp_eskf_t *f, sp_eskf_diag_t *diag)
{
    double R[9];
    mount_rot_t m;
    if (!sp_eskf_initialised(f)) return SP_E_NOT_READY;
    mount_rot(f, cslot_at(f, f->count - 1)->x, &m);
    slot_diag(f, cslot_at(f, f->count - 1), diag, R, &m);
    return SP_OK;
}

double sp_eskf_time_offset_s(const sp_eskf_t *f)
{
    return sp_eskf_initialised(f) ? cslot_at(f, f->count - 1)->x[ITAU] : 0.0;
}

double sp_eskf_time_offset_sigma_s(const sp_eskf_t *f)
{
    if (!sp_eskf_initialised(f) || !f->time_offset) return NAN;
    return sqrt(pdiag(f, cslot_at(f, f->count - 1), f->tau));
}

sp_status_t sp_eskf_poi_n_m(const sp_eskf_t *f, double poi_n_m[3])
{
    const sp_eskf_slot_t *s;
    double R[9], rl[3], L[3];
    int i;
    if (!sp_eskf_initialised(f)) return SP_E_NOT_READY;
    s = cslot_at(f, f->count - 1);
    sp_quat_to_R(s->x + IQ, R);
    lever_imu(f, s->x, f->lever_arm_imu_to_poi_m, L);
    sp_mat3_vec(R, L, rl);
    for (i = 0; i < 3; i++) poi_n_m[i] = s->x[IP + i] + rl[i];
    return SP_OK;
}

sp_status_t sp_eskf_state(const sp_eskf_t *f, double x[23], double *P)
{
    const sp_eskf_slot_t *s;
    if (!sp_eskf_initialised(f)) return SP_E_NOT_READY;
    s = cslot_at(f, f->count - 1);
    memcpy(x, s->x, SP_ESKF_NX * sizeof(double));
    if (P != NULL) sp_sym_unpack(s->P, f->n, f->n, P);
    return SP_OK;
}

void sp_eskf_flush(sp_eskf_t *f)
{
    finalise_all_but_newest(f);
    if (f->count > 0) finalise(f, slot_at(f, 0), 0);
}

sp_status_t sp_eskf_run(sp_eskf_t *f, int64_t n, const double *t_s, const double *gyro_rad_s,
                        const double *accel_m_s2, int64_t m, const double *rts_t_epoch_s,
                        const double *rts_t_arrival_s, const double *rts_D_m,
                        const double *rts_Hz_rad, const double *rts_V_rad,
                        const int64_t *rts_feed_after, const int32_t *rts_from_arrival,
                        double helmert_scale, const double helmert_R[9],
                        const double helmert_t_m[3], sp_eskf_sink_t *sink)
{
    int64_t i, j = 0;
    if (f == NULL || n < 0 || m < 0 || (n > 0 && (t_s == NULL || gyro_rad_s == NULL
                                                  || accel_m_s2 == NULL)))
        return SP_E_ARG;
    if (m > 0 && (rts_t_epoch_s == NULL || rts_t_arrival_s == NULL || rts_D_m == NULL
                  || rts_Hz_rad == NULL || rts_V_rad == NULL || rts_feed_after == NULL
                  || helmert_R == NULL || helmert_t_m == NULL))
        return SP_E_ARG;
    f->sink = sink;
    for (i = 0; i < n; i++) {
        (void)sp_eskf_update_imu(f, t_s[i], gyro_rad_s + 3 * i, accel_m_s2 + 3 * i);
        while (j < m && rts_feed_after[j] <= i) {
            (void)sp_eskf_update_rts(f, rts_t_epoch_s[j], rts_t_arrival_s[j], rts_D_m[j],
                                     rts_Hz_rad[j], rts_V_rad[j], helmert_scale, helmert_R,
                                     helmert_t_m, rts_from_arrival ? rts_from_arrival[j] : 0);
            j++;
        }
    }
    sp_eskf_flush(f);
    f->sink = NULL;
    return SP_OK;
}
