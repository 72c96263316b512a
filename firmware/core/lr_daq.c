/* lr_daq.c - command channel and double-buffered sampler of the labrig reference DAQ (C99). */
#include "lr_daq.h"

/* ------------------------------------------------------------------------------------------ */
/* A tiny JSON writer into a fixed buffer (no printf: the target links no libc).               */

typedef struct {
    char *p;
    size_t cap, len;
} jw;

static void jw_raw(jw *w, const char *s)
{
    while (*s) {
        if (w->len < w->cap)
            w->p[w->len] = *s;
        ++w->len;
        ++s;
    }
}

static void jw_u32(jw *w, uint32_t v)
{
    char tmp[11];
    int i = 10;
    tmp[i] = 0;
    do {
        tmp[--i] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    jw_raw(w, tmp + i);
}

/* The JSON-escaped content of n bytes of s (quote, backslash and control bytes escaped). */
static void jw_esc(jw *w, const char *s, size_t n)
{
    static const char hex[] = "0123456789abcdef";
    char esc[7];
    size_t k;
    for (k = 0; k < n; ++k) {
        unsigned char c = (unsigned char)s[k];
        esc[1] = 0;
        if (c == '"' || c == '\\') {
            esc[0] = '\\';
            esc[1] = (char)c;
            esc[2] = 0;
        } else if (c < 0x20) {
            esc[0] = '\\';
            esc[1] = 'u';
            esc[2] = '0';
            esc[3] = '0';
            esc[4] = hex[c >> 4];
            esc[5] = hex[c & 15];
            esc[6] = 0;
        } else {
            esc[0] = (char)c;
        }
        jw_raw(w, esc);
    }
}

/* A JSON string: n bytes of s, quoted and escaped. */
static void jw_str(jw *w, const char *s, size_t n)
{
    jw_raw(w, "\"");
    jw_esc(w, s, n);
    jw_raw(w, "\"");
}

static size_t cstrlen(const char *s)
{
    size_t n = 0;
    while (s[n])
        ++n;
    return n;
}

/* ------------------------------------------------------------------------------------------ */
/* A tiny validating JSON reader: one object; we keep "cmd" (string) and "period_ns" (number). */

typedef struct {
    const char *s;
    size_t n, i;
} jr;

static void jr_ws(jr *r)
{
    while (r->i < r->n && (r->s[r->i] == ' ' || r->s[r->i] == '\t' || r->s[r->i] == '\n' || r->s[r->i] == '\r'))
        ++r->i;
}

static int jr_lit(jr *r, const char *lit)
{
    size_t k = 0;
    while (lit[k]) {
        if (r->i + k >= r->n || r->s[r->i + k] != lit[k])
            return -1;
        ++k;
    }
    r->i += k;
    return 0;
}

/* A string at r->i: *start and *len get its raw (still escaped) content. */
static int jr_string(jr *r, const char **start, size_t *len)
{
    if (r->i >= r->n || r->s[r->i] != '"')
        return -1;
    *start = r->s + ++r->i;
    while (r->i < r->n) {
        unsigned char c = (unsigned char)r->s[r->i];
        if (c == '"') {
            *len = (size_t)(r->s + r->i - *start);
            ++r->i;
            return 0;
        }
        if (c < 0x20)
            return -1;
        if (c == '\\') {
            if (++r->i >= r->n)
                return -1;
            c = (unsigned char)r->s[r->i];
            if (c == 'u') {
                int k;
                for (k = 0; k < 4; ++k) {
                    char h;
                    if (++r->i >= r->n)
                        return -1;
                    h = r->s[r->i];
                    if (!((h >= '0' && h <= '9') || (h >= 'a' && h <= 'f') || (h >= 'A' && h <= 'F')))
                        return -1;
                }
            } else if (!(c == '"' || c == '\\' || c == '/' || c == 'b' || c == 'f' || c == 'n' || c == 'r' || c == 't')) {
                return -1;
            }
        }
        ++r->i;
    }
    return -1;
}

/* A number at r->i; *whole is set to 1 if it is a plain non-negative integer (no sign, fraction
 * or exponent) that fits in 32 bits, with its value in *value. */
static int jr_number(jr *r, int *whole, uint32_t *value)
{
    size_t start = r->i;
    uint64_t v = 0;
    int plain = 1, digits = 0;
    if (r->i < r->n && r->s[r->i] == '-') {
        plain = 0;
        ++r->i;
    }
    if (r->i < r->n && r->s[r->i] == '0') {
        ++r->i;
        digits = 1;
    } else {
        while (r->i < r->n && r->s[r->i] >= '0' && r->s[r->i] <= '9') {
            v = v * 10u + (uint64_t)(r->s[r->i] - '0');
            if (v > 0xFFFFFFFFu)
                plain = 0, v = 0xFFFFFFFFu + (uint64_t)1;
            ++r->i;
            ++digits;
        }
    }
    if (!digits)
        return -1;
    if (r->i < r->n && r->s[r->i] == '.') {
        plain = 0;
        ++r->i;
        if (r->i >= r->n || r->s[r->i] < '0' || r->s[r->i] > '9')
            return -1;
        while (r->i < r->n && r->s[r->i] >= '0' && r->s[r->i] <= '9')
            ++r->i;
    }
    if (r->i < r->n && (r->s[r->i] == 'e' || r->s[r->i] == 'E')) {
        plain = 0;
        ++r->i;
        if (r->i < r->n && (r->s[r->i] == '+' || r->s[r->i] == '-'))
            ++r->i;
        if (r->i >= r->n || r->s[r->i] < '0' || r->s[r->i] > '9')
            return -1;
        while (r->i < r->n && r->s[r->i] >= '0' && r->s[r->i] <= '9')
            ++r->i;
    }
    (void)start;
    *whole = plain && v <= 0xFFFFFFFFu;
    *value = (uint32_t)(v > 0xFFFFFFFFu ? 0xFFFFFFFFu : v);
    return 0;
}

static int jr_value(jr *r, int depth);

static int jr_container(jr *r, int depth, char close, int keys)
{
    ++r->i;
    jr_ws(r);
    if (r->i < r->n && r->s[r->i] == close) {
        ++r->i;
        return 0;
    }
    for (;;) {
        if (keys) {
            const char *k;
            size_t kl;
            if (jr_string(r, &k, &kl))
                return -1;
            jr_ws(r);
            if (r->i >= r->n || r->s[r->i] != ':')
                return -1;
            ++r->i;
            jr_ws(r);
        }
        if (jr_value(r, depth + 1))
            return -1;
        jr_ws(r);
        if (r->i < r->n && r->s[r->i] == ',') {
            ++r->i;
            jr_ws(r);
            continue;
        }
        if (r->i < r->n && r->s[r->i] == close) {
            ++r->i;
            return 0;
        }
        return -1;
    }
}

static int jr_value(jr *r, int depth)
{
    const char *s;
    size_t l;
    int whole;
    uint32_t v;
    if (depth > 16 || r->i >= r->n)
        return -1;
    switch (r->s[r->i]) {
    case '"': return jr_string(r, &s, &l);
    case '{': return jr_container(r, depth, '}', 1);
    case '[': return jr_container(r, depth, ']', 0);
    case 't': return jr_lit(r, "true");
    case 'f': return jr_lit(r, "false");
    case 'n': return jr_lit(r, "null");
    default: return jr_number(r, &whole, &v);
    }
}

typedef struct {
    const char *cmd; /* NULL: absent or not a string */
    size_t cmd_len;
    int has_period, period_whole, period_bad_type;
    uint32_t period;
} lr_cmd;

static int keyis(const char *k, size_t kl, const char *name)
{
    size_t n = cstrlen(name), i;
    if (kl != n)
        return 0;
    for (i = 0; i < n; ++i)
        if (k[i] != name[i])
            return 0;
    return 1;
}

/* Parse one command object; -1 if the text is not one JSON object. */
static int parse_command(const char *s, size_t n, lr_cmd *c)
{
    jr r;
    r.s = s;
    r.n = n;
    r.i = 0;
    c->cmd = 0;
    c->cmd_len = 0;
    c->has_period = c->period_whole = c->period_bad_type = 0;
    c->period = 0;
    jr_ws(&r);
    if (r.i >= r.n || r.s[r.i] != '{')
        return -1;
    ++r.i;
    jr_ws(&r);
    if (r.i < r.n && r.s[r.i] == '}') {
        ++r.i;
    } else {
        for (;;) {
            const char *k;
            size_t kl;
            if (jr_string(&r, &k, &kl))
                return -1;
            jr_ws(&r);
            if (r.i >= r.n || r.s[r.i] != ':')
                return -1;
            ++r.i;
            jr_ws(&r);
            if (keyis(k, kl, "cmd") && r.i < r.n && r.s[r.i] == '"') {
                if (jr_string(&r, &c->cmd, &c->cmd_len))
                    return -1;
            } else if (keyis(k, kl, "period_ns")) {
                c->has_period = 1;
                if (r.i < r.n && (r.s[r.i] == '-' || (r.s[r.i] >= '0' && r.s[r.i] <= '9'))) {
                    if (jr_number(&r, &c->period_whole, &c->period))
                        return -1;
                } else {
                    c->period_bad_type = 1;
                    if (jr_value(&r, 1))
                        return -1;
                }
            } else {
                if (keyis(k, kl, "cmd"))
                    c->cmd = 0; /* a later non-string "cmd" wins, as in Python's json */
                if (jr_value(&r, 1))
                    return -1;
            }
            jr_ws(&r);
            if (r.i < r.n && r.s[r.i] == ',') {
                ++r.i;
                jr_ws(&r);
                continue;
            }
            if (r.i < r.n && r.s[r.i] == '}') {
                ++r.i;
                break;
            }
            return -1;
        }
    }
    jr_ws(&r);
    return r.i == r.n ? 0 : -1;
}

/* ------------------------------------------------------------------------------------------ */
/* The sampler                                                                                 */

void lr_daq_init(lr_daq *d, uint8_t stream_id, uint32_t counter)
{
    size_t k;
    uint8_t *p = (uint8_t *)d;
    for (k = 0; k < sizeof *d; ++k)
        p[k] = 0;
    d->stream_id = stream_id;
    d->counter = counter;
    d->filling = -1;
    d->period_ns = hw_timer_period_ns(LR_DEFAULT_PERIOD_NS);
    d->last_sent = counter - 1u;
}

void lr_daq_sample_isr(lr_daq *d)
{
    uint32_t c;
    int8_t f;
    lr_frame *fr;
    uint16_t *v;
    if (!d->running)
        return;
    c = d->counter;
    d->counter = c + 1u; /* advances for every instant, sent or dropped: a drop becomes a gap */
    f = d->filling;
    if (f < 0) {
        if (d->frame[0].state == LR_FREE)
            f = 0;
        else if (d->frame[1].state == LR_FREE)
            f = 1;
        else { /* both buffers wait for the UART: overrun, this instant is lost */
            if (d->drop_count++ == 0) {
                d->drop_first = c;
                ++d->overrun_events;
            }
            ++d->overrun_samples;
            (void)hw_index_read(); /* an index edge latched now falls into the gap */
            return;
        }
        if (d->drop_count) {
            hw_overrun(d->drop_first, d->drop_count);
            d->drop_count = 0;
        }
        fr = &d->frame[f];
        fr->first = c;
        fr->n = 0;
        fr->state = LR_FILLING;
        d->filling = f;
    }
    fr = &d->frame[f];
    v = fr->v[fr->n];
    hw_adc_read(v);
    v[LR_ANALOG_CHANNELS] = hw_index_read();
    if (++fr->n == LR_FRAME_SAMPLES) {
        fr->state = LR_READY;
        d->filling = -1;
    }
}

static void sampler_stop(lr_daq *d)
{
    hw_timer_stop();
    d->running = 0;
    if (d->drop_count) {
        hw_overrun(d->drop_first, d->drop_count);
        d->drop_count = 0;
    }
}

/* The frame to send next (the older of two ready ones), -1 if none. */
static int oldest_ready(const lr_daq *d)
{
    int a = d->frame[0].state == LR_READY, b = d->frame[1].state == LR_READY;
    if (a && b)
        return (int32_t)(d->frame[0].first - d->frame[1].first) < 0 ? 0 : 1;
    return a ? 0 : b ? 1 : -1;
}

/* ------------------------------------------------------------------------------------------ */
/* Commands                                                                                    */

/* {"ok":false,"error":"<what>\"<name>\"<rest>"}: name is the (raw, still escaped) command
 * name as received, shown escaped once more and cut to 32 bytes. */
static void reply_error(jw *w, const char *what, const char *name, size_t name_len, const char *rest)
{
    jw_raw(w, "{\"ok\":false,\"error\":\"");
    jw_raw(w, what);
    jw_raw(w, "\\\"");
    jw_esc(w, name, name_len > 32 ? 32 : name_len);
    jw_raw(w, "\\\"");
    jw_raw(w, rest);
    jw_raw(w, "\"}");
}

static const char *const CHANNELS_JSON =
    "[{\"name\":\"accel\",\"physical_name\":\"accel_m_s2\",\"units\":\"m/s^2\",\"sensor\":\"Accelerometer\","
    "\"calibration\":{\"sensitivity_V_per_g\":0.01,\"zero_offset_V\":0.0,\"range_g\":500.0,\"adc\":ADC}},"
    "{\"name\":\"tach\",\"physical_name\":\"crank_speed_rpm\",\"units\":\"rpm\",\"sensor\":\"Tachometer\","
    "\"calibration\":{\"volts_per_krpm\":3.0,\"pulley_ratio\":3.0,\"index_bit\":0,\"adc\":ADC}},"
    "{\"name\":\"current\",\"physical_name\":\"current_A\",\"units\":\"A\",\"sensor\":\"MotorCurrentSensor\","
    "\"calibration\":{\"sensitivity_V_per_A\":0.1,\"zero_offset_V\":2.5,\"adc\":ADC}},"
    "{\"name\":\"strain_bridge\",\"physical_name\":\"strain_bridge_V\",\"units\":\"V\","
    "\"sensor\":\"StrainBridgeAmplifier\",\"calibration\":{\"excitation_V\":5.0,\"gain\":500.0,"
    "\"gauge_factor\":2.0,\"gauge_resistance_ohm\":350.0,\"lead_resistance_ohm\":0.0,"
    "\"bridge\":\"half-bending\",\"zero_offset_V\":0.0,\"max_imbalance_V\":2.0,\"adc\":ADC}},"
    "{\"name\":\"digital\",\"physical_name\":\"digital_bits\",\"units\":\"1\",\"sensor\":\"DigitalChannel\","
    "\"calibration\":{\"index_bit\":0}}]";

static void identify(lr_daq *d, jw *w)
{
    const char *s = CHANNELS_JSON;
    const char *serial = hw_serial();
    jw_raw(w, "{\"ok\":true,\"device\":\"labrig reference DAQ\",\"kind\":\"daq\",\"serial\":");
    jw_str(w, serial, cstrlen(serial));
    jw_raw(w, ",\"firmware\":\"" LR_FIRMWARE_VERSION " (" LR_BOARD ")\",\"protocol\":");
    jw_u32(w, LR_PROTOCOL_VERSION);
    jw_raw(w, ",\"sample_period_ns\":");
    jw_u32(w, d->period_ns);
    jw_raw(w, ",\"channels\":");
    while (*s) { /* the channel table, with each ADC placeholder filled in */
        if (s[0] == 'A' && s[1] == 'D' && s[2] == 'C') {
            jw_raw(w, "{\"bits\":");
            jw_u32(w, LR_ADC_BITS);
            jw_raw(w, ",\"range_V\":" LR_ADC_RANGE_V "}");
            s += 3;
        } else {
            char one[2];
            one[0] = *s++;
            one[1] = 0;
            jw_raw(w, one);
        }
    }
    jw_raw(w, "}");
}

static uint32_t start(lr_daq *d)
{
    if (d->running) /* a start while streaming restarts: frames not yet sent are dropped (a gap) */
        sampler_stop(d);
    d->frame[0].state = LR_FREE;
    d->frame[1].state = LR_FREE;
    d->filling = -1;
    d->drop_count = 0;
    d->running = 1;
    hw_timer_start(d->period_ns);
    return d->counter;
}

/* Stop sampling; the part-filled frame is sent too (before the reply). Returns the counter of
 * the last instant that will have been sent. */
static uint32_t stop(lr_daq *d)
{
    int f;
    uint32_t last = d->last_sent;
    if (d->running)
        sampler_stop(d);
    if (d->filling >= 0) {
        lr_frame *fr = &d->frame[(int)d->filling];
        fr->state = fr->n ? LR_READY : LR_FREE;
        d->filling = -1;
    }
    for (f = 0; f < 2; ++f) {
        const lr_frame *fr = &d->frame[f];
        if (fr->state == LR_READY && (int32_t)(fr->first + fr->n - 1u - last) > 0)
            last = fr->first + fr->n - 1u;
    }
    return last;
}

size_t lr_daq_command(lr_daq *d, const char *json, size_t len, char *out, size_t cap)
{
    jw w;
    lr_cmd c;
    w.p = out;
    w.cap = cap;
    w.len = 0;
    if (parse_command(json, len, &c)) {
        jw_raw(&w, "{\"ok\":false,\"error\":\"command is not one JSON object; send e.g. {\\\"cmd\\\":\\\"identify\\\"}\"}");
    } else if (!c.cmd) {
        jw_raw(&w, "{\"ok\":false,\"error\":\"command has no \\\"cmd\\\" string; use identify, start, stop or set_period\"}");
    } else if (keyis(c.cmd, c.cmd_len, "identify")) {
        identify(d, &w);
    } else if (keyis(c.cmd, c.cmd_len, "start")) {
        jw_raw(&w, "{\"ok\":true,\"first_sample\":");
        jw_u32(&w, start(d));
        jw_raw(&w, "}");
    } else if (keyis(c.cmd, c.cmd_len, "stop")) {
        jw_raw(&w, "{\"ok\":true,\"last_sample\":");
        jw_u32(&w, stop(d));
        jw_raw(&w, "}");
    } else if (keyis(c.cmd, c.cmd_len, "set_period")) {
        if (!c.has_period || c.period_bad_type || !c.period_whole || c.period < LR_MIN_PERIOD_NS ||
            c.period > LR_MAX_PERIOD_NS) {
            jw_raw(&w, "{\"ok\":false,\"error\":\"set_period needs period_ns, a whole number of ns from ");
            jw_u32(&w, LR_MIN_PERIOD_NS);
            jw_raw(&w, " to ");
            jw_u32(&w, LR_MAX_PERIOD_NS);
            jw_raw(&w, "\"}");
        } else if (d->running) {
            jw_raw(&w, "{\"ok\":false,\"error\":\"cannot change the period while streaming; send stop first\"}");
        } else {
            d->period_ns = hw_timer_period_ns(c.period);
            jw_raw(&w, "{\"ok\":true,\"period_ns\":");
            jw_u32(&w, d->period_ns);
            jw_raw(&w, "}");
        }
    } else {
        reply_error(&w, "unknown command ", c.cmd, c.cmd_len, "; use identify, start, stop or set_period");
    }
    if (w.len > w.cap) /* cannot happen with LR_MSG_MAX; never send a cut-off object */
        return 0;
    return w.len;
}

/* ------------------------------------------------------------------------------------------ */
/* Main loop                                                                                   */

static void take_frame(lr_daq *d)
{
    long n;
    lr_frame_info info;
    n = lr_cobs_decode(d->rx, d->rx_len, d->rx_payload);
    if (n < 0 || lr_frame_check(d->rx_payload, (size_t)n, &info) || info.type != LR_TYPE_COMMAND) {
        ++d->corrupt_commands; /* nothing to answer: the host times out and names the problem */
        return;
    }
    {
        size_t json_len = lr_daq_command(d, (const char *)d->rx_payload + info.body_offset, info.body_len,
                                         (char *)d->msg_payload + LR_HEADER_BYTES + LR_SEQ_BYTES,
                                         LR_MSG_MAX - LR_MESSAGE_OVERHEAD);
        size_t plen;
        if (!json_len)
            return;
        plen = lr_message_payload(d->msg_payload, LR_TYPE_REPLY, d->stream_id, info.seq, json_len);
        d->tx_msg_len = lr_frame_encode(d->msg_payload, plen, d->tx_msg);
    }
}

void lr_daq_poll(lr_daq *d)
{
    uint8_t b;
    int busy = hw_uart_tx_busy();
    if (!busy)
        d->tx_msg_busy = 0;
    /* receive: one command at a time, while the reply buffer is free */
    while (!d->tx_msg_len && !d->tx_msg_busy && hw_uart_read(&b, 1)) {
        if (b == 0) {
            if (!d->rx_skip && d->rx_len)
                take_frame(d);
            else if (d->rx_skip)
                ++d->corrupt_commands;
            d->rx_len = 0;
            d->rx_skip = 0;
        } else if (d->rx_len < LR_RX_MAX) {
            d->rx[d->rx_len++] = b;
        } else {
            d->rx_skip = 1; /* longer than any command: skip to the next delimiter */
        }
    }
    /* transmit: replies first while streaming; once stopped the last frames go before the reply */
    if (!busy) {
        int f = oldest_ready(d);
        if (d->tx_msg_len && (d->running || f < 0)) {
            d->tx_msg_busy = 1;
            hw_uart_write(d->tx_msg, d->tx_msg_len);
            d->tx_msg_len = 0;
        } else if (f >= 0) {
            lr_frame *fr = &d->frame[f];
            size_t plen = lr_data_payload(d->data_payload, d->stream_id, fr->first, fr->n, LR_CHANNELS,
                                          &fr->v[0][0]);
            size_t wire = lr_frame_encode(d->data_payload, plen, d->tx_data);
            d->last_sent = fr->first + fr->n - 1u;
            fr->state = LR_FREE; /* copied out: the sampler may fill it again */
            hw_uart_write(d->tx_data, wire);
        }
    }
}
