/*
 * lr_codec.c - the firmware's protocol core as a filter, for the conformance tests.
 *
 *   lr-codec encode   records in: [u32 len][bytes]        out: [u32 len][COBS bytes, no delimiter]
 *   lr-codec decode   records in: [u32 len][COBS bytes]   out: [i32 len or -1][payload]
 *   lr-codec crc      records in: [u32 len][bytes]        out: [u32 crc]
 *   lr-codec data     records in: [u8 stream][u32 first][u16 n][u8 nch][n*nch u16 values]
 *                     out: the DATA frames on the wire, back to back (delimiters included)
 *   lr-codec message  records in: [u8 type][u8 stream][u16 seq][u32 len][JSON text]
 *                     out: the message frames on the wire
 *   lr-codec check    in: a wire stream; out: one text line per non-empty frame, in order:
 *                     "ok TYPE STREAM FIRST N NCH SEQ BODYHEX" or "bad"
 *
 * All integers little-endian. Exit status 0, or 2 for malformed input.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lr_core.h"

#define MAX_REC (1u << 20)

static uint8_t in_buf[MAX_REC], out_buf[LR_COBS_MAX(MAX_REC) + 8], payload[MAX_REC + 64];
static uint16_t values[MAX_REC];

static int get(void *p, size_t n) { return fread(p, 1, n, stdin) == n ? 0 : -1; }

static void put(const void *p, size_t n) { fwrite(p, 1, n, stdout); }

static void put_u32(uint32_t v)
{
    uint8_t b[4];
    lr_put_u32(b, v);
    put(b, 4);
}

static int get_len(uint32_t *len)
{
    uint8_t b[4];
    if (get(b, 4))
        return 1; /* end of input */
    *len = lr_get_u32(b);
    if (*len > MAX_REC) {
        fprintf(stderr, "lr-codec: record of %lu bytes is too long\n", (unsigned long)*len);
        exit(2);
    }
    return 0;
}

static void need(int ok)
{
    if (!ok) {
        fprintf(stderr, "lr-codec: truncated record\n");
        exit(2);
    }
}

int main(int argc, char **argv)
{
    const char *mode = argc > 1 ? argv[1] : "";
    uint32_t len;
    if (!strcmp(mode, "encode") || !strcmp(mode, "decode") || !strcmp(mode, "crc")) {
        while (!get_len(&len)) {
            need(!get(in_buf, len));
            if (mode[0] == 'e') {
                size_t n = lr_cobs_encode(in_buf, len, out_buf);
                put_u32((uint32_t)n);
                put(out_buf, n);
            } else if (mode[0] == 'd') {
                long n = lr_cobs_decode(in_buf, len, out_buf);
                put_u32((uint32_t)(n < 0 ? -1 : n));
                if (n > 0)
                    put(out_buf, (size_t)n);
            } else {
                put_u32(lr_crc32(0, in_buf, len));
            }
        }
    } else if (!strcmp(mode, "data")) {
        uint8_t h[8];
        while (!get(h, 8)) {
            uint16_t n = lr_get_u16(h + 5);
            uint8_t nch = h[7];
            size_t k, count = (size_t)n * nch, plen;
            if (2 * count + LR_DATA_OVERHEAD > sizeof payload) {
                fprintf(stderr, "lr-codec: data record too long\n");
                return 2;
            }
            need(!get(in_buf, 2 * count));
            for (k = 0; k < count; ++k)
                values[k] = lr_get_u16(in_buf + 2 * k);
            plen = lr_data_payload(payload, h[0], lr_get_u32(h + 1), n, nch, values);
            put(out_buf, lr_frame_encode(payload, plen, out_buf));
        }
    } else if (!strcmp(mode, "message")) {
        uint8_t h[8];
        while (!get(h, 8)) {
            size_t plen;
            len = lr_get_u32(h + 4);
            if (len > MAX_REC) {
                fprintf(stderr, "lr-codec: message too long\n");
                return 2;
            }
            need(!get(payload + 5, len));
            plen = lr_message_payload(payload, h[0], h[1], lr_get_u16(h + 2), len);
            put(out_buf, lr_frame_encode(payload, plen, out_buf));
        }
    } else if (!strcmp(mode, "check")) {
        static uint8_t wire[1u << 24];
        size_t n = fread(wire, 1, sizeof wire, stdin), a = 0, b;
        for (b = 0; b <= n; ++b) {
            if (b < n && wire[b] != 0)
                continue;
            if (b > a) { /* a frame wire[a..b) (a trailing piece without delimiter counts too) */
                long m = lr_cobs_decode(wire + a, b - a, payload);
                lr_frame_info fi;
                if (b == n || m < 0 || lr_frame_check(payload, (size_t)m, &fi)) {
                    printf("bad\n");
                } else {
                    size_t k;
                    printf("ok %u %u %lu %u %u %u ", fi.type, fi.stream_id, (unsigned long)fi.first_sample,
                           fi.n_samples, fi.n_channels, fi.seq);
                    for (k = 0; k < fi.body_len; ++k)
                        printf("%02x", payload[fi.body_offset + k]);
                    printf("\n");
                }
            }
            a = b + 1;
        }
    } else {
        fprintf(stderr, "usage: lr-codec encode|decode|crc|data|message|check  (records on stdin)\n");
        return 2;
    }
    return fflush(stdout) ? 1 : 0;
}
