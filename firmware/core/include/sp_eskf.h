/* sp_eskf.h - the error-state Kalman filter of docs/eskf.md, exactly as
 * src/prism_ecu/fusion/eskf.py (+ eskf_core.py, eskf_options.py, eskf_run.py).
 *
 * Nominal state x[23]: quaternion B->N of the IMU axes (0:4), IMU position (4:7) and velocity
 * (7:10) in N, gyro bias (10:13), accelerometer bias (13:16), POI in N (16:19, pole mode), RTS
 * time offset tau (19): true epoch = given epoch + tau, IMU mounting misalignment mu (20:23, a
 * rotation vector: R_cfg = R_imu * Exp(mu)^T, lever arms in IMU axes Exp(mu)^T * L; pole mode
 * with estimate_mount_misalignment). Error state (n = 15, 16, 18, 19, 21 or 22): dtheta
 * (global), dp, dv, dbg, dba, then dc (pole), dtau (when estimated) and dmu.
 *
 * Phases: gyro-bias calibration (the paper's rules, as fusion/acf.py) -> closed-form heading
 * (sp_heading) -> filtering. Delayed RTS updates: the last history_s of samples is kept in a
 * FIXED ring of SP_ESKF_MAX_SLOTS = 36 slots (raw sample, x, packed P, the RTS updates applied
 * there): history_s = 0.3 s at <= 100 Hz (a slot leaves when the next sample is more than
 * history_s newer). At a higher rate the oldest slot is finalised early (history_overflow
 * counted), i.e. the usable history shrinks to 35 sample intervals.
 *
 * Bad input, identical in the Python reference (counted, state untouched):
 *   IMU: NaN/inf -> SP_E_NAN; an axis at or beyond full scale -> SP_E_SATURATED; t not after the
 *   last accepted sample -> SP_E_TIME_BACKWARDS; a gap > max_dt_s -> SP_E_TIME_JUMP (sample used
 *   but the gap is not integrated: while calibrating it is only counted, during the heading
 *   search the calibration restarts, while filtering the history is finalised, the new slot
 *   re-anchors with the last state and the settle timer restarts, so the output is invalid
 *   for settle_s).
 *   RTS: NaN/inf or D <= 0 -> SP_E_NAN (rts_ignored); before calibration -> SP_E_NOT_READY
 *   (rts_ignored); epoch older than the history -> SP_E_TOO_OLD; chi^2 gate -> SP_E_REJECTED.
 * Memory: sizeof(sp_eskf_t) = 108 kB, all inside the struct (no heap; < 3 kB of stack).
 */
#ifndef SP_ESKF_H
#define SP_ESKF_H

#include <stdint.h>

#include "sp_heading.h"
#include "sp_status.h"

/* After a pole_reseed the filter starts with this x the initial tilt sigma (filter.py). */
#define SP_ESKF_RESEED_TILT_FACTOR 10.0
/* pole_reseed: rejections too large for the attitude wait this many rejection_span_s. */
#define SP_ESKF_RESEED_WAIT_SPANS 5.0
/* Vehicle, a forced pull: the position variance is reset to the innovation's square, at least
   this (m^2, 10 mm sigma), before the update (filter.py FORCED_PULL_MIN_VAR_M2). */
#define SP_ESKF_FORCED_PULL_MIN_VAR_M2 1e-4

/* SP_CDEF_BEGIN */
#define SP_ESKF_NX 23
#define SP_ESKF_NE 22
#define SP_ESKF_NPACK 253
#define SP_ESKF_MAX_SLOTS 36
#define SP_ESKF_MAX_RTS 16
#define SP_ESKF_RTS_PER_SLOT 4
#define SP_ESKF_N_DIAG 7
#define SP_ESKF_N_RTS_COLS 11
#define SP_ESKF_MODE_POLE 0
#define SP_ESKF_MODE_VEHICLE 1
#define SP_ESKF_MODE_FREE 2

typedef struct {
    int32_t n_samples;                   /* idle samples averaged, >= 1 (1000) */
    double gyro_motion_threshold_rad_s;  /* 0.01 */
    double gyro_abs_limit_rad_s;         /* 0.05 */
    double accel_motion_threshold_m_s2;  /* 0.1 */
} sp_eskf_calibration_t;

typedef struct {
    double distance_sigma_m;             /* sigma_D = a + b*D: a = 1 mm */
    double distance_sigma_ppm;           /* b = 1.5 ppm */
    double angle_sigma_rad;              /* 1 arcsec on Hz and on V */
} sp_eskf_rts_noise_t;

typedef struct {
    double gyro_noise_rad_s_rthz;        /* 3e-5 */
    double gyro_scale_uncertainty;       /* 1.5e-3 * |w| ... */
    double gyro_scale_correlation_s;     /* ... over 0.5 s */
    double accel_noise_m_s2_rthz;        /* 5e-3 */
    double gyro_bias_rw_rad_s_rts;       /* 5e-7 */
    double accel_bias_rw_m_s2_rts;       /* 2e-3 */
    double poi_rw_m_rts;                 /* 1e-5 */
    double time_offset_rw_s_rts;         /* 1e-4 */
    double mount_rw_rad_rts;             /* 1e-5 (mounting misalignment: random constant) */
} sp_eskf_process_noise_t;

typedef struct {
    double pole_position_m;              /* 5e-4 */
    double pole_velocity_m_s;            /* 5e-3 */
    double vehicle_lateral_m_s;          /* 0.02 */
    double vehicle_vertical_m_s;         /* 0.3 */
    int32_t interval_samples;            /* applied every this many IMU samples, 5 */
} sp_eskf_constraint_noise_t;

typedef struct {
    double tilt_rad;                     /* 2e-3 */
    double heading_factor;               /* closed-form sigma inflated by 2 ... */
    double heading_floor_rad;            /* ... and never below 0.5 deg */
    double position_m;                   /* 0.02 */
    double velocity_m_s;                 /* 0.05 */
    double gyro_bias_rad_s;              /* 1e-5 */
    double accel_bias_m_s2;              /* 0.03 */
    double poi_m;                        /* 0.005 */
    double time_offset_s;                /* 0.05 */
    double mount_rad;                    /* 0.25 deg per axis (vehicle: pitch and yaw) */
    double vehicle_mount_roll_rad;       /* 0.01 deg: vehicle mode, the unobservable roll */
} sp_eskf_initial_t;

typedef struct {
    double heading_sigma_rad;            /* 0.5 deg */
    double poi_sigma_m;                  /* 3e-3 */
    double gyro_bias_sigma_rad_s;        /* 3e-5 */
    double accel_bias_sigma_m_s2;        /* 0.02 */
    double settle_s;                     /* 2 */
} sp_eskf_validity_t;

typedef struct {
    int32_t mode;                        /* SP_ESKF_MODE_* (pole) */
    double gravity_m_s2;                 /* 9.80665 */
    sp_eskf_calibration_t calibration;
    sp_eskf_rts_noise_t rts_noise;
    sp_eskf_process_noise_t process;
    sp_eskf_constraint_noise_t constraints;
    sp_eskf_initial_t initial;
    sp_eskf_validity_t validity;
    sp_heading_settings_t heading_init;
    int32_t estimate_time_offset;        /* 1 */
    int32_t estimate_mount_misalignment; /* 1 (pole mode only) */
    double epoch_jitter_s;               /* 0: sigma (s) of an epoch derived from an arrival time */
    double history_s;                    /* 0.3 */
    double gate_nis;                     /* 16.27 (chi^2_3 at 0.1 %) ... */
    int32_t max_consecutive_rejections;  /* ... but never more than 5 in a row ... */
    double rejection_span_s;             /* ... once that run spans >= 2 s (wrong prism) */
    int32_t pole_reseed;                 /* 1: pole mode re-seeds when the tip moved */
    double max_dt_s;                     /* IMU gap limit, 1 s */
    double gyro_full_scale_rad_s;        /* 300 deg/s (SCH16T-K01) */
    double accel_full_scale_m_s2;        /* 80 m/s^2 */
    int32_t vehicle_mount_states;        /* 0; 1: the mount states in vehicle mode too */
    double pole_reseed_tolerance_m;      /* 0.1: rejected innovations this close agree (reseed) */
    /* vehicle mode: a known IMU mount, ZYX roll, pitch, yaw of the IMU axes against the
     * configured ones (R_mount = Rz Ry Rx, configured -> IMU); each |angle| <= 5 deg; the samples
     * are turned into the configured axes (R_mount v) before use; 0 0 0: none */
    double vehicle_mount_rpy_rad[3];
    /* vehicle mode: the gyro triad's own roll, pitch on top of it (R_gyro = R_mount Ry Rx) */
    double vehicle_gyro_tilt_rad[2];
} sp_eskf_settings_t;

typedef struct {
    uint32_t rts_accepted;
    uint32_t rts_rejected_nis;
    uint32_t rts_too_old;
    uint32_t rts_for_heading;
    uint32_t rts_ignored;
    uint32_t imu_nonfinite;
    uint32_t imu_time_backwards;
    uint32_t imu_time_jump;
    uint32_t imu_saturated;
    uint32_t history_overflow;           /* C only: ring full, a slot inside history_s finalised */
    uint32_t rts_overflow;               /* C only: RTS pool full, update refused */
    uint32_t numeric_failures;           /* C only: singular innovation covariance */
    uint32_t calibration_restarts;
    uint32_t pole_reseeds;               /* pole_reseed: restarts because the tip moved */
} sp_eskf_counters_t;

typedef struct {
    double heading_sigma_rad;
    double tilt_sigma_rad;
    double poi_attitude_sigma_m;
    double time_offset_s;
    double time_offset_sigma_s;          /* 0 when tau is not estimated */
    double gyro_bias_sigma_rad_s;
    double accel_bias_sigma_m_s2;
    int32_t valid;
} sp_eskf_diag_t;

typedef struct {
    int64_t index;                       /* sequence number of the sp_eskf_update_rts call */
    double t_given_s;
    double t_arrival_s;
    double z_n_m[3];
    double cov_n_m2[9];
    double nis;
    int32_t in_use;
    int32_t epoch_from_arrival;          /* the epoch is arrival - latency: epoch_jitter_s applies */
    int32_t reset;                       /* vehicle, a forced pull: position variance reset first */
} sp_eskf_rts_t;

typedef struct {
    int64_t k;                           /* IMU sample index (every sample counts) */
    double t_s;
    double gyro_rad_s[3];
    double accel_m_s2[3];
    double x[SP_ESKF_NX];
    double P[SP_ESKF_NPACK];             /* packed upper triangle of the n x n covariance */
    int32_t n_rts;
    int32_t rts[SP_ESKF_RTS_PER_SLOT];   /* pool indices, in the order applied */
    int32_t suspect;                     /* in a run of rejections / a forced pull: not valid */
} sp_eskf_slot_t;

/* Where finalised samples go (batch runs): rows indexed by k and by the RTS sequence number;
 * any pointer may be NULL. quat[n*4], diag[n*SP_ESKF_N_DIAG], poi[n*3], valid[n],
 * rts_cols[m*SP_ESKF_N_RTS_COLS] (accepted, nis, t_epoch, tau, sigma_tau, roll, pitch, yaw at
 * the epoch, filter POI x, y, z at the epoch). */
typedef struct {
    int64_t n_samples;
    double *quat;
    double *diag;
    double *poi;
    uint8_t *valid;
    int64_t n_rts;
    double *rts_cols;
} sp_eskf_sink_t;

typedef struct {
    double Pw[SP_ESKF_NE * SP_ESKF_NE];  /* unpacked rows of P (propagation: its 15 x 15 block
                                            and A^T; update: the rows H reaches) */
    double A[9 * SP_ESKF_NE];            /* F P[X, X]: rows theta, p, v of Phi P, 16 wide */
    double H[6 * SP_ESKF_NE];            /* measurement Jacobian, m dense rows */
    double HP[6 * SP_ESKF_NE];
    double K[6 * SP_ESKF_NE];            /* H's nonzeros; the gain, transposed (fallback) */
    double M[6 * SP_ESKF_NE];            /* Z = L^-1 H P */
    double S[36];                        /* L (Cholesky of S); S (fallback) */
    double Sinv[36];                     /* 1 / L's diagonal; S^-1 (fallback) */
} sp_eskf_work_t;

typedef union {
    sp_heading_t heading;                /* until the filter starts */
    sp_eskf_work_t work;                 /* once it runs */
} sp_eskf_phase_t;

typedef struct {
    sp_eskf_settings_t settings;
    double lever_arm_imu_to_prism_m[3];
    double lever_arm_imu_to_poi_m[3];
    int32_t pole;
    int32_t time_offset;
    int32_t n;                           /* error-state dimension */
    int32_t tau;                         /* index of dtau */
    int32_t mount;                       /* mounting misalignment estimated */
    int32_t mu;                          /* index of dmu */
    int32_t has_mount_kept;              /* mu and its covariance carried over a restart */
    double mount_kept_mu[3];
    double mount_kept_P[9];
    /* calibration */
    int32_t cal_n;
    double cal_sum_gyro[3];
    double cal_sum_accel[3];
    int32_t calibrated;
    double gyro_bias_rad_s[3];
    double mean_accel_m_s2[3];
    /* phases */
    int32_t searching;                   /* heading search running (phase.heading valid) */
    int32_t started;                     /* filter running (slots, phase.work valid) */
    int32_t has_heading;
    sp_heading_solution_t heading;
    sp_eskf_phase_t phase;
    sp_eskf_slot_t slots[SP_ESKF_MAX_SLOTS];  /* ring, oldest at head */
    int32_t head;
    int32_t count;
    sp_eskf_rts_t rts[SP_ESKF_MAX_RTS];
    int64_t k;
    int32_t has_t_last;
    double t_last_s;
    double t_start_s;
    int32_t rejections;
    double first_rejection_t_s;          /* measurement time of the run's first rejection */
    int64_t n_rts_seen;
    sp_eskf_counters_t counters;
    sp_eskf_sink_t *sink;
    /* a stated heading given before the filter runs (sp_eskf_update_heading) */
    int32_t has_heading_prior;
    double heading_prior_yaw_rad;
    double heading_prior_sigma_rad;
    /* pole_reseed: the coherent part of the current run of rejections */
    double last_y[3];                    /* innovation of the last RTS update tried */
    double tip_y[3];                     /* first innovation of the coherent rejections */
    double tip_t_s;                      /* its measurement time */
    double tip_z[3];                     /* its RTS point */
    double tip_motion_m;                 /* how far the later agreeing points are from it */
    int32_t tip_n;                       /* rejections agreeing with it (0: none) */
    int32_t gap_since_accept;            /* an IMU gap since the last RTS update within the gate */
    int32_t moving;                      /* the last rejection too large for the attitude */
    int32_t suspect;                     /* in a run of rejections: new slots not valid */
    int32_t reseeded;                    /* the next start follows a pole_reseed */
    double last_rejection_t_s;           /* measurement time of the run's last rejection */
    /* settings.vehicle_mount_rpy_rad as a matrix (configured -> IMU axes); has_mount_cfg: not 0 */
    int32_t has_mount_cfg;
    double R_mount_cfg[9];
    double R_gyro_cfg[9];                /* R_mount_cfg Ry Rx of vehicle_gyro_tilt_rad */
} sp_eskf_t;

/* EskfOptions' defaults, exactly. */
void sp_eskf_default_settings(sp_eskf_settings_t *settings);
/* SP_OK if every setting is in range (as EskfOptions/BiasCalibrationParams validate). */
sp_status_t sp_eskf_check_settings(const sp_eskf_settings_t *settings);
/* Validate and start calibrating; SP_E_ARG (f untouched) for bad settings or lever arms. */
sp_status_t sp_eskf_init(sp_eskf_t *f, const sp_eskf_settings_t *settings,
                         const double lever_arm_imu_to_prism_m[3],
                         const double lever_arm_imu_to_poi_m[3]);
/* One IMU sample (body frame, rad/s and m/s^2) at t_s. */
sp_status_t sp_eskf_update_imu(sp_eskf_t *f, double t_s, const double gyro_rad_s[3],
                               const double accel_m_s2[3]);
/* One RTS observation when it arrives: epoch on the IMU clock, polar D (m), Hz, V (rad) and the
 * Helmert RTS -> N (p_N = scale*R*p + t). epoch_from_arrival nonzero: the caller derived the
 * epoch from the arrival time (arrival - latency), so it carries settings.epoch_jitter_s; zero:
 * the instrument measured it. SP_OK when used (heading search or accepted). */
sp_status_t sp_eskf_update_rts(sp_eskf_t *f, double t_epoch_s, double t_arrival_s, double D_m,
                               double Hz_rad, double V_rad, double helmert_scale,
                               const double helmert_R[9], const double helmert_t_m[3],
                               int32_t epoch_from_arrival);
int32_t sp_eskf_initialised(const sp_eskf_t *f);
int32_t sp_eskf_ready(const sp_eskf_t *f);
/* (roll, pitch, yaw) at the newest sample; NaN and SP_E_NOT_READY before the start. */
sp_status_t sp_eskf_attitude_rad(const sp_eskf_t *f, double rpy_rad[3]);
/* Quaternion at t_s from the history (slerp, <= 50 ms extrapolation at the newest end);
 * SP_E_NOT_READY before the start, SP_E_TOO_OLD outside the history. */
sp_status_t sp_eskf_attitude_at(const sp_eskf_t *f, double t_s, double q[4]);
/* Heading set to yaw_rad (tilt kept), its sigma back to the floor, history finalised. */
sp_status_t sp_eskf_reset_yaw(sp_eskf_t *f, double yaw_rad);
/* A heading observation: yaw (ZYX, rad) of the configured axes with its 1-sigma. Before the
 * filter runs it is kept as a prior that starts the filter at the next RTS epoch of the heading
 * search, motion or not; while it runs, a Kalman update at the newest sample (older ones
 * finalised first, as sp_eskf_reset_yaw). SP_E_NAN / SP_E_ARG (sigma <= 0): nothing changed. */
sp_status_t sp_eskf_update_heading(sp_eskf_t *f, double yaw_rad, double sigma_rad);
/* Configuration change: history finalised, heading searched again with the new lever arms
   from the current tilt and gyro bias (calibration kept); SP_E_ARG on NULL / non-finite. */
sp_status_t sp_eskf_restart(sp_eskf_t *f, const double lever_arm_imu_to_prism_m[3],
                            const double lever_arm_imu_to_poi_m[3]);
/* Diagnostics of the newest sample; SP_E_NOT_READY before the start. */
sp_status_t sp_eskf_diagnostics(const sp_eskf_t *f, sp_eskf_diag_t *diag);
double sp_eskf_time_offset_s(const sp_eskf_t *f);
double sp_eskf_time_offset_sigma_s(const sp_eskf_t *f);
/* The filter's own POI p + R*L_poi at the newest sample. */
sp_status_t sp_eskf_poi_n_m(const sp_eskf_t *f, double poi_n_m[3]);
/* Newest nominal state x[23] and the full n x n covariance P[n*n] (row stride n). */
sp_status_t sp_eskf_state(const sp_eskf_t *f, double x[23], double *P);
/* Hand every stored slot to the sink (end of a recording); keeps the newest. */
void sp_eskf_flush(sp_eskf_t *f);
/* A whole recording in one call, as eskf_run.run_eskf: IMU rows t_s[n], gyro[n*3], accel[n*3];
 * RTS rows already in feed order (epoch, arrival, D, Hz, V, feed_after = index of the IMU
 * sample after which each row is fed, from_arrival = sp_eskf_update_rts's epoch_from_arrival,
 * NULL: all measured); finalised outputs go to sink (flushed at the end). */
sp_status_t sp_eskf_run(sp_eskf_t *f, int64_t n, const double *t_s, const double *gyro_rad_s,
                        const double *accel_m_s2, int64_t m, const double *rts_t_epoch_s,
                        const double *rts_t_arrival_s, const double *rts_D_m,
                        const double *rts_Hz_rad, const double *rts_V_rad,
                        const int64_t *rts_feed_after, const int32_t *rts_from_arrival,
                        double helmert_scale, const double helmert_R[9],
                        const double helmert_t_m[3], sp_eskf_sink_t *sink);
/* SP_CDEF_END */

#endif /* SP_ESKF_H */
