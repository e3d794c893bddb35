/* Minimal Cortex-M4 startup for the STM32G431: vector table, .data/.bss set-up, FPU on, main. */
#include <stdint.h>

#include "stm32g431.h"

extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void);
void FDCAN1_IT0_IRQHandler(void);

#define N_HANDLERS (15u + FDCAN1_IT0_IRQN + 1u)

typedef struct {
    uint32_t *initial_sp;
    void (*handlers[N_HANDLERS])(void);
} vector_table_t;

__attribute__((section(".isr_vector"), used)) const vector_table_t vector_table = {
    &_estack,
    {
        Reset_Handler,   Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
        0,               0,               0,               0,               Default_Handler, Default_Handler,
        0,               Default_Handler, SysTick_Handler,
        /* IRQ 0..20: unused, 21: FDCAN1 interrupt line 0 */
        Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
        Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
        Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
        Default_Handler, Default_Handler, Default_Handler, FDCAN1_IT0_IRQHandler,
    },
};

void Reset_Handler(void) {
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    SCB_CPACR |= 0xFu << 20; /* CP10 and CP11: the FPU, full access */
    (void)main();
    for (;;) {
    }
}

/* Faults and stray interrupts: stop kicking the watchdog, so the IWDG resets the MCU
 * and the e-stop relay drops out (GPIOs come up as inputs). */
void Default_Handler(void) {
    for (;;) {
    }
}
