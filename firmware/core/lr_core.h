/*
 * lr_core.h - the labrig wire protocol (docs/protocol.md, version 1) in portable C99:
 * COBS, CRC-32/ISO-HDLC, the payload builders and a frame checker. No allocation, no libc
 * beyond <stdint.h>/<stddef.h>: the same code runs on the host and on a microcontroller.
 */
#ifndef LR_CORE_H
#define LR_CORE_H

#include <stddef.h>
#include <stdint.h>

#define LR_PROTOCOL_VERSION 1
#define LR_TYPE_DATA 1
#define LR_TYPE_COMMAND 2
#define LR_TYPE_REPLY 3

#define LR_HEADER_BYTES 3
#define LR_DATA_PREFIX_BYTES 7 /* first_sample u32, n_samples u16, n_channels u8 */
#define LR_CRC_BYTES 4
#define LR_SEQ_BYTES 2
#define LR_DATA_OVERHEAD (LR_HEADER_BYTES + LR_DATA_PREFIX_BYTES + LR_CRC_BYTES) /* 14 */
#define LR_MESSAGE_OVERHEAD (LR_HEADER_BYTES + LR_SEQ_BYTES + LR_CRC_BYTES)      /* 9 */

/* Worst-case COBS output for n input bytes (code bytes included, delimiter excluded). */
#define LR_COBS_MAX(n) ((n) + 1 + (n) / 254)

/* CRC-32/ISO-HDLC (zlib.crc32): start with crc = 0, feed pieces, the result is the CRC. */
uint32_t lr_crc32(uint32_t crc, const uint8_t *data, size_t len);

/* COBS-encode len bytes of src into dst (at least LR_COBS_MAX(len) bytes; no 0x00 delimiter is
 * written). Returns the encoded length. Wikipedia convention: no final 0x01 after a 254-byte run. */
size_t lr_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst);

/* COBS-decode len bytes of src (no delimiter) into dst (at least len bytes; may equal src).
 * Returns the decoded length, or -1 if src is empty, holds a 0x00 or its code chain does not end
 * exactly at its end. Accepts the final 0x01 after a 254-byte run that some encoders add. */
long lr_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst);

/* Little-endian stores/loads. */
void lr_put_u16(uint8_t *p, uint16_t v);
void lr_put_u32(uint8_t *p, uint32_t v);
uint16_t lr_get_u16(const uint8_t *p);
uint32_t lr_get_u32(const uint8_t *p);

/* Build a DATA payload (header, body, CRC) into out (LR_DATA_OVERHEAD + 2*n*nch bytes): values are
 * n_samples x n_channels counts, sample-major. Returns the payload length. */
size_t lr_data_payload(uint8_t *out, uint8_t stream_id, uint32_t first_sample, uint16_t n_samples,
                       uint8_t n_channels, const uint16_t *values);

/* Finish a COMMAND/REPLY payload whose JSON text already sits at out + 5 (json_len bytes): writes
 * the header, seq and CRC. Returns the payload length (json_len + LR_MESSAGE_OVERHEAD). */
size_t lr_message_payload(uint8_t *out, uint8_t type, uint8_t stream_id, uint16_t seq, size_t json_len);

/* COBS-encode a payload and append the 0x00 delimiter; dst holds LR_COBS_MAX(len) + 1 bytes.
 * Returns the number of bytes on the wire. */
size_t lr_frame_encode(const uint8_t *payload, size_t len, uint8_t *dst);

/* What lr_frame_check found in a decoded payload. */
typedef struct {
    uint8_t type;          /* LR_TYPE_* */
    uint8_t stream_id;
    /* DATA */
    uint32_t first_sample;
    uint16_t n_samples;
    uint8_t n_channels;
    /* COMMAND / REPLY */
    uint16_t seq;
    size_t body_offset;    /* DATA: offset of the values; messages: offset of the JSON text */
    size_t body_len;       /* bytes of values / JSON text */
} lr_frame_info;

/* Check a decoded payload as docs/protocol.md section 4 does (length >= 7, version, known type, CRC,
 * DATA: n_channels >= 1 and the exact length; messages: at least the seq). The JSON itself is
 * checked by whoever reads it. Returns 0 and fills info if the frame is good, -1 otherwise. */
int lr_frame_check(const uint8_t *payload, size_t len, lr_frame_info *info);

#endif
