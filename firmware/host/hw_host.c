/*
 * hw_host.c - the host build of the labrig reference DAQ: the portable core served on a
 * pseudo-terminal, sampling a deterministic signal source in real time.
 *
 *   labrig-fw-host [--speed RPM] [--counter-start N] [--stall TICK:LEN]... [--log FILE] [--serial S]
 *
 * Prints the pty's path as its first line on stdout, then serves until SIGTERM/SIGINT.
 *
 * The sampling timer is the monotonic clock: every period one instant (a "tick") is taken, and
 * after each tick the main loop runs, exactly as on the board. A process that was not scheduled
 * for a while catches up tick by tick, so the data do not depend on the machine's load.
 *
 * --stall TICK:LEN injects an overrun: the UART is busy (accepts nothing) for the LEN ticks
 * TICK .. TICK+LEN-1 after each start (tick 0 is the first instant). While it is busy the two
 * frame buffers fill; instants that find both full are dropped and reach the host as a gap.
 * --log FILE appends one line per event: "start FIRST", "overrun FIRST COUNT", "stop".
 *
 * The signal source (docs/firmware.md, "Host build"), for tick k (0 at start) and speed RPM:
 *   inc   = floor(RPM * 244 * 2**32 / 60000000)           phase step per tick (u32)
 *   phase = (k * inc) mod 2**32
 *   tri   = phase < 2**31 ? phase >> 20 : (2**32 - 1 - phase) >> 20        (0 .. 2047)
 *   h(c)  = lowbias32(5 * k + c) for analog channel c = 0..3               (u32 hash)
 *   accel   = 1536 + tri / 2 + (h(0) & 31)
 *   tach    = 2048 + RPM * 36864 / 20000 + (h(1) & 7)
 *   current = 2591 + (tri >> 6) + (h(2) & 3)
 *   strain  = 1988 + (tri >> 4) + (h(3) & 3)
 *   digital = phase < 4 * inc ? 1 : 0                        (crank index pulse, 4 ticks wide)
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "lr_daq.h"

#define MAX_STALLS 256

static lr_daq daq;
static int master_fd = -1;
static volatile sig_atomic_t quit;
static FILE *log_file;

static uint32_t speed_rpm = 277;
static uint32_t phase_inc;
static struct { uint32_t at, len; } stalls[MAX_STALLS];
static int n_stalls;
static const char *serial = "HOST-0001";

static int timer_on;
static uint32_t timer_period_ns;
static uint64_t next_tick_ns;
static uint32_t tick;     /* ticks since start (index of the next instant) */
static uint32_t cur_tick; /* index of the instant being sampled */

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static void log_line(const char *fmt, unsigned long a, unsigned long b)
{
    if (!log_file)
        return;
    fprintf(log_file, fmt, a, b);
    fflush(log_file);
}

/* --- the signal source ------------------------------------------------------------------ */

static uint32_t lowbias32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

static uint32_t phase_of(uint32_t k) { return k * phase_inc; }

static uint32_t tri_of(uint32_t phase) { return phase < 0x80000000u ? phase >> 20 : (0xFFFFFFFFu - phase) >> 20; }

void hw_adc_read(uint16_t out[LR_ANALOG_CHANNELS])
{
    uint32_t k = cur_tick, tri = tri_of(phase_of(k));
    out[0] = (uint16_t)(1536u + tri / 2u + (lowbias32(5u * k + 0u) & 31u));
    out[1] = (uint16_t)(2048u + speed_rpm * 36864u / 20000u + (lowbias32(5u * k + 1u) & 7u));
    out[2] = (uint16_t)(2591u + (tri >> 6) + (lowbias32(5u * k + 2u) & 3u));
    out[3] = (uint16_t)(1988u + (tri >> 4) + (lowbias32(5u * k + 3u) & 3u));
}

uint16_t hw_index_read(void) { return phase_of(cur_tick) < 4u * phase_inc ? 1u : 0u; }

/* --- UART on the pty ---------------------------------------------------------------------- */

static uint8_t rx_buf[4096];
static size_t rx_pos, rx_len;

size_t hw_uart_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max) {
        if (rx_pos == rx_len) {
            ssize_t got = read(master_fd, rx_buf, sizeof rx_buf);
            if (got <= 0)
                break;
            rx_pos = 0;
            rx_len = (size_t)got;
        }
        buf[n++] = rx_buf[rx_pos++];
    }
    return n;
}

int hw_uart_tx_busy(void)
{
    int s;
    if (!timer_on || tick == 0)
        return 0;
    for (s = 0; s < n_stalls; ++s)
        if (cur_tick - stalls[s].at < stalls[s].len) /* at <= cur_tick < at + len */
            return 1;
    return 0;
}

/* A UART that is never slower than the ticks: the write completes (waiting for the reader if the
 * pty is full; the ticks then catch up), so only --stall makes overruns. */
void hw_uart_write(const uint8_t *buf, size_t len)
{
    while (len && !quit) {
        ssize_t n = write(master_fd, buf, len);
        if (n > 0) {
            buf += n;
            len -= (size_t)n;
        } else if (n < 0 && errno != EAGAIN && errno != EINTR) {
            fprintf(stderr, "labrig-fw-host: cannot write to the pty: %s\n", strerror(errno));
            quit = 1;
        } else {
            struct pollfd p = {master_fd, POLLOUT, 0};
            poll(&p, 1, 100);
        }
    }
}

/* --- timer -------------------------------------------------------------------------------- */

uint32_t hw_timer_period_ns(uint32_t period_ns) { return period_ns; }

void hw_timer_start(uint32_t period_ns)
{
    timer_period_ns = period_ns;
    tick = 0;
    next_tick_ns = now_ns() + period_ns;
    timer_on = 1;
    log_line("start %lu%.0lu\n", (unsigned long)daq.counter, 0);
}

void hw_timer_stop(void)
{
    if (timer_on)
        log_line("stop%.0lu%.0lu\n", 0, 0);
    timer_on = 0;
}

void hw_overrun(uint32_t first, uint32_t count) { log_line("overrun %lu %lu\n", first, count); }

const char *hw_serial(void) { return serial; }

/* --- main --------------------------------------------------------------------------------- */

static void on_signal(int sig)
{
    (void)sig;
    quit = 1;
}

static void usage(void)
{
    fprintf(stderr, "usage: labrig-fw-host [--speed RPM] [--counter-start N] [--stall TICK:LEN]... "
                    "[--log FILE] [--serial S]\n");
    exit(2);
}

static unsigned long parse_ul(const char *what, const char *s, unsigned long max)
{
    char *end;
    unsigned long v;
    errno = 0;
    v = strtoul(s, &end, 10);
    if (errno || end == s || *end || v > max || s[0] == '-') {
        fprintf(stderr, "labrig-fw-host: %s must be a whole number 0..%lu, got %s\n", what, max, s);
        exit(2);
    }
    return v;
}

static void poll_main(void)
{
    int k;
    for (k = 0; k < 3; ++k) /* a reply and two frames fit in one pass of an idle UART */
        lr_daq_poll(&daq);
}

int main(int argc, char **argv)
{
    int i, slave_fd;
    uint32_t counter_start = 0;
    const char *path;
    struct termios t;
    struct sigaction sa;

    for (i = 1; i < argc; ++i) {
        const char *a = argv[i];
        if (i + 1 >= argc)
            usage();
        if (!strcmp(a, "--speed")) {
            speed_rpm = (uint32_t)parse_ul("--speed", argv[++i], 5000);
            if (!speed_rpm) {
                fprintf(stderr, "labrig-fw-host: --speed must be at least 1 rpm\n");
                return 2;
            }
        } else if (!strcmp(a, "--counter-start")) {
            counter_start = (uint32_t)parse_ul("--counter-start", argv[++i], 0xFFFFFFFFul);
        } else if (!strcmp(a, "--stall")) {
            char tick_text[24];
            const char *colon = strchr(argv[++i], ':');
            if (!colon || n_stalls == MAX_STALLS || (size_t)(colon - argv[i]) >= sizeof tick_text) {
                fprintf(stderr, "labrig-fw-host: --stall takes TICK:LEN (at most %d of them)\n", MAX_STALLS);
                return 2;
            }
            memcpy(tick_text, argv[i], (size_t)(colon - argv[i]));
            tick_text[colon - argv[i]] = 0;
            stalls[n_stalls].at = (uint32_t)parse_ul("--stall TICK", tick_text, 0xFFFFFFFFul);
            stalls[n_stalls].len = (uint32_t)parse_ul("--stall LEN", colon + 1, 0xFFFFFFFFul);
            ++n_stalls;
        } else if (!strcmp(a, "--log")) {
            log_file = fopen(argv[++i], "a");
            if (!log_file) {
                fprintf(stderr, "labrig-fw-host: cannot open log %s: %s\n", argv[i], strerror(errno));
                return 1;
            }
        } else if (!strcmp(a, "--serial")) {
            serial = argv[++i];
        } else {
            usage();
        }
    }
    phase_inc = (uint32_t)(((uint64_t)speed_rpm * 244u << 32) / 60000000u);

    master_fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (master_fd < 0 || grantpt(master_fd) || unlockpt(master_fd) || !(path = ptsname(master_fd))) {
        fprintf(stderr, "labrig-fw-host: cannot open a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    /* hold the slave open (raw, no echo) so the master never sees a hang-up between clients */
    slave_fd = open(path, O_RDWR | O_NOCTTY);
    if (slave_fd < 0 || tcgetattr(slave_fd, &t)) {
        fprintf(stderr, "labrig-fw-host: cannot open %s: %s\n", path, strerror(errno));
        return 1;
    }
    cfmakeraw(&t);
    tcsetattr(slave_fd, TCSANOW, &t);
    fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, 0);
    sigaction(SIGINT, &sa, 0);
    signal(SIGPIPE, SIG_IGN);

    lr_daq_init(&daq, 0, counter_start);
    printf("%s\n", path);
    fflush(stdout);

    while (!quit) {
        struct timespec wait;
        struct pollfd p = {master_fd, POLLIN, 0};
        uint64_t now = now_ns(), deadline;
        while (timer_on && next_tick_ns <= now && !quit) {
            cur_tick = tick++;
            lr_daq_sample_isr(&daq);
            poll_main();
            next_tick_ns += timer_period_ns;
        }
        poll_main();
        /* sleep until a few ticks are due (or a command comes): ~500 wake-ups a second */
        deadline = timer_on ? next_tick_ns + 2000000u : now + 50000000u;
        now = now_ns();
        if (deadline > now) {
            wait.tv_sec = (time_t)((deadline - now) / 1000000000u);
            wait.tv_nsec = (long)((deadline - now) % 1000000000u);
            ppoll(&p, 1, &wait, 0);
        }
    }
    close(slave_fd);
    close(master_fd);
    return 0;
}
