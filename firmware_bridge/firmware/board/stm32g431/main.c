/* The bridge's main loop on the board: poll inputs, run the core, drive outputs. */
#include "bridge.h"
#include "hal.h"

static bridge_t bridge;

int main(void) {
    bridge_config_t cfg;
    bridge_default_config(&cfg);
    hal_init(cfg.controller_id);
    if (bridge_init(&bridge, &cfg, hal_now_ns()) != 0) {
        for (;;) { /* a build with a bad config never drives: relay open, servo neutral */
            hal_motor_enable(false);
            hal_servo_set_pulse_ns(bridge_servo_pulse_ns(&bridge));
            hal_watchdog_kick();
        }
    }
    bridge_frame_t f;
    bridge_frame_t out;
    bool pending = false;
    uint8_t byte;
    for (;;) {
        int64_t now = hal_now_ns();
        while (hal_can_recv(&f)) {
            (void)bridge_on_frame(&bridge, &f, now);
        }
        while (hal_uart_read(&byte)) {
            bridge_uart_byte(&bridge, now, byte);
        }
        bridge_set_estop_button(&bridge, now, hal_estop_button_pressed());
        bridge_tick(&bridge, now);
        hal_servo_set_pulse_ns(bridge_servo_pulse_ns(&bridge));
        hal_motor_enable(bridge_motor_enabled(&bridge));
        while (pending || bridge_pop_tx(&bridge, &out)) {
            pending = !hal_can_send(&out);
            if (pending) {
                break;
            }
        }
        hal_watchdog_kick();
    }
}
