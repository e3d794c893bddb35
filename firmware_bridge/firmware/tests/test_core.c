/* Unit tests of the bridge core on the host: `make -C firmware_bridge/firmware test`.
 * Time is injected (every call takes now_ns), so the watchdog and the telemetry
 * schedule are tested to the nanosecond without sleeping. The byte layouts are
 * checked against the DBC through cantools in tests/firmware_bridge (pytest). */
#include <stdio.h>
#include <string.h>

#include "bridge.h"
#include "resdob_dbc.h"

static int failures;
static int checks;

#define CHECK(cond)                                                        \
    do {                                                                   \
        checks++;                                                          \
        if (!(cond)) {                                                     \
            failures++;                                                    \
            fprintf(stderr, "%s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #cond); \
        }                                                                  \
    } while (0)

#define MS 1000000LL
#define NEUTRAL_NS (BRIDGE_PULSE_MIN_NS + BRIDGE_PULSE_NS_PER_RAW * RESDOB_SERVO_NEUTRAL_RAW)

static bridge_t b;

static double nan_value(void) {
    volatile double zero = 0.0;
    return zero / zero;
}

static void boot(void) {
    bridge_config_t cfg;
    bridge_default_config(&cfg);
    CHECK(bridge_init(&b, &cfg, 0) == 0);
}

static bridge_frame_t std_frame(uint32_t id, uint8_t dlc, const uint8_t *data) {
    bridge_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.dlc = dlc;
    if (data) {
        memcpy(f.data, data, dlc);
    }
    return f;
}

static bridge_rx_t servo(uint16_t raw, uint8_t counter, int64_t t) {
    uint8_t d[3] = {(uint8_t)(raw >> 8), (uint8_t)raw, counter};
    bridge_frame_t f = std_frame(RESDOB_SERVO_CMD_ID, 3, d);
    return bridge_on_frame(&b, &f, t);
}

static bridge_rx_t estop(uint8_t engaged, uint8_t source, uint8_t reason, int64_t t) {
    uint8_t d[4] = {engaged, source, reason, 0};
    bridge_frame_t f = std_frame(RESDOB_ESTOP_ID, 4, d);
    return bridge_on_frame(&b, &f, t);
}

static int drain(bridge_frame_t *out, int max) {
    int n = 0;
    bridge_frame_t f;
    while (bridge_pop_tx(&b, &f)) {
        if (n < max) {
            out[n] = f;
        }
        n++;
    }
    return n;
}

static void feed_sensors(int64_t t) {
    bridge_set_pose(&b, t, 1.0, -2.0, 0.5);
    bridge_set_twist(&b, t, 0.5, 0.0, 0.1);
    bridge_set_imu(&b, t, 0.1f, 0.0);
}

static void test_servo_mapping(void) {
    CHECK(bridge_steering_to_pulse_ns(0.0) == NEUTRAL_NS);
    CHECK(bridge_steering_to_pulse_ns(1.0) == BRIDGE_PULSE_MIN_NS + 100u * RESDOB_SERVO_MIN_RAW); /* clamp 0.15 */
    CHECK(bridge_steering_to_pulse_ns(-1.0) == BRIDGE_PULSE_MIN_NS + 100u * RESDOB_SERVO_MAX_RAW); /* clamp 0.85 */
    /* 0.1 rad left: -1.2135 * 0.1 + 0.5304 = 0.40905 -> 4090 or 4091 counts of 1e-4 */
    uint32_t p = bridge_steering_to_pulse_ns(0.1);
    CHECK(p == 1409000u || p == 1409100u);
    CHECK(bridge_position_raw_to_pulse_ns(0) == 1150000u);
    CHECK(bridge_position_raw_to_pulse_ns(10000) == 1850000u);
}

static void test_boot_is_neutral_idle(void) {
    boot();
    CHECK(bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    CHECK(bridge_motor_enabled(&b));
    CHECK(bridge_mode(&b, 0) == BRIDGE_MODE_IDLE);
    /* no command yet: the watchdog is not armed, a car on the bench does not latch */
    bridge_tick(&b, 10000 * MS);
    CHECK(!bridge_estop_latched(&b));
}

static void test_invalid_config_fails_closed(void) {
    bridge_config_t cfg;
    bridge_default_config(&cfg);
    cfg.telemetry_period_ns = 0;
    CHECK(bridge_init(&b, &cfg, 0) == -1);
    CHECK(bridge_estop_latched(&b) && !bridge_motor_enabled(&b));
    CHECK(bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    bridge_tick(&b, 0);
    bridge_frame_t out[4];
    CHECK(drain(out, 4) == 0);
    CHECK(estop(0, RESDOB_ESTOP_SOURCE_HOST, 0, 1) == BRIDGE_RX_ACCEPTED);
    CHECK(bridge_estop_latched(&b)); /* cannot be cleared */
    CHECK(bridge_init(&b, NULL, 0) == -1);
}

static void test_servo_command_and_clamp(void) {
    boot();
    CHECK(servo(4000, 0, 1 * MS) == BRIDGE_RX_ACCEPTED);
    CHECK(bridge_servo_pulse_ns(&b) == 1400000u);
    CHECK(servo(100, 1, 2 * MS) == BRIDGE_RX_ACCEPTED); /* below 0.15: clamped, not refused */
    CHECK(bridge_servo_pulse_ns(&b) == 1150000u);
    CHECK(servo(10001, 2, 3 * MS) == BRIDGE_RX_OUT_OF_RANGE); /* position > 1: outside the DBC */
    CHECK(bridge_servo_pulse_ns(&b) == 1150000u);
}

static void test_watchdog_centres_and_latches(void) {
    boot();
    servo(7000, 0, 0);
    int64_t t = 0;
    bridge_frame_t out[8];
    for (; t <= 1000 * MS; t += MS) { /* exactly the timeout: not yet */
        bridge_tick(&b, t);
    }
    drain(out, 8);
    CHECK(!bridge_estop_latched(&b) && bridge_servo_pulse_ns(&b) == 1700000u);
    bridge_tick(&b, 1000 * MS + 1);
    CHECK(bridge_estop_latched(&b) && !bridge_motor_enabled(&b));
    CHECK(bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    CHECK(bridge_estop_reason(&b) == RESDOB_ESTOP_REASON_COMMAND_TIMEOUT);
    CHECK(bridge_mode(&b, 1000 * MS + 1) == BRIDGE_MODE_TIMEOUT);
    CHECK(bridge_stat(&b, BRIDGE_STAT_WATCHDOG_TRIPS) == 1);
    int n = drain(out, 8);
    CHECK(n == 1 && out[0].id == RESDOB_ESTOP_ID && out[0].data[0] == 1 &&
          out[0].data[1] == RESDOB_ESTOP_SOURCE_CAR && out[0].data[2] == RESDOB_ESTOP_REASON_COMMAND_TIMEOUT);
    /* latched: a late SERVO_CMD does not move the servo */
    servo(7000, 1, 1100 * MS);
    CHECK(bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    /* the host clears it; the servo stays neutral until its next command */
    CHECK(estop(0, RESDOB_ESTOP_SOURCE_HOST, 0, 1200 * MS) == BRIDGE_RX_ACCEPTED);
    CHECK(!bridge_estop_latched(&b) && bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    servo(6000, 2, 1210 * MS);
    CHECK(bridge_servo_pulse_ns(&b) == 1600000u);
    /* and the restarted watchdog trips again on the next silence */
    bridge_tick(&b, 2210 * MS);
    CHECK(!bridge_estop_latched(&b));
    bridge_tick(&b, 2210 * MS + 1);
    CHECK(bridge_estop_latched(&b) && bridge_stat(&b, BRIDGE_STAT_WATCHDOG_TRIPS) == 2);
}

static void test_estop_latch_and_clear_rules(void) {
    boot();
    servo(7000, 0, 0);
    CHECK(estop(1, RESDOB_ESTOP_SOURCE_HOST, RESDOB_ESTOP_REASON_STALE_TELEMETRY, MS) == BRIDGE_RX_ACCEPTED);
    CHECK(bridge_estop_latched(&b) && bridge_mode(&b, MS) == BRIDGE_MODE_ESTOP);
    CHECK(bridge_servo_pulse_ns(&b) == NEUTRAL_NS);
    /* only the host may clear */
    estop(0, RESDOB_ESTOP_SOURCE_REMOTE, 0, 2 * MS);
    CHECK(bridge_estop_latched(&b) && bridge_stat(&b, BRIDGE_STAT_ESTOP_CLEARS_REFUSED) == 1);
    estop(0, RESDOB_ESTOP_SOURCE_HOST, 0, 3 * MS);
    CHECK(!bridge_estop_latched(&b) && bridge_stat(&b, BRIDGE_STAT_ESTOP_CLEARS) == 1);
    /* the car's button: latches, announces, and holds against host clears until released */
    bridge_frame_t out[4];
    drain(out, 4);
    bridge_set_estop_button(&b, 4 * MS, true);
    CHECK(bridge_estop_latched(&b) && bridge_estop_reason(&b) == RESDOB_ESTOP_REASON_OPERATOR);
    CHECK(drain(out, 4) == 1 && out[0].data[1] == RESDOB_ESTOP_SOURCE_CAR &&
          out[0].data[2] == RESDOB_ESTOP_REASON_OPERATOR);
    estop(0, RESDOB_ESTOP_SOURCE_HOST, 0, 5 * MS);
    CHECK(bridge_estop_latched(&b));
    bridge_set_estop_button(&b, 6 * MS, false); /* released: still latched until the host clears */
    CHECK(bridge_estop_latched(&b));
    estop(0, RESDOB_ESTOP_SOURCE_HOST, 0, 7 * MS);
    CHECK(!bridge_estop_latched(&b));
    /* an engaged frame from a remote e-stop latches too */
    estop(1, RESDOB_ESTOP_SOURCE_REMOTE, RESDOB_ESTOP_REASON_OPERATOR, 8 * MS);
    CHECK(bridge_estop_latched(&b) && bridge_stat(&b, BRIDGE_STAT_ESTOP_LATCHES) == 3);
}

static void test_rejects(void) {
    boot();
    uint8_t d[8] = {0};
    bridge_frame_t f = std_frame(0x7F0, 1, d);
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_UNKNOWN_ID);
    f = std_frame(RESDOB_POSE_ID, 7, d); /* the car's own telemetry id: not for the bridge */
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_UNKNOWN_ID);
    f = std_frame(RESDOB_SERVO_CMD_ID, 3, d);
    f.flags = BRIDGE_FLAG_EXTENDED; /* right number, wrong id format */
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_UNKNOWN_ID);
    f = std_frame(RESDOB_SERVO_CMD_ID, 2, d);
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_BAD_DLC);
    f = std_frame(RESDOB_SERVO_CMD_ID, 3, d);
    f.flags = BRIDGE_FLAG_REMOTE;
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_REMOTE_FRAME);
    uint8_t bad_reason[4] = {1, 0, 9, 0};
    f = std_frame(RESDOB_ESTOP_ID, 4, bad_reason);
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_OUT_OF_RANGE);
    CHECK(!bridge_estop_latched(&b)); /* an invalid frame is never acted upon */
    f = std_frame(RESDOB_VESC_SET_RPM_ID | 1u, 4, d); /* another VESC's command */
    f.flags = BRIDGE_FLAG_EXTENDED;
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_UNKNOWN_ID);
    CHECK(bridge_stat(&b, BRIDGE_STAT_RX_UNKNOWN_ID) == 4 && bridge_stat(&b, BRIDGE_STAT_RX_BAD_DLC) == 1);
    CHECK(bridge_stat(&b, BRIDGE_STAT_RX_ACCEPTED) == 0);
}

static void test_flood_does_not_hide_commands(void) {
    boot();
    uint8_t d[1] = {0};
    for (int k = 0; k < 5000; k++) {
        bridge_frame_t junk = std_frame(0x7F0, 1, d);
        bridge_on_frame(&b, &junk, k);
        if (k % 1000 == 999) {
            CHECK(servo((uint16_t)(2000 + k), (uint8_t)k, k) == BRIDGE_RX_ACCEPTED);
        }
    }
    CHECK(bridge_stat(&b, BRIDGE_STAT_RX_UNKNOWN_ID) == 5000 && bridge_stat(&b, BRIDGE_STAT_SERVO_CMDS) == 5);
    CHECK(bridge_servo_pulse_ns(&b) == 1000000u + 100u * 6999u);
}

static void test_telemetry_schedule_and_counters(void) {
    boot();
    bridge_frame_t out[8];
    int sets = 0;
    for (int64_t t = 0; t < 6000 * MS; t += MS) {
        feed_sensors(t);
        bridge_tick(&b, t);
        int n = drain(out, 8);
        if (n) {
            CHECK(n == 4 && t % (20 * MS) == 0);
            CHECK(out[0].id == RESDOB_CAR_HEARTBEAT_ID && out[1].id == RESDOB_IMU_ID && out[2].id == RESDOB_POSE_ID &&
                  out[3].id == RESDOB_TWIST_ID);
            uint8_t c = (uint8_t)sets;
            CHECK(out[0].data[0] == c && out[1].data[6] == c && out[2].data[6] == c && out[3].data[6] == c);
            sets++;
        }
    }
    CHECK(sets == 300); /* 50 Hz for 6 s; the counter wrapped past 255 */
    /* a main loop that stalls 100 ms sends one set for the six slots it spans (five skipped), then stays on its grid */
    int64_t t = 6000 * MS + 100 * MS;
    feed_sensors(t);
    bridge_tick(&b, t);
    CHECK(drain(out, 8) == 4);
    CHECK(bridge_next_telemetry_ns(&b) == t + 20 * MS && bridge_stat(&b, BRIDGE_STAT_TELEMETRY_SKIPPED) == 5);
}

static void test_stale_and_invalid_sensors_are_not_sent(void) {
    boot();
    bridge_frame_t out[8];
    bridge_tick(&b, 0); /* nothing measured yet: heartbeat only */
    CHECK(drain(out, 8) == 1 && out[0].id == RESDOB_CAR_HEARTBEAT_ID);
    feed_sensors(0);
    bridge_tick(&b, 60 * MS); /* 60 ms old > 50 ms */
    CHECK(drain(out, 8) == 1 && bridge_stat(&b, BRIDGE_STAT_SENSOR_STALE) >= 6);
    bridge_set_pose(&b, 80 * MS, nan_value(), 0.0, 0.0);
    bridge_set_twist(&b, 80 * MS, 0.0, 0.0, 0.0);
    bridge_set_imu(&b, 80 * MS, 0.0f, nan_value()); /* NaN acceleration: yaw goes out as NaN */
    bridge_tick(&b, 80 * MS);
    int n = drain(out, 8);
    CHECK(n == 3 && out[1].id == RESDOB_IMU_ID && out[2].id == RESDOB_TWIST_ID);
    CHECK(out[1].data[0] == 0x7F && out[1].data[1] == 0xC0); /* float32 quiet NaN */
}

static void test_saturation_and_rounding(void) {
    boot();
    bridge_frame_t out[8];
    bridge_set_pose(&b, 0, 100.0, -100.0, 3.5); /* off the int16 range; theta wraps to 3.5 - 2 pi */
    bridge_set_twist(&b, 0, 0.0005, -0.0015, 0.0025); /* ties round to even, as the host's codec does */
    bridge_set_imu(&b, 0, 99.0f, 0.0);
    bridge_tick(&b, 0);
    CHECK(drain(out, 8) == 4);
    const uint8_t *p = out[2].data;
    CHECK(p[0] == 0x7F && p[1] == 0xFF && p[2] == 0x80 && p[3] == 0x00);
    int16_t th = (int16_t)((p[4] << 8) | p[5]);
    CHECK(th == -27832); /* round((3.5 - 2 pi) / 1e-4) */
    const uint8_t *tw = out[3].data;
    CHECK(tw[0] == 0 && tw[1] == 0 && (int16_t)((tw[2] << 8) | tw[3]) == -2 && tw[4] == 0 && tw[5] == 2);
    CHECK(out[1].data[0] == 0x42 && out[1].data[1] == 0x48); /* yaw clamped to 50.0f */
}

static void test_uart_link(void) {
    boot();
    uint8_t msg[17] = {0xA5, 0x5A, BRIDGE_UART_POSE, 12};
    float v[3] = {1.5f, -0.25f, 0.5f};
    memcpy(msg + 4, v, 12); /* the host running these tests is little-endian, as the link is */
    msg[16] = bridge_crc8(msg + 2, 14);
    uint8_t noise[3] = {0x00, 0xA5, 0x13};
    for (int i = 0; i < 3; i++) {
        bridge_uart_byte(&b, 0, noise[i]);
    }
    for (int i = 0; i < 17; i++) {
        bridge_uart_byte(&b, MS, msg[i]);
    }
    CHECK(bridge_stat(&b, BRIDGE_STAT_UART_FRAMES) == 1);
    msg[5] ^= 1u; /* corrupted payload: refused */
    for (int i = 0; i < 17; i++) {
        bridge_uart_byte(&b, 2 * MS, msg[i]);
    }
    CHECK(bridge_stat(&b, BRIDGE_STAT_UART_FRAMES) == 1 && bridge_stat(&b, BRIDGE_STAT_UART_ERRORS) == 1);
    bridge_tick(&b, 10 * MS);
    bridge_frame_t out[8];
    CHECK(drain(out, 8) == 2 && out[1].id == RESDOB_POSE_ID);
    CHECK(out[1].data[0] == 0x05 && out[1].data[1] == 0xDC); /* x = 1.5 m = 1500 mm */
    CHECK(bridge_crc8((const uint8_t *)"123456789", 9) == 0xF4); /* CRC-8 (SMBus) check value */
}

static void test_modes_follow_the_motor_commands(void) {
    boot();
    uint8_t rpm[4] = {0, 0, 0x08, 0x00};
    bridge_frame_t f = std_frame(RESDOB_VESC_SET_RPM_ID, 4, rpm);
    f.flags = BRIDGE_FLAG_EXTENDED;
    CHECK(bridge_on_frame(&b, &f, 0) == BRIDGE_RX_ACCEPTED);
    CHECK(bridge_mode(&b, 1000 * MS) == BRIDGE_MODE_DRIVING);
    CHECK(bridge_mode(&b, 1000 * MS + 1) == BRIDGE_MODE_TIMEOUT);
    uint8_t hb[2] = {5, 1};
    f = std_frame(RESDOB_HOST_HEARTBEAT_ID, 2, hb);
    bridge_on_frame(&b, &f, 0);
    hb[0] = 7; /* 6 was lost */
    f = std_frame(RESDOB_HOST_HEARTBEAT_ID, 2, hb);
    bridge_on_frame(&b, &f, 0);
    CHECK(bridge_stat(&b, BRIDGE_STAT_HOST_HEARTBEAT_GAPS) == 1);
}

int main(void) {
    test_servo_mapping();
    test_boot_is_neutral_idle();
    test_invalid_config_fails_closed();
    test_servo_command_and_clamp();
    test_watchdog_centres_and_latches();
    test_estop_latch_and_clear_rules();
    test_rejects();
    test_flood_does_not_hide_commands();
    test_telemetry_schedule_and_counters();
    test_stale_and_invalid_sensors_are_not_sent();
    test_saturation_and_rounding();
    test_uart_link();
    test_modes_follow_the_motor_commands();
    printf("bridge core: %d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
