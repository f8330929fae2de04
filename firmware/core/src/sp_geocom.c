/* sp_geocom.c - GeoCOM reply decoder, check for check in the order of sources/geocom.py
 * (parse_reply, then _checked, then each parameter left to right), so the first failing rule,
 * hence the reason, is the same on the board and on the host. */
#include "sp_geocom.h"

#include <string.h>

#define MAX_PARAMS 8            /* TMC_GetCoordinate; more parameters are counted, not kept */
#define MAX_SIG_DIGITS 40       /* more significant digits: refused (C only; the host takes any) */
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

/* ---- decimal text -> the nearest double, as Python's float() (correctly rounded) ----------
 * Exact for up to 15 digits and |exponent| <= 22 (one rounding of exact operands), else an
 * estimate corrected one unit in the last place at a time by exact comparisons of the decimal
 * value with the midpoints between neighbouring doubles (big integers in fixed arrays, no libc
 * strtod: newlib's allocates). */
#define BIG_WORDS 48 /* 1536 bits: M * 10^364 or M * 2^1075 with M < 10^MAX_SIG_DIGITS */

typedef struct {
    uint32_t w[BIG_WORDS];
    int n;
} big_t;

static void big_set(big_t *b, uint64_t v)
{
    b->n = 0;
    while (v != 0) {
        b->w[b->n++] = (uint32_t)v;
        v >>= 32;
    }
}

static void big_mul_add(big_t *b, uint32_t m, uint32_t a)
{
    uint64_t carry = a;
    int i;
    for (i = 0; i < b->n; i++) {
        uint64_t t = (uint64_t)b->w[i] * m + carry;
        b->w[i] = (uint32_t)t;
        carry = t >> 32;
    }
    if (carry != 0 && b->n < BIG_WORDS) b->w[b->n++] = (uint32_t)carry;
}

static void big_mul_pow10(big_t *b, int e)
{
    uint32_t p = 1;
    for (; e >= 9; e -= 9) big_mul_add(b, 1000000000u, 0);
    while (e-- > 0) p *= 10u;
    if (p != 1) big_mul_add(b, p, 0);
}

static void big_shl(big_t *b, int s)
{
    int words = s / 32, bits = s % 32, i, n = b->n;
    if (n == 0) return;
    if (n + words + 1 > BIG_WORDS) n = BIG_WORDS - words - 1; /* cannot happen within limits */
    b->w[n + words] = 0;
    for (i = n - 1; i >= 0; i--) {
        uint32_t v = b->w[i];
        if (bits != 0) {
            b->w[i + words + 1] |= v >> (32 - bits);
            b->w[i + words] = v << bits;
        } else {
            b->w[i + words] = v;
        }
    }
    for (i = 0; i < words; i++) b->w[i] = 0;
    b->n = n + words + 1;
}

static int big_cmp(big_t *a, big_t *b)
{
    int i;
    while (a->n > 0 && a->w[a->n - 1] == 0) a->n--;
    while (b->n > 0 && b->w[b->n - 1] == 0) b->n--;
    if (a->n != b->n) return a->n < b->n ? -1 : 1;
    for (i = a->n - 1; i >= 0; i--)
        if (a->w[i] != b->w[i]) return a->w[i] < b->w[i] ? -1 : 1;
    return 0;
}

/* sign of digits * 10^e - c * 2^s */
static int cmp_decimal(const char *dig, int nd, int e, uint64_t c, int s)
{
    big_t l, r;
    int i;
    big_set(&l, 0);
    for (i = 0; i < nd; i++) {
        if (l.n == 0) big_set(&l, (uint64_t)(dig[i] - '0'));
        else big_mul_add(&l, 10u, (uint32_t)(dig[i] - '0'));
    }
    big_set(&r, c);
    if (e >= 0) big_mul_pow10(&l, e);
    else big_mul_pow10(&r, -e);
    if (s >= 0) big_shl(&r, s);
    else big_shl(&l, -s);
    return big_cmp(&l, &r);
}

static double from_bits(uint64_t u)
{
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

/* the nearest double (ties to even) to digits * 10^e, from an estimate within a few units */
static double refine(const char *dig, int nd, int e, double x)
{
    uint64_t u;
    int iter;
    memcpy(&u, &x, sizeof u);
    if (u >= 0x7FF0000000000000u) u = 0x7FEFFFFFFFFFFFFFu; /* overflowed estimate: from DBL_MAX */
    for (iter = 0; iter < 4096; iter++) {
        int expf = (int)(u >> 52), k, c;
        uint64_t f = u & 0x000FFFFFFFFFFFFFu;
        if (expf == 0x7FF) break; /* stepped past DBL_MAX: infinity */
        if (expf == 0) k = -1074;
        else {
            f |= (uint64_t)1 << 52;
            k = expf - 1075;
        }
        c = cmp_decimal(dig, nd, e, 2 * f + 1, k - 1); /* the midpoint above */
        if (c > 0 || (c == 0 && (f & 1u))) {
            u++;
            continue;
        }
        if (u == 0) break;
        if (f == (uint64_t)1 << 52 && expf > 1) c = cmp_decimal(dig, nd, e, 4 * f - 1, k - 2);
        else c = cmp_decimal(dig, nd, e, 2 * f - 1, k - 1); /* the midpoint below */
        if (c < 0 || (c == 0 && (f & 1u))) {
            u--;
            continue;
        }
        break;
    }
    return from_bits(u);
}

static int double_value(span_t t, double *out)
{
    static const double pow10[] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10,
                                   1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19,
                                   1e20, 1e21, 1e22};
    char dig[MAX_SIG_DIGITS];
    size_t i = 0;
    int neg = 0, nd = 0, pending_zeros = 0, frac = 0, e = 0, ev = 0, eneg = 0, mag, k;
    uint64_t m = 0;
    double x;
    if (t.p[i] == '+' || t.p[i] == '-') neg = t.p[i++] == '-';
    for (; i < t.n && (is_digit(t.p[i]) || t.p[i] == '.'); i++) {
        if (t.p[i] == '.') {
            frac = 1;
            continue;
        }
        if (frac) e--;
        if (t.p[i] == '0') {
            if (nd > 0) pending_zeros++;
            continue;
        }
        if (nd + pending_zeros + 1 > MAX_SIG_DIGITS) return 0;
        while (pending_zeros > 0) dig[nd++] = '0', pending_zeros--;
        dig[nd++] = t.p[i];
    }
    e += pending_zeros; /* trailing zeros of the digits */
    if (i < t.n) {      /* exponent, at most 3 digits (checked) */
        i++;
        if (t.p[i] == '+' || t.p[i] == '-') eneg = t.p[i++] == '-';
        for (; i < t.n; i++) ev = ev * 10 + (t.p[i] - '0');
        e += eneg ? -ev : ev;
    }
    mag = nd + e; /* 10^(mag-1) <= value < 10^mag */
    if (nd == 0 || mag < -324) x = 0.0;        /* below half the least subnormal */
    else if (mag > 310) x = from_bits(0x7FF0000000000000u); /* infinity */
    else {
        for (k = 0; k < nd && k < 19; k++) m = m * 10u + (uint64_t)(dig[k] - '0');
        if (nd <= 15 && e >= -22 && e <= 22) {
            x = (double)m;
            x = e < 0 ? x / pow10[-e] : x * pow10[e];
        } else {
            int se = e + (nd - k); /* the scale of the 19-digit prefix */
            x = (double)m;
            for (; se > 22; se -= 22) x *= 1e22;
            for (; se < -22; se += 22) x /= 1e22;
            x = se < 0 ? x / pow10[-se] : x * pow10[se];
            x = refine(dig, nd, e, x);
        }
    }
    *out = neg ? -x : x;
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
