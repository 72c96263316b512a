/* lr_core.c - COBS, CRC-32 and frame building/checking of the labrig wire protocol (C99). */
#include "lr_core.h"

/* CRC-32/ISO-HDLC, reflected polynomial 0xEDB88320, one table lookup per byte (1 KiB of flash). */
static const uint32_t crc_table[256] = {
/* branch-free, so each step names c twice, not three times: 2**8 terms per entry, not 3**8 (compile time) */
#define C1(c) (((c) >> 1) ^ (0xEDB88320u & (0u - ((c) & 1u))))
#define C8(c) C1(C1(C1(C1(C1(C1(C1(C1((uint32_t)(c)))))))))
#define R4(n) C8(n), C8((n) + 1), C8((n) + 2), C8((n) + 3)
#define R16(n) R4(n), R4((n) + 4), R4((n) + 8), R4((n) + 12)
#define R64(n) R16(n), R16((n) + 16), R16((n) + 32), R16((n) + 48)
    R64(0), R64(64), R64(128), R64(192)
#undef R64
#undef R16
#undef R4
#undef C8
#undef C1
};

uint32_t lr_crc32(uint32_t crc, const uint8_t *data, size_t len)
{
    crc = ~crc;
    while (len--)
        crc = crc_table[(crc ^ *data++) & 0xFFu] ^ (crc >> 8);
    return ~crc;
}

size_t lr_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst)
{
    uint8_t *out = dst;
    uint8_t *code_at = out++;
    uint8_t code = 1;
    while (len--) {
        uint8_t b = *src++;
        if (b) {
            *out++ = b;
            ++code;
        }
        if (!b || code == 0xFF) { /* a zero, or a full 254-byte run: close the block */
            *code_at = code;
            code = 1;
            code_at = out;
            if (!b || len) /* no new block after a final full run (no trailing 0x01) */
                ++out;
        }
    }
    *code_at = code; /* after a final full run this writes past the end, which is not counted */
    return (size_t)(out - dst);
}

long lr_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst)
{
    size_t i = 0, o = 0;
    if (len == 0)
        return -1;
    while (i < len) {
        uint8_t code = src[i++];
        size_t n;
        if (code == 0)
            return -1;
        n = (size_t)code - 1;
        if (n > len - i)
            return -1; /* the chain overruns the frame */
        while (n--) {
            uint8_t b = src[i++];
            if (b == 0)
                return -1;
            dst[o++] = b;
        }
        if (code != 0xFF && i < len)
            dst[o++] = 0; /* the implied zero of every block but the last */
    }
    return (long)o;
}

void lr_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

void lr_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

uint16_t lr_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

uint32_t lr_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

size_t lr_data_payload(uint8_t *out, uint8_t stream_id, uint32_t first_sample, uint16_t n_samples,
                       uint8_t n_channels, const uint16_t *values)
{
    size_t n_values = (size_t)n_samples * n_channels, k;
    uint8_t *p = out + LR_HEADER_BYTES + LR_DATA_PREFIX_BYTES;
    out[0] = LR_PROTOCOL_VERSION;
    out[1] = LR_TYPE_DATA;
    out[2] = stream_id;
    lr_put_u32(out + 3, first_sample);
    lr_put_u16(out + 7, n_samples);
    out[9] = n_channels;
    for (k = 0; k < n_values; ++k, p += 2)
        lr_put_u16(p, values[k]);
    lr_put_u32(p, lr_crc32(0, out, (size_t)(p - out)));
    return (size_t)(p - out) + LR_CRC_BYTES;
}

size_t lr_message_payload(uint8_t *out, uint8_t type, uint8_t stream_id, uint16_t seq, size_t json_len)
{
    size_t n = LR_HEADER_BYTES + LR_SEQ_BYTES + json_len;
    out[0] = LR_PROTOCOL_VERSION;
    out[1] = type;
    out[2] = stream_id;
    lr_put_u16(out + 3, seq);
    lr_put_u32(out + n, lr_crc32(0, out, n));
    return n + LR_CRC_BYTES;
}

size_t lr_frame_encode(const uint8_t *payload, size_t len, uint8_t *dst)
{
    size_t n = lr_cobs_encode(payload, len, dst);
    dst[n] = 0;
    return n + 1;
}

int lr_frame_check(const uint8_t *payload, size_t len, lr_frame_info *info)
{
    size_t body = len - LR_CRC_BYTES;
    if (len < LR_HEADER_BYTES + LR_CRC_BYTES)
        return -1;
    if (payload[0] != LR_PROTOCOL_VERSION)
        return -1;
    if (payload[1] != LR_TYPE_DATA && payload[1] != LR_TYPE_COMMAND && payload[1] != LR_TYPE_REPLY)
        return -1;
    if (lr_crc32(0, payload, body) != lr_get_u32(payload + body))
        return -1;
    info->type = payload[1];
    info->stream_id = payload[2];
    if (info->type == LR_TYPE_DATA) {
        if (len < LR_DATA_OVERHEAD)
            return -1;
        info->first_sample = lr_get_u32(payload + 3);
        info->n_samples = lr_get_u16(payload + 7);
        info->n_channels = payload[9];
        if (info->n_channels < 1)
            return -1;
        if (len != LR_DATA_OVERHEAD + 2u * info->n_samples * info->n_channels)
            return -1;
        info->body_offset = LR_HEADER_BYTES + LR_DATA_PREFIX_BYTES;
        info->body_len = body - info->body_offset;
        info->seq = 0;
    } else {
        if (len < LR_MESSAGE_OVERHEAD)
            return -1;
        info->seq = lr_get_u16(payload + 3);
        info->body_offset = LR_HEADER_BYTES + LR_SEQ_BYTES;
        info->body_len = body - info->body_offset;
        info->first_sample = 0;
        info->n_samples = 0;
        info->n_channels = 0;
    }
    return 0;
}
