/* resdob car-side CAN bridge: the hardware-independent core (see bridge.h). */
#include "bridge.h"

#include "resdob_dbc.h"

#define PI 3.14159265358979323846
#define NEUTRAL_RAW ((uint16_t)RESDOB_SERVO_NEUTRAL_RAW)

static const char *const STAT_NAMES[BRIDGE_STAT_COUNT] = {
    "rx_accepted",      "rx_unknown_id",     "rx_bad_dlc",
    "rx_out_of_range",  "rx_remote_frame",   "servo_cmds",
    "motor_cmds",       "host_heartbeats",   "host_heartbeat_gaps",
    "estop_latches",    "estop_clears",      "estop_clears_refused",
    "watchdog_trips",   "telemetry_sets",    "telemetry_skipped",
    "sensor_stale",     "sensor_invalid",    "tx_frames",
    "tx_overflow",      "uart_frames",       "uart_errors",
};

/* The same strings as resdob.firmware_bridge.codec's reject reasons. */
static const char *const RX_NAMES[BRIDGE_RX_COUNT] = {
    "accepted", "unknown_id", "bad_dlc", "out_of_range", "remote_frame",
};

/* --- numerics (no libm) ------------------------------------------------------------- */

static bool finite(double v) { return v >= -1.7976931348623157e308 && v <= 1.7976931348623157e308; }

/* Nearest integer, ties to even: Python's round(), which the host-side codec uses. */
static int64_t round_half_even(double q) {
    int64_t t = (int64_t)q;
    double frac = q - (double)t;
    if (frac > 0.5 || (frac == 0.5 && (t & 1))) {
        t += 1;
    } else if (frac < -0.5 || (frac == -0.5 && (t & 1))) {
        t -= 1;
    }
    return t;
}

/* Raw value of a physical one, saturated to the range the host accepts (the codec's rounding). */
static int64_t to_raw(double v, double scale, double offset, int64_t lo, int64_t hi) {
    double q = (v - offset) / scale;
    if (q <= (double)lo) {
        return lo;
    }
    if (q >= (double)hi) {
        return hi;
    }
    return round_half_even(q);
}

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static double wrap_angle(double th) {
    while (th > PI) {
        th -= 2.0 * PI;
    }
    while (th < -PI) {
        th += 2.0 * PI;
    }
    return th;
}

typedef union {
    float f;
    uint32_t u;
} f32_bits;

/* --- byte packing (every DBC signal is byte-aligned big-endian; the generator checks) -- */

static void put_be(uint8_t *d, unsigned byte, unsigned bits, int64_t raw) {
    uint32_t u = (uint32_t)raw;
    for (unsigned i = 0; i < bits / 8u; i++) {
        d[byte + i] = (uint8_t)(u >> (bits - 8u * (i + 1u)));
    }
}

static int64_t get_be(const uint8_t *d, unsigned byte, unsigned bits, bool is_signed) {
    uint32_t u = 0;
    for (unsigned i = 0; i < bits / 8u; i++) {
        u = (u << 8) | d[byte + i];
    }
    if (is_signed && bits < 32u && (u >> (bits - 1u)) & 1u) {
        return (int64_t)u - ((int64_t)1 << bits);
    }
    if (is_signed && bits == 32u) {
        return (int64_t)(int32_t)u;
    }
    return (int64_t)u;
}

#define GET(f, MSG, SIG) \
    get_be((f)->data, RESDOB_##MSG##_##SIG##_BYTE, RESDOB_##MSG##_##SIG##_BITS, RESDOB_##MSG##_##SIG##_SIGNED)
#define IN_RANGE(raw, MSG, SIG) ((raw) >= RESDOB_##MSG##_##SIG##_RAW_MIN && (raw) <= RESDOB_##MSG##_##SIG##_RAW_MAX)
#define PUT(d, MSG, SIG, raw) \
    put_be((d), RESDOB_##MSG##_##SIG##_BYTE, RESDOB_##MSG##_##SIG##_BITS, (int64_t)(raw))
#define PUT_PHYS(d, MSG, SIG, v)                                                                                   \
    PUT(d, MSG, SIG,                                                                                               \
        to_raw((v), RESDOB_##MSG##_##SIG##_SCALE, RESDOB_##MSG##_##SIG##_OFFSET, RESDOB_##MSG##_##SIG##_RAW_MIN, \
               RESDOB_##MSG##_##SIG##_RAW_MAX))

/* --- public helpers ------------------------------------------------------------------ */

size_t bridge_sizeof(void) { return sizeof(bridge_t); }
int bridge_stat_count(void) { return (int)BRIDGE_STAT_COUNT; }

const char *bridge_stat_name(int which) {
    return (which >= 0 && which < (int)BRIDGE_STAT_COUNT) ? STAT_NAMES[which] : "";
}

const char *bridge_rx_name(int result) { return (result >= 0 && result < (int)BRIDGE_RX_COUNT) ? RX_NAMES[result] : ""; }

uint32_t bridge_position_raw_to_pulse_ns(uint16_t raw) {
    uint16_t r = raw < RESDOB_SERVO_MIN_RAW ? (uint16_t)RESDOB_SERVO_MIN_RAW
                                            : (raw > RESDOB_SERVO_MAX_RAW ? (uint16_t)RESDOB_SERVO_MAX_RAW : raw);
    return BRIDGE_PULSE_MIN_NS + BRIDGE_PULSE_NS_PER_RAW * (uint32_t)r;
}

uint32_t bridge_steering_to_pulse_ns(double steer_rad) {
    double pos = finite(steer_rad) ? RESDOB_SERVO_GAIN * steer_rad + RESDOB_SERVO_OFFSET : RESDOB_SERVO_OFFSET;
    int64_t raw = to_raw(pos, RESDOB_SERVO_CMD_POSITION_SCALE, 0.0, RESDOB_SERVO_MIN_RAW, RESDOB_SERVO_MAX_RAW);
    return bridge_position_raw_to_pulse_ns((uint16_t)raw);
}

static uint8_t crc8_update(uint8_t crc, const uint8_t *data, size_t n) {
    for (size_t i = 0; i < n; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++) {
            crc = (uint8_t)((crc & 0x80u) ? ((unsigned)crc << 1) ^ 0x07u : ((unsigned)crc << 1));
        }
    }
    return crc;
}

uint8_t bridge_crc8(const uint8_t *data, size_t n) { return crc8_update(0, data, n); }

/* --- state --------------------------------------------------------------------------- */

static void zero(bridge_t *b) {
    uint8_t *p = (uint8_t *)b;
    for (size_t i = 0; i < sizeof *b; i++) {
        p[i] = 0;
    }
}

void bridge_default_config(bridge_config_t *cfg) {
    cfg->telemetry_period_ns = 20000000;
    cfg->watchdog_ns = 1000000000;
    cfg->vesc_timeout_ns = 1000000000;
    cfg->sensor_timeout_ns = 50000000;
    cfg->controller_id = 0;
}

int bridge_init(bridge_t *b, const bridge_config_t *cfg, int64_t now_ns) {
    zero(b);
    b->servo_raw = NEUTRAL_RAW;
    /* an invalid config leaves a latched bridge: neutral servo, motor relay open, nothing sent */
    b->latched = true;
    b->estop_source = RESDOB_ESTOP_SOURCE_CAR;
    b->estop_reason = RESDOB_ESTOP_REASON_FAULT;
    b->button_held = true;
    if (cfg == 0 || cfg->telemetry_period_ns < 1000000 || cfg->telemetry_period_ns > 1000000000 ||
        cfg->watchdog_ns < 1000000 || cfg->watchdog_ns > 10000000000LL || cfg->vesc_timeout_ns <= 0 ||
        cfg->sensor_timeout_ns <= 0) {
        b->next_telemetry_ns = INT64_MAX;
        return -1;
    }
    b->cfg = *cfg;
    b->latched = false;
    b->button_held = false;
    b->estop_reason = RESDOB_ESTOP_REASON_NONE;
    b->next_telemetry_ns = now_ns;
    return 0;
}

static void push(bridge_t *b, const bridge_frame_t *f) {
    if (b->tx_count >= BRIDGE_TX_QUEUE) {
        b->stats[BRIDGE_STAT_TX_OVERFLOW]++;
        return;
    }
    b->tx[(b->tx_head + b->tx_count) % BRIDGE_TX_QUEUE] = *f;
    b->tx_count++;
}

bool bridge_pop_tx(bridge_t *b, bridge_frame_t *out) {
    if (b->tx_count == 0) {
        return false;
    }
    *out = b->tx[b->tx_head];
    b->tx_head = (uint8_t)((b->tx_head + 1u) % BRIDGE_TX_QUEUE);
    b->tx_count--;
    b->stats[BRIDGE_STAT_TX_FRAMES]++;
    return true;
}

static bridge_frame_t frame(uint32_t id, uint8_t dlc) {
    bridge_frame_t f;
    f.id = id;
    f.dlc = dlc;
    f.flags = 0;
    for (unsigned i = 0; i < 8u; i++) {
        f.data[i] = 0;
    }
    return f;
}

static void send_estop(bridge_t *b, uint8_t reason) {
    bridge_frame_t f = frame(RESDOB_ESTOP_ID, RESDOB_ESTOP_DLC);
    PUT(f.data, ESTOP, ENGAGED, 1);
    PUT(f.data, ESTOP, SOURCE, RESDOB_ESTOP_SOURCE_CAR);
    PUT(f.data, ESTOP, REASON, reason);
    PUT(f.data, ESTOP, COUNTER, b->counter);
    push(b, &f);
}

static void latch(bridge_t *b, uint8_t source, uint8_t reason) {
    if (b->latched) {
        return;
    }
    b->latched = true;
    b->latched_by_watchdog = reason == RESDOB_ESTOP_REASON_COMMAND_TIMEOUT && source == RESDOB_ESTOP_SOURCE_CAR;
    b->estop_source = source;
    b->estop_reason = reason;
    b->servo_raw = NEUTRAL_RAW;
    b->stats[BRIDGE_STAT_ESTOP_LATCHES]++;
}

/* --- receive ------------------------------------------------------------------------- */

typedef enum { MSG_NONE, MSG_RPM, MSG_BRAKE, MSG_ESTOP, MSG_SERVO, MSG_HOST_HB } msg_t;

static msg_t lookup(const bridge_t *b, const bridge_frame_t *f, uint8_t *dlc) {
    bool ext = (f->flags & BRIDGE_FLAG_EXTENDED) != 0;
    uint32_t cid = b->cfg.controller_id;
    if (ext) {
        if (f->id == (RESDOB_VESC_SET_RPM_ID | cid)) {
            *dlc = RESDOB_VESC_SET_RPM_DLC;
            return MSG_RPM;
        }
        if (f->id == (RESDOB_VESC_SET_CURRENT_BRAKE_ID | cid)) {
            *dlc = RESDOB_VESC_SET_CURRENT_BRAKE_DLC;
            return MSG_BRAKE;
        }
        return MSG_NONE;
    }
    switch (f->id) {
    case RESDOB_ESTOP_ID:
        *dlc = RESDOB_ESTOP_DLC;
        return MSG_ESTOP;
    case RESDOB_SERVO_CMD_ID:
        *dlc = RESDOB_SERVO_CMD_DLC;
        return MSG_SERVO;
    case RESDOB_HOST_HEARTBEAT_ID:
        *dlc = RESDOB_HOST_HEARTBEAT_DLC;
        return MSG_HOST_HB;
    default:
        return MSG_NONE;
    }
}

static bridge_rx_t validate(const bridge_t *b, const bridge_frame_t *f, msg_t *msg) {
    uint8_t dlc = 0;
    if (f->flags & BRIDGE_FLAG_REMOTE) {
        return BRIDGE_RX_REMOTE_FRAME;
    }
    *msg = lookup(b, f, &dlc);
    if (*msg == MSG_NONE) {
        return BRIDGE_RX_UNKNOWN_ID;
    }
    if (f->dlc != dlc) {
        return BRIDGE_RX_BAD_DLC;
    }
    bool ok = true;
    switch (*msg) {
    case MSG_RPM:
        ok = IN_RANGE(GET(f, VESC_SET_RPM, ERPM), VESC_SET_RPM, ERPM);
        break;
    case MSG_BRAKE:
        ok = IN_RANGE(GET(f, VESC_SET_CURRENT_BRAKE, CURRENT), VESC_SET_CURRENT_BRAKE, CURRENT);
        break;
    case MSG_ESTOP:
        ok = IN_RANGE(GET(f, ESTOP, ENGAGED), ESTOP, ENGAGED) && IN_RANGE(GET(f, ESTOP, SOURCE), ESTOP, SOURCE) &&
             IN_RANGE(GET(f, ESTOP, REASON), ESTOP, REASON) && IN_RANGE(GET(f, ESTOP, COUNTER), ESTOP, COUNTER);
        break;
    case MSG_SERVO:
        ok = IN_RANGE(GET(f, SERVO_CMD, POSITION), SERVO_CMD, POSITION) &&
             IN_RANGE(GET(f, SERVO_CMD, COUNTER), SERVO_CMD, COUNTER);
        break;
    case MSG_HOST_HB:
        ok = IN_RANGE(GET(f, HOST_HEARTBEAT, COUNTER), HOST_HEARTBEAT, COUNTER) &&
             IN_RANGE(GET(f, HOST_HEARTBEAT, MODE), HOST_HEARTBEAT, MODE);
        break;
    case MSG_NONE:
        break;
    }
    return ok ? BRIDGE_RX_ACCEPTED : BRIDGE_RX_OUT_OF_RANGE;
}

static void on_estop(bridge_t *b, const bridge_frame_t *f, int64_t now_ns) {
    uint8_t source = (uint8_t)GET(f, ESTOP, SOURCE);
    if (GET(f, ESTOP, ENGAGED) >= 1) {
        latch(b, source, (uint8_t)GET(f, ESTOP, REASON));
        return;
    }
    if (source != RESDOB_ESTOP_SOURCE_HOST || b->button_held) {
        b->stats[BRIDGE_STAT_ESTOP_CLEARS_REFUSED]++;
        return;
    }
    if (b->latched) {
        b->latched = false;
        b->latched_by_watchdog = false;
        b->estop_reason = RESDOB_ESTOP_REASON_NONE;
        b->stats[BRIDGE_STAT_ESTOP_CLEARS]++;
        /* the servo stays neutral until the next SERVO_CMD, which the restarted watchdog waits for */
        b->last_servo_ns = now_ns;
    }
}

bridge_rx_t bridge_on_frame(bridge_t *b, const bridge_frame_t *f, int64_t now_ns) {
    msg_t msg = MSG_NONE;
    bridge_rx_t r = validate(b, f, &msg);
    b->stats[BRIDGE_STAT_RX_ACCEPTED + (int)r]++;
    if (r != BRIDGE_RX_ACCEPTED) {
        return r;
    }
    switch (msg) {
    case MSG_RPM:
    case MSG_BRAKE:
        b->stats[BRIDGE_STAT_MOTOR_CMDS]++;
        b->motor_seen = true;
        b->last_motor_ns = now_ns;
        break;
    case MSG_SERVO:
        b->stats[BRIDGE_STAT_SERVO_CMDS]++;
        b->watchdog_armed = true;
        b->last_servo_ns = now_ns;
        if (!b->latched) {
            int64_t raw = GET(f, SERVO_CMD, POSITION);
            b->servo_raw = (uint16_t)(raw < RESDOB_SERVO_MIN_RAW
                                          ? RESDOB_SERVO_MIN_RAW
                                          : (raw > RESDOB_SERVO_MAX_RAW ? RESDOB_SERVO_MAX_RAW : raw));
        }
        break;
    case MSG_HOST_HB: {
        uint8_t c = (uint8_t)GET(f, HOST_HEARTBEAT, COUNTER);
        if (b->host_hb_seen && c != (uint8_t)(b->host_hb_counter + 1u)) {
            b->stats[BRIDGE_STAT_HOST_HEARTBEAT_GAPS]++;
        }
        b->host_hb_seen = true;
        b->host_hb_counter = c;
        b->host_mode = (uint8_t)GET(f, HOST_HEARTBEAT, MODE);
        b->stats[BRIDGE_STAT_HOST_HEARTBEATS]++;
        break;
    }
    case MSG_ESTOP:
        on_estop(b, f, now_ns);
        break;
    case MSG_NONE:
        break;
    }
    return r;
}

/* --- inputs -------------------------------------------------------------------------- */

static void set_sample(bridge_sample_t *s, int64_t now_ns, double a, double b_, double c) {
    s->t_ns = now_ns;
    s->v[0] = a;
    s->v[1] = b_;
    s->v[2] = c;
    s->set = true;
}

void bridge_set_pose(bridge_t *b, int64_t now_ns, double x, double y, double theta) {
    set_sample(&b->pose, now_ns, x, y, theta);
}

void bridge_set_twist(bridge_t *b, int64_t now_ns, double v_x, double v_y, double omega) {
    set_sample(&b->twist, now_ns, v_x, v_y, omega);
}

void bridge_set_imu(bridge_t *b, int64_t now_ns, float yaw_rate, double accel_x) {
    set_sample(&b->imu, now_ns, (double)yaw_rate, accel_x, 0.0);
}

void bridge_set_estop_button(bridge_t *b, int64_t now_ns, bool pressed) {
    (void)now_ns;
    if (pressed && !b->button_held) {
        latch(b, RESDOB_ESTOP_SOURCE_CAR, RESDOB_ESTOP_REASON_OPERATOR);
        send_estop(b, RESDOB_ESTOP_REASON_OPERATOR);
    }
    b->button_held = pressed;
}

static float f32_le(const uint8_t *p) {
    f32_bits x;
    x.u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
    return x.f;
}

static uint8_t uart_payload_len(uint8_t type) {
    switch (type) {
    case BRIDGE_UART_POSE:
    case BRIDGE_UART_TWIST:
        return 12;
    case BRIDGE_UART_IMU:
        return 8;
    default:
        return 0;
    }
}

void bridge_uart_byte(bridge_t *b, int64_t now_ns, uint8_t byte) {
    switch (b->uart_state) {
    case 0:
        b->uart_state = byte == 0xA5u ? 1 : 0;
        return;
    case 1:
        b->uart_state = byte == 0x5Au ? 2 : (byte == 0xA5u ? 1 : 0);
        return;
    case 2:
        b->uart_type = byte;
        b->uart_state = 3;
        return;
    case 3:
        if (byte == 0 || byte != uart_payload_len(b->uart_type)) {
            b->stats[BRIDGE_STAT_UART_ERRORS]++;
            b->uart_state = 0;
            return;
        }
        b->uart_len = byte;
        b->uart_pos = 0;
        b->uart_state = 4;
        return;
    case 4:
        b->uart_buf[b->uart_pos++] = byte;
        if (b->uart_pos == b->uart_len) {
            b->uart_state = 5;
        }
        return;
    default: {
        uint8_t head[2] = {b->uart_type, b->uart_len};
        uint8_t crc = crc8_update(bridge_crc8(head, 2), b->uart_buf, b->uart_len);
        b->uart_state = 0;
        if (crc != byte) {
            b->stats[BRIDGE_STAT_UART_ERRORS]++;
            return;
        }
        b->stats[BRIDGE_STAT_UART_FRAMES]++;
        const uint8_t *p = b->uart_buf;
        if (b->uart_type == BRIDGE_UART_POSE) {
            bridge_set_pose(b, now_ns, f32_le(p), f32_le(p + 4), f32_le(p + 8));
        } else if (b->uart_type == BRIDGE_UART_TWIST) {
            bridge_set_twist(b, now_ns, f32_le(p), f32_le(p + 4), f32_le(p + 8));
        } else {
            bridge_set_imu(b, now_ns, f32_le(p), f32_le(p + 4));
        }
        return;
    }
    }
}

/* --- outputs ------------------------------------------------------------------------- */

uint32_t bridge_servo_pulse_ns(const bridge_t *b) {
    return bridge_position_raw_to_pulse_ns(b->latched ? NEUTRAL_RAW : b->servo_raw);
}

bool bridge_motor_enabled(const bridge_t *b) { return !b->latched; }
bool bridge_estop_latched(const bridge_t *b) { return b->latched; }
uint8_t bridge_estop_reason(const bridge_t *b) { return b->estop_reason; }
int64_t bridge_next_telemetry_ns(const bridge_t *b) { return b->next_telemetry_ns; }

uint32_t bridge_stat(const bridge_t *b, int which) {
    return (which >= 0 && which < (int)BRIDGE_STAT_COUNT) ? b->stats[which] : 0u;
}

uint8_t bridge_mode(const bridge_t *b, int64_t now_ns) {
    if (b->latched) {
        return b->latched_by_watchdog ? BRIDGE_MODE_TIMEOUT : BRIDGE_MODE_ESTOP;
    }
    if (!b->motor_seen) {
        return BRIDGE_MODE_IDLE;
    }
    return now_ns - b->last_motor_ns > b->cfg.vesc_timeout_ns ? BRIDGE_MODE_TIMEOUT : BRIDGE_MODE_DRIVING;
}

static bool fresh(bridge_t *b, const bridge_sample_t *s, int64_t now_ns) {
    if (s->set && now_ns - s->t_ns <= b->cfg.sensor_timeout_ns) {
        return true;
    }
    b->stats[BRIDGE_STAT_SENSOR_STALE]++;
    return false;
}

static bool all_finite(const bridge_sample_t *s) { return finite(s->v[0]) && finite(s->v[1]) && finite(s->v[2]); }

static void send_telemetry(bridge_t *b, int64_t now_ns) {
    bridge_frame_t f = frame(RESDOB_CAR_HEARTBEAT_ID, RESDOB_CAR_HEARTBEAT_DLC);
    PUT(f.data, CAR_HEARTBEAT, COUNTER, b->counter);
    PUT(f.data, CAR_HEARTBEAT, MODE, bridge_mode(b, now_ns));
    push(b, &f);

    if (fresh(b, &b->imu, now_ns)) {
        /* a non-finite yaw rate goes out as is and a non-finite acceleration as a NaN yaw rate:
         * either way the host rejects the sample instead of trusting a faulty IMU */
        f32_bits yaw;
        double y = b->imu.v[0];
        yaw.f = (float)(finite(y) ? clamp(y, RESDOB_IMU_YAW_RATE_MIN, RESDOB_IMU_YAW_RATE_MAX) : y);
        if (!finite(b->imu.v[1])) {
            b->stats[BRIDGE_STAT_SENSOR_INVALID]++;
            yaw.u = 0x7FC00000u;
        }
        f = frame(RESDOB_IMU_ID, RESDOB_IMU_DLC);
        PUT(f.data, IMU, YAW_RATE, yaw.u);
        PUT_PHYS(f.data, IMU, ACCEL_X, finite(b->imu.v[1]) ? b->imu.v[1] : 0.0);
        PUT(f.data, IMU, COUNTER, b->counter);
        push(b, &f);
    }
    if (fresh(b, &b->pose, now_ns)) {
        if (all_finite(&b->pose)) {
            f = frame(RESDOB_POSE_ID, RESDOB_POSE_DLC);
            PUT_PHYS(f.data, POSE, X, b->pose.v[0]);
            PUT_PHYS(f.data, POSE, Y, b->pose.v[1]);
            PUT_PHYS(f.data, POSE, THETA, wrap_angle(b->pose.v[2]));
            PUT(f.data, POSE, COUNTER, b->counter);
            push(b, &f);
        } else {
            b->stats[BRIDGE_STAT_SENSOR_INVALID]++;
        }
    }
    if (fresh(b, &b->twist, now_ns)) {
        if (all_finite(&b->twist)) {
            f = frame(RESDOB_TWIST_ID, RESDOB_TWIST_DLC);
            PUT_PHYS(f.data, TWIST, V_X, b->twist.v[0]);
            PUT_PHYS(f.data, TWIST, V_Y, b->twist.v[1]);
            PUT_PHYS(f.data, TWIST, OMEGA, b->twist.v[2]);
            PUT(f.data, TWIST, COUNTER, b->counter);
            push(b, &f);
        } else {
            b->stats[BRIDGE_STAT_SENSOR_INVALID]++;
        }
    }
    b->counter = (uint8_t)(b->counter + 1u);
    b->stats[BRIDGE_STAT_TELEMETRY_SETS]++;
}

void bridge_tick(bridge_t *b, int64_t now_ns) {
    if (b->next_telemetry_ns == INT64_MAX) {
        return; /* invalid config: stays latched and silent */
    }
    if (b->watchdog_armed && !b->latched && now_ns - b->last_servo_ns > b->cfg.watchdog_ns) {
        latch(b, RESDOB_ESTOP_SOURCE_CAR, RESDOB_ESTOP_REASON_COMMAND_TIMEOUT);
        b->stats[BRIDGE_STAT_WATCHDOG_TRIPS]++;
        send_estop(b, RESDOB_ESTOP_REASON_COMMAND_TIMEOUT);
    }
    if (now_ns >= b->next_telemetry_ns) {
        send_telemetry(b, now_ns);
        b->next_telemetry_ns += b->cfg.telemetry_period_ns;
        if (b->next_telemetry_ns <= now_ns) {
            /* late by more than a period: skip the missed slots rather than send a burst */
            int64_t missed = (now_ns - b->next_telemetry_ns) / b->cfg.telemetry_period_ns + 1;
            b->stats[BRIDGE_STAT_TELEMETRY_SKIPPED] += (uint32_t)missed;
            b->next_telemetry_ns += missed * b->cfg.telemetry_period_ns;
        }
    }
}
