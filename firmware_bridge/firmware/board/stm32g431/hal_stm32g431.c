/* HAL for the STM32G431 (NUCLEO-G431KB + a 3.3 V CAN transceiver), register-level.
 *
 * Clock: the 16 MHz HSI after reset, no PLL (a 50 Hz bridge needs no more, and
 * the flash needs no wait states). Pins (docs/HIL.md, "Wiring"):
 *   PA11 / PA12  FDCAN1 RX / TX (AF9)  -> transceiver RXD / TXD, 500 kbit/s
 *   PA0          TIM2_CH1 (AF1)       -> servo signal, 50 Hz, 62.5 ns resolution
 *   PB0          output               -> e-stop relay driver (high = motor power on)
 *   PA1          input, pull-up       <- e-stop button, normally closed to GND
 *   PA9 / PA10   USART1 TX / RX (AF7) <- localisation link, 115200 8N1
 */
#include "hal.h"
#include "stm32g431.h"

#define SYSCLK_HZ 16000000u
#define RX_RING 32u

static volatile uint32_t ms_ticks;
static volatile uint32_t rx_lost;
static bridge_frame_t rx_ring[RX_RING];
static volatile uint8_t rx_head, rx_tail; /* the ISR writes head, the main loop tail */

void SysTick_Handler(void);
void FDCAN1_IT0_IRQHandler(void);

void SysTick_Handler(void) { ms_ticks++; }

static void pin_mode(uint32_t port, unsigned pin, uint32_t mode) {
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2u * pin))) | (mode << (2u * pin));
}

static void pin_af(uint32_t port, unsigned pin, uint32_t af) {
    pin_mode(port, pin, 2u);
    if (pin < 8u) {
        GPIO_AFRL(port) = (GPIO_AFRL(port) & ~(0xFu << (4u * pin))) | (af << (4u * pin));
    } else {
        GPIO_AFRH(port) = (GPIO_AFRH(port) & ~(0xFu << (4u * (pin - 8u)))) | (af << (4u * (pin - 8u)));
    }
}

static void can_init(uint32_t cid) {
    RCC_CCIPR = (RCC_CCIPR & ~RCC_CCIPR_FDCANSEL_MASK) | RCC_CCIPR_FDCANSEL_PCLK1;
    RCC_APB1ENR1 |= RCC_APB1ENR1_FDCANEN;
    pin_af(GPIOA_BASE, 11, 9);
    pin_af(GPIOA_BASE, 12, 9);
    FDCAN1_CCCR |= FDCAN_CCCR_INIT;
    while (!(FDCAN1_CCCR & FDCAN_CCCR_INIT)) {
    }
    FDCAN1_CCCR |= FDCAN_CCCR_CCE; /* classic CAN (FDOE = 0), automatic retransmission */
    /* 16 MHz / 2 = 8 MHz, 16 tq per bit = 500 kbit/s: 1 + 13 + 2 tq, sample point 87.5 % */
    FDCAN1_NBTP = (1u << 25) | (1u << 16) | (12u << 8) | 1u;
    for (uint32_t i = 0; i < SRAMCAN_WORDS; i++) {
        REG(SRAMCAN_BASE + 4u * i) = 0;
    }
    /* hardware filters: only what the host sends reaches the core (dual-id, store in FIFO 0) */
    REG(SRAMCAN_FLSSA + 0u) = (1u << 30) | (1u << 27) | (0x010u << 16) | 0x100u; /* ESTOP, SERVO_CMD */
    REG(SRAMCAN_FLSSA + 4u) = (1u << 30) | (1u << 27) | (0x101u << 16) | 0x101u; /* HOST_HEARTBEAT */
    REG(SRAMCAN_FLESA + 0u) = (1u << 29) | 0x300u | cid; /* SET_RPM of our VESC */
    REG(SRAMCAN_FLESA + 4u) = (1u << 30) | 0x200u | cid; /* SET_CURRENT_BRAKE */
    /* 1 extended + 2 standard filters; reject non-matching and remote frames */
    FDCAN1_RXGFC = (1u << 24) | (2u << 16) | (2u << 4) | (2u << 2) | (1u << 1) | 1u;
    FDCAN1_IE = FDCAN_IR_RF0N | FDCAN_IR_RF0L;
    FDCAN1_ILE = 1u; /* interrupt line 0 */
    NVIC_ISER0 = 1u << FDCAN1_IT0_IRQN;
    FDCAN1_CCCR &= ~FDCAN_CCCR_INIT;
    while (FDCAN1_CCCR & FDCAN_CCCR_INIT) {
    }
}

void FDCAN1_IT0_IRQHandler(void) {
    if (FDCAN1_IR & FDCAN_IR_RF0L) {
        rx_lost++;
    }
    FDCAN1_IR = FDCAN_IR_RF0N | FDCAN_IR_RF0L;
    while (FDCAN1_RXF0S & 0xFu) {
        uint32_t gi = (FDCAN1_RXF0S >> 8) & 0x3u;
        uint32_t e = SRAMCAN_RF0SA + gi * SRAMCAN_ELEMENT;
        uint32_t r0 = REG(e), r1 = REG(e + 4u), d0 = REG(e + 8u), d1 = REG(e + 12u);
        FDCAN1_RXF0A = gi;
        uint8_t next = (uint8_t)((rx_head + 1u) % RX_RING);
        if (next == rx_tail) {
            rx_lost++;
            continue;
        }
        bridge_frame_t *f = &rx_ring[rx_head];
        bool ext = (r0 >> 30) & 1u;
        f->id = ext ? (r0 & 0x1FFFFFFFu) : ((r0 >> 18) & 0x7FFu);
        f->flags = (uint8_t)((ext ? BRIDGE_FLAG_EXTENDED : 0u) | (((r0 >> 29) & 1u) ? BRIDGE_FLAG_REMOTE : 0u));
        uint32_t dlc = (r1 >> 16) & 0xFu;
        f->dlc = (uint8_t)(dlc > 8u ? 8u : dlc);
        for (unsigned i = 0; i < 4u; i++) {
            f->data[i] = (uint8_t)(d0 >> (8u * i));
            f->data[4u + i] = (uint8_t)(d1 >> (8u * i));
        }
        rx_head = next;
    }
}

bool hal_can_recv(bridge_frame_t *f) {
    if (rx_tail == rx_head) {
        return false;
    }
    *f = rx_ring[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) % RX_RING);
    return true;
}

uint32_t hal_can_rx_lost(void) { return rx_lost; }

bool hal_can_send(const bridge_frame_t *f) {
    if (FDCAN1_TXFQS & FDCAN_TXFQS_TFQF) {
        return false;
    }
    uint32_t pi = (FDCAN1_TXFQS >> 16) & 0x3u;
    uint32_t e = SRAMCAN_TFQSA + pi * SRAMCAN_ELEMENT;
    bool ext = (f->flags & BRIDGE_FLAG_EXTENDED) != 0;
    REG(e) = ext ? ((f->id & 0x1FFFFFFFu) | (1u << 30)) : ((f->id & 0x7FFu) << 18);
    REG(e + 4u) = (uint32_t)f->dlc << 16;
    uint32_t d0 = 0, d1 = 0;
    for (unsigned i = 0; i < 4u; i++) {
        d0 |= (uint32_t)f->data[i] << (8u * i);
        d1 |= (uint32_t)f->data[4u + i] << (8u * i);
    }
    REG(e + 8u) = d0;
    REG(e + 12u) = d1;
    FDCAN1_TXBAR = 1u << pi;
    return true;
}

static void servo_init(void) {
    RCC_APB1ENR1 |= RCC_APB1ENR1_TIM2EN;
    pin_af(GPIOA_BASE, 0, 1);
    TIM2_PSC = 0;                          /* 16 MHz: 62.5 ns per count */
    TIM2_ARR = SYSCLK_HZ / 50u - 1u;       /* 20 ms frame */
    TIM2_CCMR1 = (6u << 4) | (1u << 3);    /* PWM mode 1, preload */
    TIM2_CCER = 1u;                        /* CH1 output */
    TIM2_CR1 = (1u << 7);                  /* auto-reload preload */
    hal_servo_set_pulse_ns(bridge_steering_to_pulse_ns(0.0));
    TIM2_EGR = 1u;
    TIM2_CR1 |= 1u;
}

void hal_servo_set_pulse_ns(uint32_t pulse_ns) { TIM2_CCR1 = (uint32_t)((uint64_t)pulse_ns * 2u / 125u); }

void hal_motor_enable(bool on) { GPIO_BSRR(GPIOB_BASE) = on ? (1u << 0) : (1u << 16); }

bool hal_estop_button_pressed(void) { return (GPIO_IDR(GPIOA_BASE) >> 1) & 1u; }

bool hal_uart_read(uint8_t *byte) {
    uint32_t isr = USART1_ISR;
    if (isr & USART_ISR_ORE) {
        USART1_ICR = USART_ISR_ORE; /* lost bytes: the frame CRC rejects what they broke */
    }
    if (!(isr & USART_ISR_RXFNE)) {
        return false;
    }
    *byte = (uint8_t)USART1_RDR;
    return true;
}

void hal_watchdog_kick(void) { IWDG_KR = 0xAAAAu; }

int64_t hal_now_ns(void) {
    uint32_t ms, cvr;
    do {
        ms = ms_ticks;
        cvr = SYST_CVR;
    } while (ms != ms_ticks);
    /* SysTick counts down from RVR once per millisecond, 62.5 ns per count */
    return (int64_t)ms * 1000000 + (int64_t)(SYST_RVR - cvr) * 125 / 2;
}

void hal_init(uint8_t vesc_controller_id) {
    RCC_AHB2ENR |= RCC_AHB2ENR_GPIOAEN | RCC_AHB2ENR_GPIOBEN;
    hal_motor_enable(false);
    pin_mode(GPIOB_BASE, 0, 1u); /* relay driver: output, off */
    pin_mode(GPIOA_BASE, 1, 0u); /* e-stop button: input with pull-up */
    GPIO_PUPDR(GPIOA_BASE) = (GPIO_PUPDR(GPIOA_BASE) & ~(3u << 2)) | (1u << 2);
    SYST_RVR = SYSCLK_HZ / 1000u - 1u;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* processor clock, interrupt, enable */
    IWDG_KR = 0xCCCCu; /* start: 32 kHz LSI / 32 = 1 kHz, reload 100 -> 100 ms */
    IWDG_KR = 0x5555u;
    IWDG_PR = 3u;
    IWDG_RLR = 100u;
    while (IWDG_SR != 0u) {
    }
    servo_init();
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    pin_af(GPIOA_BASE, 9, 7);
    pin_af(GPIOA_BASE, 10, 7);
    USART1_BRR = SYSCLK_HZ / 115200u;
    USART1_CR1 = USART_CR1_FIFOEN | USART_CR1_RE | USART_CR1_UE;
    can_init(vesc_controller_id);
}
