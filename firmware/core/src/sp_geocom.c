/* sp_geocom.c - GeoCOM reply decoder, check for check in the order of sources/geocom.py
 * (parse_reply, then _checked, then each parameter left to right), so the first failing rule,
 * hence the reason, is the same on the board and on the host. */
#include "sp_geocom.h"

#include <stdlib.h>
#include <string.h>

#define MAX_PARAMS 8            /* TMC_GetCoordinate; more parameters are counted, not kept */
#define MAX_NUMBER_CHARS 511    /* a longer number is refused (C only; the host takes any) */
#define MAX_COORDINATE_M 1.0e7
#define ANGLE_TOLERANCE_RAD 1e-9
#define PI 3.141592653589793
#define RC_NO_FULL_CORRECTION 1283
#define RC_ACCURACY_GUARANTEE 1284

typedef struct {
    const char *p;
    size_t n;
} span_t;

static int is_digit(char c) { return c >= '0' && c <= '9'; }

void sp_geocom_default_settings(sp_geocom_settings_t *s)
{
    s->max_distance_m = 5000.0;
    s->require_crc = 0;
}

const char *sp_geocom_reason_name(sp_geocom_reason_t reason)
{
    switch (reason) {
    case SP_GEOCOM_OK: return "ok";
    case SP_GEOCOM_SYNTAX: return "geocom_syntax";
    case SP_GEOCOM_CHECKSUM: return "geocom_checksum";
    case SP_GEOCOM_COM_ERROR: return "geocom_com_error";
    case SP_GEOCOM_RETURN_CODE: return "geocom_return_code";
    case SP_GEOCOM_PARAMETERS: return "geocom_parameters";
    case SP_GEOCOM_RANGE: return "geocom_range";
    case SP_GEOCOM_RPC: return "geocom_rpc";
    }
    return "geocom";
}

static uint16_t crc_update(uint16_t crc, const char *data, size_t len)
{
    size_t i;
    int b;
    for (i = 0; i < len; i++) {
        /* the host encodes its text with "replace": a non-ASCII character counts as '?' */
        unsigned char c = (unsigned char)data[i];
        crc ^= c < 0x80u ? c : (unsigned char)'?';
        for (b = 0; b < 8; b++) crc = (crc & 1u) ? (uint16_t)((crc >> 1) ^ 0xA001u) : (uint16_t)(crc >> 1);
    }
    return crc;
}

uint16_t sp_geocom_crc16_arc(const char *data, size_t len) { return crc_update(0, data, len); }

/* 1 to 5 ASCII digits at p[*i] (regex \d{1,5}); value in *v, *i after them; 0 if none */
static int code_field(const char *p, size_t n, size_t *i, int32_t *v)
{
    size_t k = 0;
    int32_t x = 0;
    while (*i + k < n && k < 6 && is_digit(p[*i + k])) x = x * 10 + (p[*i + k++] - '0');
    if (k == 0 || k > 5) return 0;
    *i += k;
    *v = x;
    return 1;
}

/* [+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d{1,3})? over the whole span */
static int is_double_text(span_t t)
{
    size_t i = 0, d = 0, f = 0, e;
    if (i < t.n && (t.p[i] == '+' || t.p[i] == '-')) i++;
    while (i < t.n && is_digit(t.p[i])) i++, d++;
    if (i < t.n && t.p[i] == '.') {
        i++;
        while (i < t.n && is_digit(t.p[i])) i++, f++;
    }
    if (d == 0 && f == 0) return 0;
    if (i < t.n && (t.p[i] == 'e' || t.p[i] == 'E')) {
        i++;
        if (i < t.n && (t.p[i] == '+' || t.p[i] == '-')) i++;
        for (e = 0; i < t.n && is_digit(t.p[i]); i++) e++;
        if (e == 0 || e > 3) return 0;
    }
    return i == t.n;
}

/* the correctly rounded value of a checked decimal text (as Python's float()): exact
 * integer-times-power-of-ten for up to 2^53 with |exponent| <= 22, else the C library's strtod
 * (correctly rounded in glibc and newlib) on a NUL-terminated copy */
static int double_value(span_t t, double *out)
{
    static const double pow10[] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10,
                                   1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19,
                                   1e20, 1e21, 1e22};
    char buf[MAX_NUMBER_CHARS + 1];
    size_t i = 0;
    int neg = 0, digits = 0, exp10 = 0, eneg = 0, ev = 0;
    uint64_t m = 0;
    if (t.p[i] == '+' || t.p[i] == '-') neg = t.p[i++] == '-';
    for (; i < t.n && (is_digit(t.p[i]) || t.p[i] == '.'); i++) {
        int frac = 0;
        if (t.p[i] == '.') continue;
        {   /* digits after the point lower the exponent */
            const char *dot = memchr(t.p, '.', t.n);
            frac = dot != NULL && t.p + i > dot;
        }
        if (m == 0 && t.p[i] == '0') {
            if (frac) exp10--;
            continue;
        }
        if (digits < 19) {
            m = m * 10u + (uint64_t)(t.p[i] - '0');
            digits++;
            if (frac) exp10--;
        } else {
            digits = 99; /* too many significant digits for the fast path */
        }
    }
    if (i < t.n) { /* exponent */
        i++;
        if (t.p[i] == '+' || t.p[i] == '-') eneg = t.p[i++] == '-';
        for (; i < t.n; i++) ev = ev * 10 + (t.p[i] - '0');
        exp10 += eneg ? -ev : ev;
    }
    if (m == 0) {
        *out = neg ? -0.0 : 0.0;
        return 1;
    }
    if (digits <= 19 && m <= ((uint64_t)1 << 53) && exp10 >= -22 && exp10 <= 22) {
        double v = (double)m;
        v = exp10 < 0 ? v / pow10[-exp10] : v * pow10[exp10];
        *out = neg ? -v : v;
        return 1;
    }
    if (t.n > MAX_NUMBER_CHARS) return 0;
    memcpy(buf, t.p, t.n);
    buf[t.n] = '\0';
    *out = strtod(buf, NULL);
    return 1;
}

static sp_geocom_reason_t parse_double(span_t t, double *out)
{
    if (!is_double_text(t) || !double_value(t, out)) return SP_GEOCOM_PARAMETERS;
    return SP_GEOCOM_OK;
}

/* [+-]?\d{1,19}; a negative non-zero value is a range error (times are >= 0) */
static sp_geocom_reason_t parse_time(span_t t, uint64_t *out)
{
    size_t i = 0, k;
    int neg = 0;
    uint64_t v = 0;
    if (t.n > 0 && (t.p[0] == '+' || t.p[0] == '-')) neg = t.p[i++] == '-';
    if (t.n - i < 1 || t.n - i > 19) return SP_GEOCOM_PARAMETERS;
    for (k = i; k < t.n; k++) {
        if (!is_digit(t.p[k])) return SP_GEOCOM_PARAMETERS;
        v = v * 10u + (uint64_t)(t.p[k] - '0');
    }
    if (neg && v != 0) return SP_GEOCOM_RANGE;
    *out = v;
    return SP_GEOCOM_OK;
}

/* an angle in [0, 2pi); a value printed just past either end is wrapped as Python's % does */
static sp_geocom_reason_t parse_angle(span_t t, double *out)
{
    const double full = 2.0 * PI;
    double v;
    sp_geocom_reason_t r = parse_double(t, &v);
    if (r != SP_GEOCOM_OK) return r;
    if (!(-ANGLE_TOLERANCE_RAD <= v && v < full + ANGLE_TOLERANCE_RAD)) return SP_GEOCOM_RANGE;
    if (v < 0) v = v + full;          /* fmod(v, full) is v; Python adds full */
    else if (v >= full) v = v - full; /* exact (Sterbenz), = fmod(v, full) */
    *out = v;
    return SP_GEOCOM_OK;
}

static sp_geocom_reason_t decode(const char *line, size_t len, int rpc,
                                 const sp_geocom_settings_t *s, sp_geocom_obs_t *out)
{
    size_t n = len, i = 5, crc_start = 0, crc_end = 0, nparams = 0, k;
    span_t param[MAX_PARAMS];
    int has_crc = 0;
    int expected;
    sp_geocom_reason_t r;

    if (rpc == SP_GEOCOM_GET_SIMPLE_MEA) expected = 3;
    else if (rpc == SP_GEOCOM_GET_COORDINATE) expected = 8;
    else return SP_GEOCOM_RPC;
    while (n > 0 && (line[n - 1] == '\r' || line[n - 1] == '\n')) n--;
    if (n < 5 || memcmp(line, "%R1P,", 5) != 0) return SP_GEOCOM_SYNTAX;
    if (!code_field(line, n, &i, &out->rc_com)) return SP_GEOCOM_SYNTAX;
    if (i < n && line[i] == ',') {
        i++;
        if (!code_field(line, n, &i, &out->trid)) return SP_GEOCOM_SYNTAX;
        if (i < n && line[i] == ',') {
            crc_start = i; /* the ",<CRC>" field, left out of the checksum */
            i++;
            if (!code_field(line, n, &i, &out->crc)) return SP_GEOCOM_SYNTAX;
            crc_end = i;
            has_crc = 1;
        }
    }
    if (i >= n || line[i] != ':') return SP_GEOCOM_SYNTAX;
    i++;
    if (!code_field(line, n, &i, &out->rc)) return SP_GEOCOM_SYNTAX;
    if (i < n && line[i] != ',') return SP_GEOCOM_SYNTAX;
    if (!has_crc && s->require_crc) return SP_GEOCOM_CHECKSUM;
    if (has_crc) {
        uint16_t c = crc_update(crc_update(0, line, crc_start), line + crc_end, n - crc_end);
        if ((int32_t)c != out->crc) return SP_GEOCOM_CHECKSUM;
    }
    while (i < n) { /* line[i] == ',': one parameter up to the next ',' or the end */
        size_t start = ++i;
        while (i < n && line[i] != ',') i++;
        if (nparams < MAX_PARAMS) {
            param[nparams].p = line + start;
            param[nparams].n = i - start;
        }
        nparams++;
    }
    if (out->rc_com != 0) {
        out->code = out->rc_com;
        return SP_GEOCOM_COM_ERROR;
    }
    if (out->rc != 0 && out->rc != RC_NO_FULL_CORRECTION && out->rc != RC_ACCURACY_GUARANTEE) {
        out->code = out->rc;
        return SP_GEOCOM_RETURN_CODE;
    }
    if (nparams != (size_t)expected) return SP_GEOCOM_PARAMETERS;
    if (rpc == SP_GEOCOM_GET_SIMPLE_MEA) {
        if ((r = parse_double(param[2], &out->slope_distance_m)) != SP_GEOCOM_OK) return r;
        if (!(0.0 < out->slope_distance_m && out->slope_distance_m <= s->max_distance_m))
            return SP_GEOCOM_RANGE;
        if ((r = parse_angle(param[0], &out->Hz_rad)) != SP_GEOCOM_OK) return r;
        if ((r = parse_angle(param[1], &out->V_rad)) != SP_GEOCOM_OK) return r;
    } else {
        double *lengths[6];
        lengths[0] = &out->E_m;
        lengths[1] = &out->N_m;
        lengths[2] = &out->H_m;
        lengths[3] = &out->E_cont_m;
        lengths[4] = &out->N_cont_m;
        lengths[5] = &out->H_cont_m;
        for (k = 0; k < 8; k++) {
            if (k == 3 || k == 7) {
                r = parse_time(param[k], k == 3 ? &out->time_ms : &out->time_cont_ms);
                if (r != SP_GEOCOM_OK) return r;
            } else {
                double *v = lengths[k < 3 ? k : k - 1];
                if ((r = parse_double(param[k], v)) != SP_GEOCOM_OK) return r;
                if ((*v < 0 ? -*v : *v) > MAX_COORDINATE_M) return SP_GEOCOM_RANGE;
            }
        }
    }
    out->rpc = rpc;
    return SP_GEOCOM_OK;
}

sp_geocom_reason_t sp_geocom_decode(const char *line, size_t len, int rpc,
                                    const sp_geocom_settings_t *s, sp_geocom_obs_t *out)
{
    sp_geocom_reason_t r;
    int32_t code;
    memset(out, 0, sizeof *out);
    out->trid = -1;
    out->crc = -1;
    r = decode(line, len, rpc, s, out);
    if (r != SP_GEOCOM_OK) {
        code = out->code;
        memset(out, 0, sizeof *out);
        out->trid = -1;
        out->crc = -1;
        out->code = code;
    }
    return r;
}
