/* regs.h - the few STM32F103 registers the firmware uses (RM0008), written out by hand so the
 * build needs no vendor headers. */
#ifndef STM32F103_REGS_H
#define STM32F103_REGS_H
#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

#define RCC_BASE 0x40021000u
#define RCC_CR REG(RCC_BASE + 0x00)
#define RCC_CFGR REG(RCC_BASE + 0x04)
#define RCC_AHBENR REG(RCC_BASE + 0x14)
#define RCC_APB2ENR REG(RCC_BASE + 0x18)
#define RCC_APB1ENR REG(RCC_BASE + 0x1C)

#define FLASH_ACR REG(0x40022000u)

#define GPIOA_BASE 0x40010800u
#define GPIOB_BASE 0x40010C00u
#define GPIOC_BASE 0x40011000u
#define GPIO_CRL(b) REG((b) + 0x00)
#define GPIO_CRH(b) REG((b) + 0x04)
#define GPIO_IDR(b) REG((b) + 0x08)
#define GPIO_ODR(b) REG((b) + 0x0C)
#define GPIO_BSRR(b) REG((b) + 0x10)

#define AFIO_EXTICR4 REG(0x40010000u + 0x14)

#define EXTI_BASE 0x40010400u
#define EXTI_IMR REG(EXTI_BASE + 0x00)
#define EXTI_RTSR REG(EXTI_BASE + 0x08)
#define EXTI_FTSR REG(EXTI_BASE + 0x0C)
#define EXTI_PR REG(EXTI_BASE + 0x14)

#define DMA1_BASE 0x40020000u
#define DMA1_ISR REG(DMA1_BASE + 0x00)
#define DMA1_IFCR REG(DMA1_BASE + 0x04)
#define DMA_CCR(ch) REG(DMA1_BASE + 0x08 + 20u * ((ch) - 1u))
#define DMA_CNDTR(ch) REG(DMA1_BASE + 0x0C + 20u * ((ch) - 1u))
#define DMA_CPAR(ch) REG(DMA1_BASE + 0x10 + 20u * ((ch) - 1u))
#define DMA_CMAR(ch) REG(DMA1_BASE + 0x14 + 20u * ((ch) - 1u))
#define DMA_CCR_EN (1u << 0)
#define DMA_CCR_TCIE (1u << 1)
#define DMA_CCR_DIR (1u << 4)
#define DMA_CCR_CIRC (1u << 5)
#define DMA_CCR_MINC (1u << 7)
#define DMA_CCR_PSIZE16 (1u << 8)
#define DMA_CCR_MSIZE16 (1u << 10)
#define DMA_CCR_PL_VHIGH (3u << 12)

#define ADC1_BASE 0x40012400u
#define ADC1_SR REG(ADC1_BASE + 0x00)
#define ADC1_CR1 REG(ADC1_BASE + 0x04)
#define ADC1_CR2 REG(ADC1_BASE + 0x08)
#define ADC1_SMPR2 REG(ADC1_BASE + 0x10)
#define ADC1_SQR1 REG(ADC1_BASE + 0x2C)
#define ADC1_SQR3 REG(ADC1_BASE + 0x34)
#define ADC1_DR_ADDR (ADC1_BASE + 0x4C)

#define TIM3_BASE 0x40000400u
#define TIM3_CR1 REG(TIM3_BASE + 0x00)
#define TIM3_CR2 REG(TIM3_BASE + 0x04)
#define TIM3_SR REG(TIM3_BASE + 0x10)
#define TIM3_EGR REG(TIM3_BASE + 0x14)
#define TIM3_CNT REG(TIM3_BASE + 0x24)
#define TIM3_PSC REG(TIM3_BASE + 0x28)
#define TIM3_ARR REG(TIM3_BASE + 0x2C)

#define USART1_BASE 0x40013800u
#define USART1_SR REG(USART1_BASE + 0x00)
#define USART1_DR REG(USART1_BASE + 0x04)
#define USART1_DR_ADDR (USART1_BASE + 0x04)
#define USART1_BRR REG(USART1_BASE + 0x08)
#define USART1_CR1 REG(USART1_BASE + 0x0C)
#define USART1_CR3 REG(USART1_BASE + 0x14)

#define NVIC_ISER(n) REG(0xE000E100u + 4u * (n))
#define NVIC_ICER(n) REG(0xE000E180u + 4u * (n))
#define NVIC_ICPR(n) REG(0xE000E280u + 4u * (n))
#define NVIC_IPR(irq) (*(volatile uint8_t *)(0xE000E400u + (irq)))

#define UID_BASE 0x1FFFF7E8u /* 96-bit unique device ID */

/* interrupt numbers (RM0008 table 63, medium density) */
#define IRQ_DMA1_CH1 11
#define IRQ_DMA1_CH4 14
#define IRQ_USART1 37
#define IRQ_EXTI15_10 40

#endif
