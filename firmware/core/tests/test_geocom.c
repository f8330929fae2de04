/* test_geocom.c - the GeoCOM reply decoder on the target too: the documented replies
 * (docs/rts_input.md, tests/sources/test_geocom.py) and one line per rejection reason.
 * Full parity with sources/geocom.py: tests/native/test_geocom_parity.py. */
#include <string.h>

#include "sp_geocom.h"
#include "sp_test.h"

static sp_geocom_reason_t decode(const char *line, int rpc, int require_crc, sp_geocom_obs_t *o)
{
    sp_geocom_settings_t s;
    sp_geocom_default_settings(&s);
    s.require_crc = require_crc;
    return sp_geocom_decode(line, strlen(line), rpc, &s, o);
}

SP_TEST(test_crc16_arc_check_value)
{
    SP_CHECK_INT(sp_geocom_crc16_arc("123456789", 9), 0xBB3D); /* CRC-16/ARC check value */
}

SP_TEST(test_documented_simple_mea)
{
    sp_geocom_obs_t o;
    /* geocompy's answer to %R1Q,2108,6:1000,1 */
    SP_CHECK_INT(decode("%R1P,0,6:0,1.939234567,1.415678901,12.3456", 2108, 0, &o), SP_GEOCOM_OK);
    SP_CHECK_INT(o.rpc, 2108);
    SP_CHECK(o.Hz_rad == 1.939234567 && o.V_rad == 1.415678901 && o.slope_distance_m == 12.3456);
    SP_CHECK_INT(o.trid, 6);
    SP_CHECK_INT(o.crc, -1);
    SP_CHECK_INT(o.rc, 0);
    SP_CHECK_INT(decode("%R1P,0:0,0.5,1.5,10.0\r\n", 2108, 0, &o), SP_GEOCOM_OK);
    SP_CHECK(o.Hz_rad == 0.5 && o.V_rad == 1.5 && o.slope_distance_m == 10.0);
    SP_CHECK_INT(o.trid, -1);
    /* a warning carries valid data; a printed 2pi rounded up wraps to ~0 */
    SP_CHECK_INT(decode("%R1P,0,7,44066:1283,1.0,1.5,20.25", 2108, 1, &o), SP_GEOCOM_OK);
    SP_CHECK_INT(o.rc, 1283);
    SP_CHECK_INT(o.crc, 44066);
    SP_CHECK_INT(decode("%R1P,0,0:0,6.2831853072,1.5,2.0", 2108, 0, &o), SP_GEOCOM_OK);
    SP_CHECK(o.Hz_rad >= 0 && o.Hz_rad < 1e-9);
}

SP_TEST(test_documented_coordinate)
{
    sp_geocom_obs_t o;
    SP_CHECK_INT(decode("%R1P,0,3:0,691234.5678,5334567.8901,512.3456,123456789,691234.5700,"
                        "5334567.8899,512.3457,123456799", 2082, 0, &o), SP_GEOCOM_OK);
    SP_CHECK_INT(o.rpc, 2082);
    SP_CHECK(o.E_m == 691234.5678 && o.N_m == 5334567.8901 && o.H_m == 512.3456);
    SP_CHECK(o.E_cont_m == 691234.57 && o.N_cont_m == 5334567.8899 && o.H_cont_m == 512.3457);
    SP_CHECK(o.time_ms == 123456789u && o.time_cont_ms == 123456799u);
}

SP_TEST(test_every_reason)
{
    sp_geocom_obs_t o;
    SP_CHECK_INT(decode("%R1Q,2108:1000,1", 2108, 0, &o), SP_GEOCOM_SYNTAX);
    SP_CHECK_INT(decode("%R1P,0,0;0,1,1,1", 2108, 0, &o), SP_GEOCOM_SYNTAX);
    SP_CHECK_INT(decode(" %R1P,0,0:0,1,1,1", 2108, 0, &o), SP_GEOCOM_SYNTAX);
    SP_CHECK_INT(decode("%R1P,123456,0:0,1,1,1", 2108, 0, &o), SP_GEOCOM_SYNTAX);
    SP_CHECK_INT(decode("%R1P,0,1,11263:0,1.0,1.5,20.009", 2108, 1, &o), SP_GEOCOM_OK);
    SP_CHECK_INT(decode("%R1P,0,1,11263:0,1.0,1.5,20.0", 2108, 1, &o), SP_GEOCOM_CHECKSUM);
    SP_CHECK_INT(decode("%R1P,0,1:0,1.0,1.5,20.009", 2108, 1, &o), SP_GEOCOM_CHECKSUM);
    SP_CHECK_INT(decode("%R1P,3077,0:0,1.0,1.5,20.0", 2108, 0, &o), SP_GEOCOM_COM_ERROR);
    SP_CHECK_INT(o.code, 3077);
    SP_CHECK_INT(decode("%R1P,0,0:8710,1.0,1.5,20.0", 2108, 0, &o), SP_GEOCOM_RETURN_CODE);
    SP_CHECK_INT(o.code, 8710);
    SP_CHECK_INT(decode("%R1P,0,0:0,1.0,1.5", 2108, 0, &o), SP_GEOCOM_PARAMETERS);
    SP_CHECK_INT(decode("%R1P,0,0:0,nan,1.5,2.0", 2108, 0, &o), SP_GEOCOM_PARAMETERS);
    SP_CHECK_INT(decode("%R1P,0,0:0,1.0,1.5,2.0e", 2108, 0, &o), SP_GEOCOM_PARAMETERS);
    SP_CHECK_INT(decode("%R1P,0,0:0,1.0,1.5,5000.1", 2108, 0, &o), SP_GEOCOM_RANGE);
    SP_CHECK_INT(decode("%R1P,0,0:0,1.0,1.5,1e999", 2108, 0, &o), SP_GEOCOM_RANGE);
    SP_CHECK_INT(decode("%R1P,0,0:0,-0.1,1.5,2.0", 2108, 0, &o), SP_GEOCOM_RANGE);
    SP_CHECK_INT(decode("%R1P,0,0:0,1,2,3,-4,5,6,7,8", 2082, 0, &o), SP_GEOCOM_RANGE);
    SP_CHECK_INT(decode("%R1P,0,0:0,1,2,3e7,4,5,6,7,8", 2082, 0, &o), SP_GEOCOM_RANGE);
    SP_CHECK_INT(decode("%R1P,0,0:0,1,2,3,4.5,5,6,7,8", 2082, 0, &o), SP_GEOCOM_PARAMETERS);
    SP_CHECK_INT(decode("%R1P,0,0:0,1.0,1.5,2.0", 1, 0, &o), SP_GEOCOM_RPC);
    SP_CHECK_INT(o.rpc, 0);
    SP_CHECK(strcmp(sp_geocom_reason_name(SP_GEOCOM_RANGE), "geocom_range") == 0);
}

SP_TEST_MAIN("test_geocom", SP_CASE(test_crc16_arc_check_value), SP_CASE(test_documented_simple_mea),
             SP_CASE(test_documented_coordinate), SP_CASE(test_every_reason))
