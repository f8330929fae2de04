/* sp_geocom.h - GeoCOM ASCII replies (%R1P,...) of TMC_GetSimpleMea / TMC_GetCoordinate.
 *
 * The MCU-side twin of src/prism_ecu/sources/geocom.py (parse_reply, decode_simple_mea,
 * decode_coordinate): grammar %R1P,<RC_COM>[,<TrId>[,<CRC>]]:<RC>[,<P0>,...] (Leica GeoCOM
 * Reference Manual TPS1200/TS30 v1.50 p.8), CRC-16/ARC over the line without its ",<CRC>" field
 * (as geocompy computes it), data-carrying warnings 1283/1284 accepted, the same ranges and the
 * same rejection reasons in the same order of checks (tests/native/test_geocom_parity.py feeds
 * the same lines to both). Input: one line of 7-bit ASCII, trailing CR/LF allowed; no malloc.
 */
#ifndef SP_GEOCOM_H
#define SP_GEOCOM_H

#include <stddef.h>
#include <stdint.h>

/* SP_CDEF_BEGIN */
#define SP_GEOCOM_GET_SIMPLE_MEA 2108 /* TMC_GetSimpleMea -> Hz, V, SD */
#define SP_GEOCOM_GET_COORDINATE 2082 /* TMC_GetCoordinate -> E,N,H,t, E,N,H,t (continuous) */

typedef enum {
    SP_GEOCOM_OK = 0,
    SP_GEOCOM_SYNTAX = 1,      /* "geocom_syntax": not a %R1P,...:... reply */
    SP_GEOCOM_CHECKSUM = 2,    /* "geocom_checksum": CRC wrong, or missing while required */
    SP_GEOCOM_COM_ERROR = 3,   /* "geocom_com_error": RC_COM != 0 (code in out->code) */
    SP_GEOCOM_RETURN_CODE = 4, /* "geocom_return_code": RC not OK nor a warning (out->code) */
    SP_GEOCOM_PARAMETERS = 5,  /* "geocom_parameters": parameter count, or not a number */
    SP_GEOCOM_RANGE = 6,       /* "geocom_range": angle, distance, coordinate or time range */
    SP_GEOCOM_RPC = 7          /* "geocom_rpc": rpc is not one of the two above (C only) */
} sp_geocom_reason_t;

typedef struct {
    double max_distance_m; /* TMC_GetSimpleMea slope distance bound, (0, max] */
    int require_crc;       /* 1: the instrument is in checksum mode, a reply without CRC fails */
} sp_geocom_settings_t;

typedef struct {
    int rpc;                   /* the RPC decoded, 0 when rejected */
    int32_t rc_com, rc, code;  /* codes; code = the failing code on COM_ERROR / RETURN_CODE */
    int32_t trid, crc;         /* -1 when absent */
    double Hz_rad, V_rad, slope_distance_m;      /* TMC_GetSimpleMea */
    double E_m, N_m, H_m, E_cont_m, N_cont_m, H_cont_m; /* TMC_GetCoordinate */
    uint64_t time_ms, time_cont_ms;             /* TMC_GetCoordinate, instrument clock */
} sp_geocom_obs_t;

void sp_geocom_default_settings(sp_geocom_settings_t *s);
/* CRC-16/ARC (poly 0xA001 reflected, init 0) of `len` bytes. */
uint16_t sp_geocom_crc16_arc(const char *data, size_t len);
/* Decode one reply of `len` bytes as the reply of `rpc`. SP_GEOCOM_OK fills `out`; any other
 * reason zeroes `out` (trid, crc -1) except `code` on COM_ERROR / RETURN_CODE, and says why. */
sp_geocom_reason_t sp_geocom_decode(const char *line, size_t len, int rpc,
                                    const sp_geocom_settings_t *s, sp_geocom_obs_t *out);
const char *sp_geocom_reason_name(sp_geocom_reason_t reason);
/* SP_CDEF_END */

#endif /* SP_GEOCOM_H */
