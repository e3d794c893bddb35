/* resdob car-side CAN bridge: the hardware-independent core.
 *
 * Portable C11, no dynamic allocation, no libc: the caller owns one bridge_t
 * (static on the board, a ctypes buffer in the emulator) and feeds it time,
 * received frames and sensor samples; it answers with frames to send, a servo
 * pulse width and the motor-enable (e-stop relay) output. Every frame layout
 * comes from resdob_dbc.h, generated from resdob.dbc.
 *
 * Safety rules (docs/HIL.md, "Bridge firmware"):
 *  - no valid SERVO_CMD for watchdog_ns after the first one: the servo goes to
 *    neutral and the e-stop latches (ESTOP engaged, source car, reason
 *    command_timeout), checked on every bridge_tick;
 *  - while latched: servo neutral, motor relay open, SERVO_CMD positions ignored;
 *  - ESTOP engaged=1 from anyone latches; only ESTOP engaged=0 from the host
 *    clears, and never while the car's own button is held;
 *  - a sensor sample older than sensor_timeout_ns is not sent: the host's
 *    stale-telemetry watchdog trips instead of trusting a frozen pose.
 */
#ifndef RESDOB_BRIDGE_H
#define RESDOB_BRIDGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define BRIDGE_FLAG_EXTENDED 0x01u
#define BRIDGE_FLAG_REMOTE 0x02u
#define BRIDGE_TX_QUEUE 16u

/* Servo pulse: position 0..1 is 1000..2000 us (the VESC servo output's range). */
#define BRIDGE_PULSE_MIN_NS 1000000u
#define BRIDGE_PULSE_NS_PER_RAW 100u

/* Localisation link (UART): A5 5A type len payload crc8 (poly 0x07 over type, len, payload). */
#define BRIDGE_UART_POSE 1u  /* x, y, theta: 3 x float32 little-endian */
#define BRIDGE_UART_TWIST 2u /* v_x, v_y, omega: 3 x float32 little-endian */
#define BRIDGE_UART_IMU 3u   /* yaw_rate, accel_x: 2 x float32 little-endian */

typedef struct {
    uint32_t id;
    uint8_t dlc;
    uint8_t flags; /* BRIDGE_FLAG_* */
    uint8_t data[8];
} bridge_frame_t;

typedef struct {
    int64_t telemetry_period_ns; /* CAR_HEARTBEAT, IMU, POSE, TWIST every period (20 ms = 50 Hz) */
    int64_t watchdog_ns;         /* SERVO_CMD silence that centres the servo and latches the e-stop */
    int64_t vesc_timeout_ns;     /* the VESC's own motor timeout, mirrored in the heartbeat mode */
    int64_t sensor_timeout_ns;   /* oldest sensor sample still sent */
    uint8_t controller_id;       /* VESC whose SET_RPM / SET_CURRENT_BRAKE the bridge watches */
} bridge_config_t;

typedef enum {
    BRIDGE_RX_ACCEPTED = 0,
    BRIDGE_RX_UNKNOWN_ID,
    BRIDGE_RX_BAD_DLC,
    BRIDGE_RX_OUT_OF_RANGE,
    BRIDGE_RX_REMOTE_FRAME,
    BRIDGE_RX_COUNT
} bridge_rx_t;

typedef enum {
    BRIDGE_STAT_RX_ACCEPTED = 0,
    BRIDGE_STAT_RX_UNKNOWN_ID,
    BRIDGE_STAT_RX_BAD_DLC,
    BRIDGE_STAT_RX_OUT_OF_RANGE,
    BRIDGE_STAT_RX_REMOTE_FRAME,
    BRIDGE_STAT_SERVO_CMDS,
    BRIDGE_STAT_MOTOR_CMDS,
    BRIDGE_STAT_HOST_HEARTBEATS,
    BRIDGE_STAT_HOST_HEARTBEAT_GAPS,
    BRIDGE_STAT_ESTOP_LATCHES,
    BRIDGE_STAT_ESTOP_CLEARS,
    BRIDGE_STAT_ESTOP_CLEARS_REFUSED,
    BRIDGE_STAT_WATCHDOG_TRIPS,
    BRIDGE_STAT_TELEMETRY_SETS,
    BRIDGE_STAT_TELEMETRY_SKIPPED,
    BRIDGE_STAT_SENSOR_STALE,
    BRIDGE_STAT_SENSOR_INVALID,
    BRIDGE_STAT_TX_FRAMES,
    BRIDGE_STAT_TX_OVERFLOW,
    BRIDGE_STAT_UART_FRAMES,
    BRIDGE_STAT_UART_ERRORS,
    BRIDGE_STAT_COUNT
} bridge_stat_t;

typedef enum { BRIDGE_MODE_IDLE = 0, BRIDGE_MODE_DRIVING, BRIDGE_MODE_TIMEOUT, BRIDGE_MODE_ESTOP } bridge_mode_t;

typedef struct {
    int64_t t_ns; /* when it was measured (bridge clock); valid only if set */
    double v[3];
    bool set;
} bridge_sample_t;

/* The whole state. Fields are private: use the functions below. */
typedef struct {
    bridge_config_t cfg;
    int64_t next_telemetry_ns;
    int64_t last_servo_ns;
    int64_t last_motor_ns;
    bridge_sample_t pose, twist, imu;
    uint32_t stats[BRIDGE_STAT_COUNT];
    bridge_frame_t tx[BRIDGE_TX_QUEUE];
    uint8_t tx_head, tx_count;
    uint16_t servo_raw;
    uint8_t counter;
    bool watchdog_armed, motor_seen;
    bool latched, latched_by_watchdog, button_held;
    uint8_t estop_source, estop_reason;
    bool host_hb_seen;
    uint8_t host_hb_counter, host_mode;
    uint8_t uart_state, uart_type, uart_len, uart_pos;
    uint8_t uart_buf[12];
} bridge_t;

size_t bridge_sizeof(void);
void bridge_default_config(bridge_config_t *cfg);
/* 0 on success; -1 (bridge left unusable, servo neutral, motor off) for an invalid config. */
int bridge_init(bridge_t *b, const bridge_config_t *cfg, int64_t now_ns);

bridge_rx_t bridge_on_frame(bridge_t *b, const bridge_frame_t *f, int64_t now_ns);
void bridge_tick(bridge_t *b, int64_t now_ns);
bool bridge_pop_tx(bridge_t *b, bridge_frame_t *out);

void bridge_set_pose(bridge_t *b, int64_t now_ns, double x, double y, double theta);
void bridge_set_twist(bridge_t *b, int64_t now_ns, double v_x, double v_y, double omega);
void bridge_set_imu(bridge_t *b, int64_t now_ns, float yaw_rate, double accel_x);
void bridge_set_estop_button(bridge_t *b, int64_t now_ns, bool pressed);
void bridge_uart_byte(bridge_t *b, int64_t now_ns, uint8_t byte);

uint32_t bridge_servo_pulse_ns(const bridge_t *b);
bool bridge_motor_enabled(const bridge_t *b);
bool bridge_estop_latched(const bridge_t *b);
uint8_t bridge_estop_reason(const bridge_t *b);
uint8_t bridge_mode(const bridge_t *b, int64_t now_ns);
int64_t bridge_next_telemetry_ns(const bridge_t *b);
uint32_t bridge_stat(const bridge_t *b, int which);
int bridge_stat_count(void);
const char *bridge_stat_name(int which);
const char *bridge_rx_name(int result);

/* F1TENTH steering mapping: pulse for a steering angle (rad, left positive), clamped. */
uint32_t bridge_steering_to_pulse_ns(double steer_rad);
uint32_t bridge_position_raw_to_pulse_ns(uint16_t raw);
uint8_t bridge_crc8(const uint8_t *data, size_t n);

#endif /* RESDOB_BRIDGE_H */
