/*
 * hw_stm32f103.c - the labrig reference DAQ on an STM32F103C8 "Blue Pill" (register level).
 *
 *   PA0..PA3  ADC1 inputs 0..3: accel, tach, current, strain_bridge (0..3.3 V from the front end)
 *   PB12      crank index pulse (5 V tolerant; active high with a pull-down, or with
 *             -DINDEX_ACTIVE_LOW=1 active low with a pull-up; the leading edge is latched)
 *   PA9/PA10  USART1 TX/RX, 921600 baud 8N1, to a USB-serial adapter (CP2102, CH340, FT232)
 *   PC13      LED (on while streaming)
 *
 * Sampling: TIM3's update event (TRGO) starts one ADC1 scan of the four inputs (55.5-cycle sample
 * time at 12 MHz: 5.7 us per input, 22.7 us per scan); DMA1 channel 1 moves the four results to
 * adc_buf and its transfer-complete interrupt is the core's sample ISR. USART1 sends by DMA1
 * channel 4; received bytes go into a 256-byte ring from the RXNE interrupt.
 */
#include "lr_daq.h"
#include "regs.h"

#define BAUD 921600u
#ifndef INDEX_ACTIVE_LOW
#define INDEX_ACTIVE_LOW 0 /* 1 for an open-collector sensor pulling PB12 low during the pulse */
#endif

static lr_daq daq;
static uint32_t sysclk_hz = 72000000u; /* 64 MHz from the HSI if the crystal does not start */
static volatile uint16_t adc_buf[LR_ANALOG_CHANNELS];
static volatile uint8_t index_latch;
static volatile uint8_t rx_ring[256];
static volatile uint8_t rx_head, rx_tail;
static char serial_text[25];

/* --- clocks ----------------------------------------------------------------------------------- */

static void clock_init(void)
{
    uint32_t n;
    FLASH_ACR = 0x10u | 2u; /* prefetch on, 2 wait states (48..72 MHz) */
    RCC_CR |= 1u << 16;     /* HSEON */
    for (n = 0; n < 500000u && !(RCC_CR & (1u << 17)); ++n) {
    }
    if (RCC_CR & (1u << 17)) {
        /* PLL = HSE 8 MHz x 9 = 72 MHz; AHB /1, APB1 /2 (36 MHz, its timers 72), APB2 /1, ADC /6 */
        RCC_CFGR = (7u << 18) | (1u << 16) | (4u << 8) | (2u << 14);
        sysclk_hz = 72000000u;
    } else {
        /* PLL = HSI/2 4 MHz x 16 = 64 MHz; ADC /6 = 10.7 MHz; 921600 baud is 0.6 % off then */
        RCC_CFGR = (14u << 18) | (4u << 8) | (2u << 14);
        sysclk_hz = 64000000u;
    }
    RCC_CR |= 1u << 24; /* PLLON */
    while (!(RCC_CR & (1u << 25))) {
    }
    RCC_CFGR = (RCC_CFGR & ~3u) | 2u; /* switch to the PLL */
    while ((RCC_CFGR & (3u << 2)) != (2u << 2)) {
    }
    RCC_AHBENR |= 1u << 0;                                                 /* DMA1 */
    RCC_APB2ENR |= (1u << 0) | (1u << 2) | (1u << 3) | (1u << 4) | (1u << 9) | (1u << 14); /* AFIO, GPIOA-C, ADC1, USART1 */
    RCC_APB1ENR |= 1u << 1;                                                /* TIM3 */
}

/* --- pins ------------------------------------------------------------------------------------- */

static void gpio_init(void)
{
    GPIO_CRL(GPIOA_BASE) &= ~0xFFFFu;                                          /* PA0..3 analog */
    GPIO_CRH(GPIOA_BASE) = (GPIO_CRH(GPIOA_BASE) & ~0xFF0u) | 0x8B0u;          /* PA9 AF push-pull, PA10 input pull */
    GPIO_ODR(GPIOA_BASE) |= 1u << 10;                                          /* ... pulled up */
    GPIO_CRH(GPIOB_BASE) = (GPIO_CRH(GPIOB_BASE) & ~(0xFu << 16)) | (0x8u << 16); /* PB12 input pull */
    if (INDEX_ACTIVE_LOW)
        GPIO_ODR(GPIOB_BASE) |= 1u << 12; /* ... pulled up */
    else
        GPIO_ODR(GPIOB_BASE) &= ~(1u << 12); /* ... pulled down */
    GPIO_CRH(GPIOC_BASE) = (GPIO_CRH(GPIOC_BASE) & ~(0xFu << 20)) | (0x2u << 20); /* PC13 output */
    GPIO_BSRR(GPIOC_BASE) = 1u << 13;                                          /* LED off (active low) */
    /* index pulse: EXTI12 on port B, leading edge, latched for the next sample */
    AFIO_EXTICR4 = (AFIO_EXTICR4 & ~0xFu) | 0x1u;
    if (INDEX_ACTIVE_LOW)
        EXTI_FTSR |= 1u << 12;
    else
        EXTI_RTSR |= 1u << 12;
    EXTI_IMR |= 1u << 12;
}

/* --- ADC, timer, DMA -------------------------------------------------------------------------- */

static void delay_cycles(uint32_t n)
{
    while (n--)
        __asm__ volatile("nop");
}

static void adc_init(void)
{
    ADC1_CR1 = 1u << 8;                                 /* SCAN */
    ADC1_SMPR2 = (5u << 0) | (5u << 3) | (5u << 6) | (5u << 9); /* 55.5 cycles on inputs 0..3 */
    ADC1_SQR1 = (LR_ANALOG_CHANNELS - 1u) << 20;        /* 4 conversions */
    ADC1_SQR3 = (0u << 0) | (1u << 5) | (2u << 10) | (3u << 15);
    ADC1_CR2 = 1u;                                      /* ADON: power up */
    delay_cycles(100);                                  /* t_stab 1 us */
    ADC1_CR2 |= 1u << 3;                                /* reset calibration */
    while (ADC1_CR2 & (1u << 3)) {
    }
    ADC1_CR2 |= 1u << 2;                                /* calibrate */
    while (ADC1_CR2 & (1u << 2)) {
    }
    /* regular group on TIM3 TRGO (EXTSEL 100), DMA requests, right-aligned 12 bits */
    ADC1_CR2 = 1u | (1u << 8) | (4u << 17) | (1u << 20);

    DMA_CPAR(1) = ADC1_DR_ADDR;
    DMA_CMAR(1) = (uint32_t)(uintptr_t)adc_buf;
    DMA_CNDTR(1) = LR_ANALOG_CHANNELS;
    DMA_CCR(1) = DMA_CCR_PL_VHIGH | DMA_CCR_MSIZE16 | DMA_CCR_PSIZE16 | DMA_CCR_MINC | DMA_CCR_CIRC | DMA_CCR_TCIE;

    TIM3_CR2 = 2u << 4; /* MMS = update: TRGO starts a scan */
    /* sampling and the index latch share the top priority (they never preempt each other); the
     * UART's receive and transmit interrupts sit below */
    NVIC_IPR(IRQ_DMA1_CH1) = 0x00;
    NVIC_IPR(IRQ_EXTI15_10) = 0x00;
    NVIC_IPR(IRQ_USART1) = 0x40;
    NVIC_IPR(IRQ_DMA1_CH4) = 0x80;
    NVIC_ISER(IRQ_EXTI15_10 / 32) = 1u << (IRQ_EXTI15_10 % 32);
}

static void split_period(uint32_t period_ns, uint32_t *psc, uint32_t *arr)
{
    uint64_t cycles = ((uint64_t)period_ns * (sysclk_hz / 1000000u) + 500u) / 1000u;
    uint32_t p = (uint32_t)((cycles - 1u) / 65536u);
    uint32_t a = (uint32_t)((cycles + (p + 1u) / 2u) / (p + 1u));
    *psc = p;
    *arr = (a ? a : 1u) - 1u;
}

uint32_t hw_timer_period_ns(uint32_t period_ns)
{
    uint32_t psc, arr;
    uint64_t cycles;
    split_period(period_ns, &psc, &arr);
    cycles = (uint64_t)(psc + 1u) * (arr + 1u);
    return (uint32_t)((cycles * 1000u + sysclk_hz / 2000000u) / (sysclk_hz / 1000000u));
}

void hw_timer_start(uint32_t period_ns)
{
    uint32_t psc, arr;
    split_period(period_ns, &psc, &arr);
    DMA_CCR(1) &= ~DMA_CCR_EN; /* restart the ADC buffer at input 0 */
    DMA_CNDTR(1) = LR_ANALOG_CHANNELS;
    DMA1_IFCR = 0xFu;
    DMA_CCR(1) |= DMA_CCR_EN;
    NVIC_ICPR(IRQ_DMA1_CH1 / 32) = 1u << (IRQ_DMA1_CH1 % 32);
    NVIC_ISER(IRQ_DMA1_CH1 / 32) = 1u << (IRQ_DMA1_CH1 % 32);
    index_latch = 0;
    TIM3_PSC = psc;
    TIM3_ARR = arr;
    TIM3_CNT = 0;
    TIM3_EGR = 1u; /* load PSC/ARR; this update also takes the first instant now */
    TIM3_CR1 = 1u;
    GPIO_BSRR(GPIOC_BASE) = 1u << (13 + 16); /* LED on */
}

void hw_timer_stop(void)
{
    TIM3_CR1 = 0;
    delay_cycles(4000); /* let a scan in progress (22.7 us) finish ... */
    NVIC_ICER(IRQ_DMA1_CH1 / 32) = 1u << (IRQ_DMA1_CH1 % 32); /* ... then no more sample interrupts */
    NVIC_ICPR(IRQ_DMA1_CH1 / 32) = 1u << (IRQ_DMA1_CH1 % 32);
    DMA1_IFCR = 0xFu;
    GPIO_BSRR(GPIOC_BASE) = 1u << 13; /* LED off */
}

void DMA1_Channel1_IRQHandler(void)
{
    DMA1_IFCR = 0xFu; /* channel 1 flags */
    lr_daq_sample_isr(&daq);
}

void hw_adc_read(uint16_t out[LR_ANALOG_CHANNELS])
{
    out[0] = adc_buf[0];
    out[1] = adc_buf[1];
    out[2] = adc_buf[2];
    out[3] = adc_buf[3];
}

void EXTI15_10_IRQHandler(void)
{
    EXTI_PR = 1u << 12;
    index_latch = 1;
}

uint16_t hw_index_read(void)
{
    uint16_t word = (uint16_t)((((GPIO_IDR(GPIOB_BASE) >> 12) & 1u) ^ INDEX_ACTIVE_LOW) | index_latch);
    index_latch = 0; /* same priority as the EXTI interrupt: nothing can slip in between */
    return word;
}

void hw_overrun(uint32_t first, uint32_t count)
{
    (void)first; /* the gap is on the wire already; the core counts overrun_samples/overrun_events */
    (void)count;
}

/* --- UART ------------------------------------------------------------------------------------- */

static void usart_init(void)
{
    USART1_BRR = (sysclk_hz + BAUD / 2u) / BAUD; /* APB2 = sysclk: 72e6 / 921600 = 78.125 -> 78 */
    USART1_CR3 = 1u << 7;                         /* DMAT */
    USART1_CR1 = (1u << 13) | (1u << 5) | (1u << 3) | (1u << 2); /* UE, RXNEIE, TE, RE */
    DMA_CPAR(4) = USART1_DR_ADDR;
    DMA_CCR(4) = DMA_CCR_MINC | DMA_CCR_DIR | DMA_CCR_TCIE;
    NVIC_ISER(IRQ_USART1 / 32) = 1u << (IRQ_USART1 % 32);
    NVIC_ISER(IRQ_DMA1_CH4 / 32) = 1u << (IRQ_DMA1_CH4 % 32);
}

void USART1_IRQHandler(void)
{
    uint32_t sr = USART1_SR;
    if (sr & ((1u << 5) | (1u << 3))) { /* RXNE or overrun: reading DR clears both */
        uint8_t b = (uint8_t)USART1_DR;
        uint8_t next = (uint8_t)(rx_head + 1u);
        if (next != rx_tail) { /* a full ring drops the byte: that command frame fails its CRC */
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
}

void DMA1_Channel4_IRQHandler(void)
{
    DMA1_IFCR = 0xFu << 12; /* channel 4 flags; the interrupt only wakes the main loop */
}

size_t hw_uart_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max && rx_tail != rx_head) {
        buf[n++] = rx_ring[rx_tail];
        rx_tail = (uint8_t)(rx_tail + 1u);
    }
    return n;
}

int hw_uart_tx_busy(void) { return (DMA_CCR(4) & DMA_CCR_EN) && DMA_CNDTR(4) != 0; }

void hw_uart_write(const uint8_t *buf, size_t len)
{
    DMA_CCR(4) &= ~DMA_CCR_EN;
    DMA_CMAR(4) = (uint32_t)(uintptr_t)buf;
    DMA_CNDTR(4) = (uint32_t)len;
    DMA_CCR(4) |= DMA_CCR_EN;
}

/* --- identity and main -------------------------------------------------------------------------- */

const char *hw_serial(void)
{
    static const char hex[] = "0123456789ABCDEF";
    const volatile uint8_t *uid = (const volatile uint8_t *)UID_BASE;
    int k;
    for (k = 0; k < 12; ++k) {
        serial_text[2 * k] = hex[uid[k] >> 4];
        serial_text[2 * k + 1] = hex[uid[k] & 15u];
    }
    serial_text[24] = 0;
    return serial_text;
}

int main(void)
{
    clock_init();
    gpio_init();
    usart_init();
    adc_init();
    lr_daq_init(&daq, 0, 0);
    for (;;) {
        lr_daq_poll(&daq);
        __asm__ volatile("wfi"); /* every interrupt (sample, byte received, send done) wakes us */
    }
}
