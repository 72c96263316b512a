/*
 * lr_hw.h - the hardware interface of the labrig reference DAQ firmware.
 *
 * The portable core (lr_core.c, lr_daq.c) calls only these functions; each board supplies them
 * (host/hw_host.c: a pseudo-terminal and a deterministic signal source; stm32f103/hw_stm32f103.c:
 * the "Blue Pill" board). All functions are called from the main loop unless marked "ISR".
 *
 * The board calls lr_daq_sample_isr() once per sampling instant (from its timer/ADC interrupt)
 * while the timer runs, and lr_daq_poll() from its main loop as often as it can.
 */
#ifndef LR_HW_H
#define LR_HW_H

#include <stddef.h>
#include <stdint.h>

#define LR_ANALOG_CHANNELS 4 /* accel, tach, current, strain_bridge; the digital word is channel 4 */

/* ISR: the latest conversion of the analog inputs, raw ADC counts (offset binary, LR_ADC_BITS bits). */
void hw_adc_read(uint16_t out[LR_ANALOG_CHANNELS]);

/* ISR: the digital input word of this instant; bit 0 = crank index pulse. A board that latches the
 * pulse's edge in an interrupt returns (level | latched edge) and clears the latch. */
uint16_t hw_index_read(void);

/* Bytes received on the UART since the last call (non-blocking): copies at most max bytes. */
size_t hw_uart_read(uint8_t *buf, size_t max);

/* Start sending len bytes from buf (e.g. by DMA). buf stays untouched until hw_uart_tx_busy() is 0.
 * Only called when hw_uart_tx_busy() is 0. */
void hw_uart_write(const uint8_t *buf, size_t len);

/* Non-zero while a hw_uart_write() is still in progress. */
int hw_uart_tx_busy(void);

/* The sampling period the timer can realise closest to period_ns (ns); does not change the timer. */
uint32_t hw_timer_period_ns(uint32_t period_ns);

/* Start calling lr_daq_sample_isr() every period_ns (a value hw_timer_period_ns() returned). */
void hw_timer_start(uint32_t period_ns);

/* Stop the sampling interrupt; after return lr_daq_sample_isr() is not running and will not run. */
void hw_timer_stop(void);

/* ISR: an overrun ended: count samples from counter first were dropped because both frame
 * buffers were full. The gap is already visible to the host (the next frame's counter jumps);
 * this hook only lets a board count or log it (may do nothing). */
void hw_overrun(uint32_t first, uint32_t count);

/* Board description for the identify reply: a short serial number (ASCII, no quotes). */
const char *hw_serial(void);

#endif
