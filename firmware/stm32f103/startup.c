/* startup.c - vector table, reset handler and the four memory functions GCC may call
 * (-ffreestanding still needs memcpy/memmove/memset/memcmp), for the STM32F103 (Cortex-M3). */
#include <stddef.h>
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void DMA1_Channel1_IRQHandler(void);
void DMA1_Channel4_IRQHandler(void);
void USART1_IRQHandler(void);
void EXTI15_10_IRQHandler(void);

void Default_Handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata)
        *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;)
        *dst++ = 0;
    main();
    for (;;) {
    }
}

typedef void (*vector)(void);

/* 16 system vectors, then the 43 interrupts of a medium-density STM32F103 */
__attribute__((section(".isr_vector"), used)) static const vector vectors[16 + 43] = {
    [0] = (vector)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler, /* NMI */
    [3] = Default_Handler, /* HardFault */
    [4] = Default_Handler, [5] = Default_Handler, [6] = Default_Handler,
    [11] = Default_Handler, [12] = Default_Handler, [14] = Default_Handler, [15] = Default_Handler,
    [16 + 0] = Default_Handler, [16 + 1] = Default_Handler, [16 + 2] = Default_Handler,
    [16 + 3] = Default_Handler, [16 + 4] = Default_Handler, [16 + 5] = Default_Handler,
    [16 + 6] = Default_Handler, [16 + 7] = Default_Handler, [16 + 8] = Default_Handler,
    [16 + 9] = Default_Handler, [16 + 10] = Default_Handler,
    [16 + 11] = DMA1_Channel1_IRQHandler,
    [16 + 12] = Default_Handler, [16 + 13] = Default_Handler,
    [16 + 14] = DMA1_Channel4_IRQHandler,
    [16 + 15] = Default_Handler, [16 + 16] = Default_Handler, [16 + 17] = Default_Handler,
    [16 + 18] = Default_Handler, [16 + 19] = Default_Handler, [16 + 20] = Default_Handler,
    [16 + 21] = Default_Handler, [16 + 22] = Default_Handler, [16 + 23] = Default_Handler,
    [16 + 24] = Default_Handler, [16 + 25] = Default_Handler, [16 + 26] = Default_Handler,
    [16 + 27] = Default_Handler, [16 + 28] = Default_Handler, [16 + 29] = Default_Handler,
    [16 + 30] = Default_Handler, [16 + 31] = Default_Handler, [16 + 32] = Default_Handler,
    [16 + 33] = Default_Handler, [16 + 34] = Default_Handler, [16 + 35] = Default_Handler,
    [16 + 36] = Default_Handler,
    [16 + 37] = USART1_IRQHandler,
    [16 + 38] = Default_Handler, [16 + 39] = Default_Handler,
    [16 + 40] = EXTI15_10_IRQHandler,
    [16 + 41] = Default_Handler, [16 + 42] = Default_Handler,
};

void *memcpy(void *d, const void *s, size_t n);
void *memmove(void *d, const void *s, size_t n);
void *memset(void *d, int c, size_t n);
int memcmp(const void *a, const void *b, size_t n);

void *memcpy(void *d, const void *s, size_t n)
{
    uint8_t *o = d;
    const uint8_t *i = s;
    while (n--)
        *o++ = *i++;
    return d;
}

void *memmove(void *d, const void *s, size_t n)
{
    uint8_t *o = d;
    const uint8_t *i = s;
    if (o < i)
        while (n--)
            *o++ = *i++;
    else
        while (n--)
            o[n] = i[n];
    return d;
}

void *memset(void *d, int c, size_t n)
{
    uint8_t *o = d;
    while (n--)
        *o++ = (uint8_t)c;
    return d;
}

int memcmp(const void *a, const void *b, size_t n)
{
    const uint8_t *x = a, *y = b;
    for (; n--; ++x, ++y)
        if (*x != *y)
            return *x < *y ? -1 : 1;
    return 0;
}
