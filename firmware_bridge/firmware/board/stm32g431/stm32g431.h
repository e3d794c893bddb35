/* The few STM32G431 registers the bridge uses (addresses and bits from RM0440, the
 * STM32G4 reference manual; Cortex-M4 core registers from PM0214). Register-level on
 * purpose: no vendor SDK to download, and every bit the board sets is visible here. */
#ifndef RESDOB_STM32G431_H
#define RESDOB_STM32G431_H

#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

/* RCC */
#define RCC_BASE 0x40021000u
#define RCC_AHB2ENR REG(RCC_BASE + 0x4Cu)
#define RCC_APB1ENR1 REG(RCC_BASE + 0x58u)
#define RCC_APB2ENR REG(RCC_BASE + 0x60u)
#define RCC_CCIPR REG(RCC_BASE + 0x88u)
#define RCC_CSR REG(RCC_BASE + 0x94u)
#define RCC_AHB2ENR_GPIOAEN (1u << 0)
#define RCC_AHB2ENR_GPIOBEN (1u << 1)
#define RCC_APB1ENR1_TIM2EN (1u << 0)
#define RCC_APB1ENR1_FDCANEN (1u << 25)
#define RCC_APB2ENR_USART1EN (1u << 14)
#define RCC_CCIPR_FDCANSEL_PCLK1 (2u << 24)
#define RCC_CCIPR_FDCANSEL_MASK (3u << 24)

/* GPIO */
#define GPIOA_BASE 0x48000000u
#define GPIOB_BASE 0x48000400u
#define GPIO_MODER(p) REG((p) + 0x00u)
#define GPIO_PUPDR(p) REG((p) + 0x0Cu)
#define GPIO_IDR(p) REG((p) + 0x10u)
#define GPIO_BSRR(p) REG((p) + 0x18u)
#define GPIO_AFRL(p) REG((p) + 0x20u)
#define GPIO_AFRH(p) REG((p) + 0x24u)

/* TIM2 (32-bit) */
#define TIM2_BASE 0x40000000u
#define TIM2_CR1 REG(TIM2_BASE + 0x00u)
#define TIM2_EGR REG(TIM2_BASE + 0x14u)
#define TIM2_CCMR1 REG(TIM2_BASE + 0x18u)
#define TIM2_CCER REG(TIM2_BASE + 0x20u)
#define TIM2_PSC REG(TIM2_BASE + 0x28u)
#define TIM2_ARR REG(TIM2_BASE + 0x2Cu)
#define TIM2_CCR1 REG(TIM2_BASE + 0x34u)

/* USART1 */
#define USART1_BASE 0x40013800u
#define USART1_CR1 REG(USART1_BASE + 0x00u)
#define USART1_BRR REG(USART1_BASE + 0x0Cu)
#define USART1_ISR REG(USART1_BASE + 0x1Cu)
#define USART1_ICR REG(USART1_BASE + 0x20u)
#define USART1_RDR REG(USART1_BASE + 0x24u)
#define USART_CR1_UE (1u << 0)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_FIFOEN (1u << 29)
#define USART_ISR_ORE (1u << 3)
#define USART_ISR_RXFNE (1u << 5)

/* FDCAN1 and its message RAM (fixed layout on the G4: 28 std filters, 8 ext filters,
 * 3-element Rx FIFO 0 and 1, Tx event FIFO, 3 Tx buffers; elements of 18 words) */
#define FDCAN1_BASE 0x40006400u
#define FDCAN1_CCCR REG(FDCAN1_BASE + 0x018u)
#define FDCAN1_NBTP REG(FDCAN1_BASE + 0x01Cu)
#define FDCAN1_IR REG(FDCAN1_BASE + 0x050u)
#define FDCAN1_IE REG(FDCAN1_BASE + 0x054u)
#define FDCAN1_ILE REG(FDCAN1_BASE + 0x05Cu)
#define FDCAN1_RXGFC REG(FDCAN1_BASE + 0x080u)
#define FDCAN1_RXF0S REG(FDCAN1_BASE + 0x090u)
#define FDCAN1_RXF0A REG(FDCAN1_BASE + 0x094u)
#define FDCAN1_TXFQS REG(FDCAN1_BASE + 0x0C4u)
#define FDCAN1_TXBAR REG(FDCAN1_BASE + 0x0CCu)
#define FDCAN_CCCR_INIT (1u << 0)
#define FDCAN_CCCR_CCE (1u << 1)
#define FDCAN_IR_RF0N (1u << 0)
#define FDCAN_IR_RF0L (1u << 3)
#define FDCAN_TXFQS_TFQF (1u << 21)
#define SRAMCAN_BASE 0x4000A400u
#define SRAMCAN_FLSSA (SRAMCAN_BASE + 0x000u) /* standard filters, 1 word each */
#define SRAMCAN_FLESA (SRAMCAN_BASE + 0x070u) /* extended filters, 2 words each */
#define SRAMCAN_RF0SA (SRAMCAN_BASE + 0x0B0u) /* Rx FIFO 0 */
#define SRAMCAN_TFQSA (SRAMCAN_BASE + 0x278u) /* Tx buffers */
#define SRAMCAN_WORDS 212u
#define SRAMCAN_ELEMENT 72u
#define FDCAN1_IT0_IRQN 21u

/* IWDG */
#define IWDG_BASE 0x40003000u
#define IWDG_KR REG(IWDG_BASE + 0x00u)
#define IWDG_PR REG(IWDG_BASE + 0x04u)
#define IWDG_RLR REG(IWDG_BASE + 0x08u)
#define IWDG_SR REG(IWDG_BASE + 0x0Cu)

/* Cortex-M4 */
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER0 REG(0xE000E100u)
#define SCB_CPACR REG(0xE000ED88u)

#endif /* RESDOB_STM32G431_H */
