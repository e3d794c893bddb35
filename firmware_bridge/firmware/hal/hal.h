/* What the bridge's main loop needs from a board. One implementation per board
 * (board/<name>/hal_<name>.c); the core (core/) never touches hardware. */
#ifndef RESDOB_HAL_H
#define RESDOB_HAL_H

#include <stdbool.h>
#include <stdint.h>

#include "bridge.h"

/* Clocks, pins, CAN at 500 kbit/s with filters for the host's commands (and the motor
 * commands to VESC vesc_controller_id), servo PWM, UART, watchdog. */
void hal_init(uint8_t vesc_controller_id);
/* Monotonic time since reset (ns). */
int64_t hal_now_ns(void);
/* Next received frame, if any (filled by the CAN receive interrupt). */
bool hal_can_recv(bridge_frame_t *f);
/* Queue a frame for sending; false when the transmit FIFO is full (try again next pass). */
bool hal_can_send(const bridge_frame_t *f);
/* Frames the receive path lost to a full FIFO or ring (for a debugger; a lost SERVO_CMD
 * stream ends in the command watchdog anyway). */
uint32_t hal_can_rx_lost(void);
/* Servo PWM pulse width (ns) in a 20 ms frame. */
void hal_servo_set_pulse_ns(uint32_t pulse_ns);
/* The e-stop relay: energised (true) lets the motor run; reset, a hang or a fault de-energise it. */
void hal_motor_enable(bool on);
/* The car's own e-stop button (normally-closed: a cut wire reads as pressed). */
bool hal_estop_button_pressed(void);
/* Next byte from the localisation link, if any. */
bool hal_uart_read(uint8_t *byte);
/* Feed the independent watchdog (the MCU resets if the main loop stops for 100 ms). */
void hal_watchdog_kick(void);

#endif /* RESDOB_HAL_H */
