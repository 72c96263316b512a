/*
 * lr_daq.h - the DAQ device: command channel (identify / start / stop / set_period, the JSON
 * replies of docs/protocol.md section 3) and the fixed-rate sampler with two frame buffers.
 *
 * Sampling (lr_daq_sample_isr, one call per instant, interrupt context) writes into one of two
 * frame buffers of LR_FRAME_SAMPLES instants; the main loop (lr_daq_poll) sends full buffers. If
 * both are full when an instant comes (the UART fell behind) the instant is dropped but the
 * sample counter still advances, so the next frame's first_sample jumps and the host's decoder
 * reports exactly the dropped instants as a gap: an overrun is never silent.
 */
#ifndef LR_DAQ_H
#define LR_DAQ_H

#include <stddef.h>
#include <stdint.h>

#include "lr_core.h"
#include "lr_hw.h"

#ifndef LR_FRAME_SAMPLES
#define LR_FRAME_SAMPLES 32 /* instants per DATA frame: 334-byte payload, 336 bytes on the wire */
#endif
#define LR_CHANNELS (LR_ANALOG_CHANNELS + 1)
#ifndef LR_ADC_BITS
#define LR_ADC_BITS 12
#endif
#ifndef LR_ADC_RANGE_V
#define LR_ADC_RANGE_V "20.0" /* span at the front-end input: +-10 V mapped onto the ADC's 0..3.3 V */
#endif
#ifndef LR_BOARD
#define LR_BOARD "host"
#endif
#define LR_FIRMWARE_VERSION "labrig-fw-1.0"
#define LR_DEFAULT_PERIOD_NS 244000u
#ifndef LR_MIN_PERIOD_NS
#define LR_MIN_PERIOD_NS 122000u /* 8196 Hz: ~93 % of a 921600-baud UART with 5 channels */
#endif
#define LR_MAX_PERIOD_NS 100000000u /* 10 Hz */

#define LR_RX_MAX 512  /* longest command frame on the wire */
#define LR_MSG_MAX 1800 /* longest reply payload (identify) */

#define LR_DATA_PAYLOAD (LR_DATA_OVERHEAD + 2 * LR_FRAME_SAMPLES * LR_CHANNELS)

enum { LR_FREE = 0, LR_FILLING = 1, LR_READY = 2 };

typedef struct {
    uint16_t v[LR_FRAME_SAMPLES][LR_CHANNELS];
    uint32_t first;          /* counter of v[0] */
    volatile uint16_t n;     /* instants written */
    volatile uint8_t state;  /* LR_FREE -> (ISR) LR_FILLING -> (ISR) LR_READY -> (main) LR_FREE */
} lr_frame;

typedef struct {
    /* sampler, shared with the ISR */
    lr_frame frame[2];
    volatile int8_t filling;        /* frame being filled, -1: none (pick a free one next instant) */
    volatile uint32_t counter;      /* counter of the next instant (wraps at 2**32) */
    volatile uint8_t running;
    volatile uint32_t drop_first;   /* current overrun: first dropped counter ... */
    volatile uint32_t drop_count;   /* ... and how many so far (0: none) */
    volatile uint32_t overrun_samples; /* all instants ever dropped */
    volatile uint32_t overrun_events;
    /* main loop */
    uint8_t stream_id;
    uint32_t period_ns;
    uint32_t last_sent;             /* counter of the last instant sent */
    uint32_t corrupt_commands;      /* command frames that failed their checks */
    uint8_t rx[LR_RX_MAX];
    size_t rx_len;
    uint8_t rx_skip;                /* 1: an over-long frame is being skipped up to its delimiter */
    uint8_t rx_payload[LR_RX_MAX];
    uint8_t msg_payload[LR_MSG_MAX];
    uint8_t tx_msg[LR_COBS_MAX(LR_MSG_MAX) + 1];
    size_t tx_msg_len;              /* encoded reply waiting to be sent, 0: none */
    uint8_t tx_msg_busy;            /* the UART is sending tx_msg: it must not be overwritten */
    uint8_t tx_data[LR_COBS_MAX(LR_DATA_PAYLOAD) + 1];
    uint8_t data_payload[LR_DATA_PAYLOAD];
} lr_daq;

/* Set up (not streaming). counter: counter of the first instant ever sampled. */
void lr_daq_init(lr_daq *d, uint8_t stream_id, uint32_t counter);

/* ISR: one sampling instant. */
void lr_daq_sample_isr(lr_daq *d);

/* Main loop: take in command bytes, answer commands, send full frames. Never blocks. */
void lr_daq_poll(lr_daq *d);

/* Handle one decoded COMMAND's JSON text; writes the reply's JSON into out (at most cap bytes) and
 * returns its length. Exposed for the host tests; lr_daq_poll uses it. */
size_t lr_daq_command(lr_daq *d, const char *json, size_t len, char *out, size_t cap);

#endif
