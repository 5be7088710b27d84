/* scp_rig_emu: the rig's electrical side around the shipped firmware, on libsimavr.
 *
 * Loads the firmware ELF on an ATmega328P at 16 MHz and emulates what the board is wired to
 * (docs/hardware.md):
 *   - UART0 <-> a pseudo-terminal (raw), symlinked at --link: the host opens it as /dev/ttyACM0.
 *     Host bytes enter the UART at the line rate (115200 baud: one byte per 10 bit times).
 *   - Two MLX90614 on TWI at 0x5A / 0x5B answering read-word RAM 0x07 with the SMBus PEC.
 *   - The quadrature encoder on PD2 / PD3 (INT0 / INT1): edges towards the plant's count.
 *   - Timer1 OC1A (PB1, D9) / OC1B (PB2, D10): the gate signals, read as the fraction of the
 *     PWM period each gate is high (fast PWM, TOP = ICR1: (OCR1x + 1) / (TOP + 1), as the
 *     ATmega328P datasheet gives; a pin that is not an output is pulled low: 0).
 *
 * The physics is on the other end of --control-fd (a socket, scp_ros/firmware_rig.py): the AVR
 * runs in slices of --slice-us of emulated time; at each slice boundary the emulator writes
 *   "<cycle> <high1> <high2> <period> <resets> <host_bytes> <hold_timeouts>\n"
 * (gate k is high high_k/period of the time over the slice just ended; resets: AVR resets so
 * far; host_bytes: bytes received from the host so far; hold_timeouts: lockstep holds that
 * ended on --hold-ms rather than on the host's line, each a point where the run depended on
 * the host's speed) and reads the plant's answer for the
 * next slice:
 *   "<encoder counts> <fault1> <fault2> <hang>\n"
 * fault_k of thermometer k: 0 none, 1 NACK (no answer), 2 bad PEC, 3 hung bus (SCL held low:
 * the TWI never completes, until the next AVR reset); hang 1: the CPU stops executing (a hung
 * firmware) until the next AVR reset, while the peripherals (Timer1's PWM, the watchdog) run.
 * When the firmware addresses the first thermometer (a sample begins), the emulator asks
 *   "T <cycle>\n"
 * and the plant side answers both thermometers' RAM 0x07 words as read now: "<raw1> <raw2>\n".
 * Each complete line the device sends goes to the plant side first, as
 *   "L <cycle> <line without the newline>\n"
 * and reaches the pty once the plant side answered "A\n" (so it can publish /clock first).
 * "Q\n" instead of an answer ends the run: the emulator answers
 *   "Q <passes> <min> <median> <max>\n"
 * the firmware's loop time as cycles between consecutive WDR instructions (one per loop pass),
 * and exits when the control channel closes (the pty stays open until then).
 *
 * Time: --mode lockstep holds emulated time after each sample frame ("$S...\n") the device
 * sent until a duty or hello line from the host has arrived (or --hold-ms of wall clock), so
 * a run is repeatable; realtime paces emulated time to the wall clock; free runs as fast as it
 * can.
 * --boot-on-open holds the AVR in reset until a host has opened the port and sent something
 * (an Uno resets on DTR when its USB port is opened, and its bootloader swallows the first
 * bytes), so the host sees the boot's version frame as the answer to its first hello.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>
#include <avr_ioport.h>
#include <avr_twi.h>
#include <avr_uart.h>

#define F_CPU 16000000u
#define BAUD 115200u
#define BYTE_CYCLES ((F_CPU * 10u + BAUD / 2u) / BAUD)  /* one start, 8 data, one stop bit */
#define EDGE_CYCLES 400u          /* 25 us between encoder edges: 40000 counts/s at most */
#define TWI_VECTOR 24             /* TWI_vect on the ATmega328P */
#define WDR_OPCODE 0x95A8u
#define LOOP_HIST 262144u         /* loop times counted exactly up to this many cycles */
#define RX_CAP 65536u

enum { MODE_LOCKSTEP, MODE_REALTIME, MODE_FREE };
enum { FAULT_NONE, FAULT_NACK, FAULT_BAD_PEC, FAULT_HUNG };

static avr_t *avr;
static int mode = MODE_FREE;
static int pty_master = -1;
static int control = -1;
static const char *link_path;

/* host -> device bytes not yet in the UART */
static uint8_t rx_buf[RX_CAP];
static size_t rx_head, rx_len;
static int uart_xoff;
static int rx_timer_armed;
static unsigned long long host_bytes;
static avr_irq_t *uart_in;

/* device -> host: each complete line is shown to the plant side before the host gets it */
static int line_start = 1, line_kind, hold;
static unsigned long hold_timeouts;
static uint8_t tx_buf[4096];
static size_t tx_len;
static char dev_line[128];
static size_t dev_line_len;
/* host -> device line kinds, for the lockstep hold */
static int host_in_line, host_kind;
static void report_line(void);

/* thermometers */
typedef struct {
    uint8_t address;
    uint16_t raw;
    int fault;
    int selected, reading, index;
    uint8_t command, reply[3];
} mlx_t;
static mlx_t mlx[2] = {{.address = 0x5A}, {.address = 0x5B}};
static avr_irq_t *twi_in;
static avr_int_vector_t *twi_vector;

/* encoder */
static long long enc_pos, enc_target;
static int enc_timer_armed;
static avr_irq_t *enc_a, *enc_b;

/* resets and loop time */
static void (*mcu_reset)(avr_t *);
static unsigned long resets;
static uint32_t *loop_hist;
static unsigned long long loop_passes, loop_max, loop_min = ~0ull, last_wdr;
static int have_wdr;

/* an injected CPU hang: no instruction executes until the next reset */
static int cpu_hung;
static void (*core_run)(avr_t *);

/* gate duty integrated over a slice */
static unsigned long long high_acc[2], period_acc;

static void die(const char *what)
{
    fprintf(stderr, "scp_rig_emu: %s: %s\n", what, strerror(errno));
    exit(1);
}

/* ---- UART ------------------------------------------------------------------------------- */
static void flush_tx(void)
{
    size_t off = 0;
    while (off < tx_len) {
        ssize_t n = write(pty_master, tx_buf + off, tx_len - off);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            break;  /* nobody reading and the pty full (EAGAIN), or it closed (EIO): bytes lost */
        }
        off += (size_t)n;
    }
    tx_len = 0;
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint8_t c = (uint8_t)value;
    if (tx_len == sizeof tx_buf)
        flush_tx();
    tx_buf[tx_len++] = c;
    if (line_start && c != '$')
        return;
    if (c == '$') {
        line_start = 0;
        line_kind = 0;
        dev_line_len = 0;
    } else if (!line_kind) {
        line_kind = c;
    }
    if (dev_line_len < sizeof dev_line)
        dev_line[dev_line_len++] = (char)c;
    if (c == '\n') {
        line_start = 1;
        if (dev_line_len < sizeof dev_line)
            report_line();
        flush_tx();
        if (line_kind == 'S' && mode == MODE_LOCKSTEP)
            hold = 1;
    }
}

static void xon_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xoff = 0;
}

static void xoff_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xoff = 1;
}

static avr_cycle_count_t rx_byte_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    if (rx_len == 0) {
        rx_timer_armed = 0;
        return 0;
    }
    if (!uart_xoff) {
        uint8_t c = rx_buf[rx_head];
        rx_head = (rx_head + 1) % RX_CAP;
        rx_len--;
        avr_raise_irq(uart_in, c);
    }
    return when + BYTE_CYCLES;
}

/* Read what the host wrote; returns the number of duty and hello lines among the new bytes. */
static int read_host(void)
{
    uint8_t chunk[1024];
    int lines = 0;
    for (;;) {
        ssize_t n = read(pty_master, chunk, sizeof chunk);
        if (n <= 0)
            break;  /* EAGAIN: nothing more; EIO: no host has the slave open */
        for (ssize_t i = 0; i < n; ++i) {
            if (rx_len == RX_CAP)
                break;  /* the host flooded 64 kB ahead of the line rate: like a USB buffer, drop */
            rx_buf[(rx_head + rx_len) % RX_CAP] = chunk[i];
            rx_len++;
            uint8_t c = chunk[i];
            if (c == '$') {
                host_in_line = 1;
                host_kind = 0;
            } else if (host_in_line && !host_kind) {
                host_kind = c;
            } else if (host_in_line && c == '\n') {
                host_in_line = 0;
                lines += host_kind == 'D' || host_kind == 'H';
            }
        }
        host_bytes += (unsigned long long)n;
    }
    if (rx_len && !rx_timer_armed) {
        rx_timer_armed = 1;
        avr_cycle_timer_register(avr, BYTE_CYCLES, rx_byte_timer, NULL);
    }
    return lines;
}

static void open_pty(void)
{
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master))
        die("posix_openpt");
    const char *slave = ptsname(pty_master);
    int fd = open(slave, O_RDWR | O_NOCTTY);
    if (fd < 0)
        die("open pty slave");
    struct termios t;
    tcgetattr(fd, &t);
    cfmakeraw(&t);  /* a plain byte pipe, as USB CDC: no echo, no newline translation */
    tcsetattr(fd, TCSANOW, &t);
    close(fd);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    if (link_path) {
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s.tmp%d", link_path, (int)getpid());
        unlink(tmp);
        if (symlink(slave, tmp) || rename(tmp, link_path))
            die("symlink --link");
    }
    fprintf(stderr, "scp_rig_emu: UART0 on %s%s%s\n", slave, link_path ? " <- " : "",
            link_path ? link_path : "");
}

/* ---- MLX90614 ----------------------------------------------------------------------------- */
static uint8_t crc8(const uint8_t *d, size_t n)  /* SMBus PEC: CRC-8, poly 0x07, init 0 */
{
    uint8_t c = 0;
    for (size_t i = 0; i < n; ++i) {
        c ^= d[i];
        for (int b = 0; b < 8; ++b)
            c = (uint8_t)((c & 0x80) ? (c << 1) ^ 0x07 : c << 1);
    }
    return c;
}

static int read_control_line(char *line, size_t cap);
static void write_control(const char *s);

/* Both thermometers' readings at this instant, from the plant side. */
static void sample_thermometers(void)
{
    char line[64];
    snprintf(line, sizeof line, "T %llu\n", (unsigned long long)avr->cycle);
    write_control(line);
    unsigned int raw[2];
    if (!read_control_line(line, sizeof line))
        exit(0);
    if (sscanf(line, "%u %u", &raw[0], &raw[1]) != 2) {
        fprintf(stderr, "scp_rig_emu: bad thermometer line '%s'\n", line);
        exit(2);
    }
    mlx[0].raw = (uint16_t)raw[0];
    mlx[1].raw = (uint16_t)raw[1];
}

static void twi_reply(uint8_t msg, uint8_t addr, uint8_t data)
{
    avr_raise_irq(twi_in, avr_twi_irq_msg(msg, addr, data));
}

static void twi_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP)
        for (int i = 0; i < 2; ++i)
            mlx[i].selected = 0;
    if (v.u.twi.msg & TWI_COND_START) {
        if ((v.u.twi.addr >> 1) == mlx[0].address && !(v.u.twi.addr & 1))
            sample_thermometers();
        for (int i = 0; i < 2; ++i) {
            mlx_t *m = &mlx[i];
            m->selected = 0;
            if ((v.u.twi.addr >> 1) != m->address)
                continue;
            if (m->fault == FAULT_HUNG) {  /* SCL held low: the TWI never signals again */
                twi_vector->vector = 0;
                return;
            }
            if (m->fault == FAULT_NACK)
                continue;
            m->selected = 1;
            m->reading = v.u.twi.addr & 1;
            if (m->reading) {
                uint8_t pec_data[5] = {(uint8_t)(m->address << 1), m->command,
                                       (uint8_t)(m->address << 1 | 1), (uint8_t)(m->raw & 0xFF),
                                       (uint8_t)(m->raw >> 8)};
                m->reply[0] = pec_data[3];
                m->reply[1] = pec_data[4];
                m->reply[2] = crc8(pec_data, 5);
                if (m->fault == FAULT_BAD_PEC)
                    m->reply[2] ^= 0x5A;
                m->index = 0;
            }
            twi_reply(TWI_COND_ACK, v.u.twi.addr, 1);
        }
        return;
    }
    for (int i = 0; i < 2; ++i) {
        mlx_t *m = &mlx[i];
        if (!m->selected)
            continue;
        if ((v.u.twi.msg & TWI_COND_WRITE) && !m->reading) {
            m->command = v.u.twi.data;
            twi_reply(TWI_COND_ACK, v.u.twi.addr, 1);
        }
        if ((v.u.twi.msg & TWI_COND_READ) && m->reading) {
            /* RAM 0x07 (object temperature 1) is what the rig reads; other words read as 0 */
            uint8_t b = m->command == 0x07 && m->index < 3 ? m->reply[m->index] : 0;
            if (m->command != 0x07 && m->index == 2) {
                uint8_t d[5] = {(uint8_t)(m->address << 1), m->command, (uint8_t)(m->address << 1 | 1), 0, 0};
                b = crc8(d, 5);
            }
            m->index++;
            twi_reply(TWI_COND_READ, v.u.twi.addr, b);
        }
    }
}

/* ---- encoder ------------------------------------------------------------------------------ */
static void set_encoder_pins(long long pos)
{
    /* x4 quadrature, (A, B) = (PD2, PD3): 00 -> 10 -> 11 -> 01 -> 00 counts up */
    static const uint8_t A[4] = {0, 1, 1, 0}, B[4] = {0, 0, 1, 1};
    int phase = (int)(((pos % 4) + 4) % 4);
    /* the encoder drives PD2/PD3 push-pull: the pull-ups the firmware enables must not win */
    avr_ioport_external_t ext = {.name = 'D', .mask = 0x0C, .value = (uint8_t)(A[phase] << 2 | B[phase] << 3)};
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    avr_raise_irq(enc_a, A[phase]);
    avr_raise_irq(enc_b, B[phase]);
}

static avr_cycle_count_t encoder_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    if (enc_pos == enc_target) {
        enc_timer_armed = 0;
        return 0;
    }
    enc_pos += enc_target > enc_pos ? 1 : -1;
    set_encoder_pins(enc_pos);
    return when + EDGE_CYCLES;
}

/* ---- Timer1 gates ------------------------------------------------------------------------- */
static void gate_fraction(unsigned int out, unsigned long long *high, unsigned long long *period)
{
    const uint8_t *d = avr->data;
    uint8_t pin = out == 0 ? 1 : 2;  /* PB1 = OC1A, PB2 = OC1B */
    uint8_t ddrb = d[0x24], portb = d[0x25], tccr1a = d[0x80], tccr1b = d[0x81];
    unsigned int com = (tccr1a >> (out == 0 ? 6 : 4)) & 3u;
    unsigned int wgm = (tccr1a & 3u) | ((tccr1b >> 1) & 0xCu);
    unsigned int top = d[0x86] | (unsigned int)d[0x87] << 8;
    unsigned int ocr = out == 0 ? d[0x88] | (unsigned int)d[0x89] << 8 : d[0x8A] | (unsigned int)d[0x8B] << 8;
    *period = top + 1ull;
    if (!(ddrb & (1u << pin))) {
        *high = 0;  /* not an output: the gate's pull-down holds it low */
    } else if (com == 0 || (tccr1b & 7u) == 0) {
        *high = (portb & (1u << pin)) ? *period : 0;  /* plain port pin (timer off: held level) */
    } else if (wgm == 14 && (com == 2 || com == 3)) {
        unsigned long long h = ocr >= top ? top + 1ull : ocr + 1ull;
        *high = com == 2 ? h : top + 1ull - h;
    } else {
        static int warned;
        if (!warned++)
            fprintf(stderr, "scp_rig_emu: Timer1 WGM %u COM %u not emulated: gate read as 0\n", wgm, com);
        *high = 0;
    }
}

/* ---- resets ------------------------------------------------------------------------------- */
static void on_reset(avr_t *a)
{
    resets++;
    cpu_hung = 0;
    twi_vector->vector = TWI_VECTOR;  /* the bus hang ends with the board's reset */
    for (int i = 0; i < 2; ++i)
        if (mlx[i].fault == FAULT_HUNG)
            mlx[i].fault = FAULT_NONE;
    have_wdr = 0;
    enc_timer_armed = rx_timer_armed = 0;  /* avr_reset dropped every cycle timer */
    if (mcu_reset)
        mcu_reset(a);
}

static void no_sleep(avr_t *a, avr_cycle_count_t howlong)
{
    (void)a;
    (void)howlong;  /* time is paced here, never by simavr's usleep */
}

/* ---- control channel ---------------------------------------------------------------------- */
static char ctl_buf[512];
static size_t ctl_len;

static int read_control_line(char *line, size_t cap)
{
    for (;;) {
        char *nl = memchr(ctl_buf, '\n', ctl_len);
        if (nl) {
            size_t n = (size_t)(nl - ctl_buf);
            if (n >= cap)
                n = cap - 1;
            memcpy(line, ctl_buf, n);
            line[n] = 0;
            ctl_len -= (size_t)(nl - ctl_buf) + 1;
            memmove(ctl_buf, nl + 1, ctl_len);
            return 1;
        }
        if (ctl_len == sizeof ctl_buf)
            return 0;
        ssize_t r = read(control, ctl_buf + ctl_len, sizeof ctl_buf - ctl_len);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0)
            return 0;
        ctl_len += (size_t)r;
    }
}

static void write_control(const char *s)
{
    size_t n = strlen(s), off = 0;
    while (off < n) {
        ssize_t w = write(control, s + off, n - off);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0)
            exit(0);  /* the plant side went away: end */
        off += (size_t)w;
    }
}

static unsigned long long loop_median(void);

/* "Q": the loop-time figures to the plant side; the pty stays open (no unplug) until the plant
 * side closes the control channel. */
static void quit_with_stats(void)
{
    char line[160];
    snprintf(line, sizeof line, "Q %llu %llu %llu %llu\n", loop_passes,
             loop_passes ? loop_min : 0, loop_passes ? loop_median() : 0, loop_max);
    write_control(line);
    char rest[64];
    while (read_control_line(rest, sizeof rest))
        ;
    exit(0);
}

/* A complete device line: "L <cycle> <line>" to the plant side, which answers "A" once it has
 * done what must precede the host's seeing it (e.g. publishing /clock). */
static void report_line(void)
{
    char msg[200];
    if (dev_line_len < 2)
        return;
    snprintf(msg, sizeof msg, "L %llu %.*s\n", (unsigned long long)avr->cycle, (int)(dev_line_len - 1), dev_line);
    write_control(msg);
    char ack[64];
    if (!read_control_line(ack, sizeof ack))
        exit(0);
    if (ack[0] == 'Q')
        quit_with_stats();
}

static unsigned long long loop_median(void)
{
    unsigned long long seen = 0, half = (loop_passes + 1) / 2;
    for (unsigned int i = 0; i < LOOP_HIST; ++i) {
        seen += loop_hist[i];
        if (seen >= half)
            return i;
    }
    return loop_max;
}

/* One exchange at a slice boundary; returns 0 when the plant side asked to quit. */
static int exchange(void)
{
    char line[256];
    unsigned long long p = period_acc ? period_acc : 1;
    snprintf(line, sizeof line, "%llu %llu %llu %llu %lu %llu %lu\n", (unsigned long long)avr->cycle,
             high_acc[0], high_acc[1], p, resets, host_bytes, hold_timeouts);
    high_acc[0] = high_acc[1] = period_acc = 0;
    write_control(line);
    if (!read_control_line(line, sizeof line))
        return 0;
    if (line[0] == 'Q')
        quit_with_stats();
    long long counts;
    int fault[2], hang;
    if (sscanf(line, "%lld %d %d %d", &counts, &fault[0], &fault[1], &hang) != 4) {
        fprintf(stderr, "scp_rig_emu: bad control line '%s'\n", line);
        exit(2);
    }
    for (int i = 0; i < 2; ++i) {
        if (mlx[i].fault != FAULT_HUNG || fault[i] != FAULT_NONE)  /* a hang lasts to the reset */
            mlx[i].fault = fault[i];
    }
    if (hang)
        cpu_hung = 1;
    enc_target = counts;
    if (enc_pos != enc_target && !enc_timer_armed) {
        enc_timer_armed = 1;
        avr_cycle_timer_register(avr, 1, encoder_timer, NULL);
    }
    return 1;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Like an Uno's auto-reset on DTR: the board boots when a host has opened the port and sent
 * its first bytes; those are lost (the Uno's bootloader swallows what arrives while it waits),
 * so the host takes the boot's version frame as the answer to its hello. */
static void wait_for_host(void)
{
    for (;;) {
        struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
        if (poll(&pfd, 1, 100) > 0 && (pfd.revents & POLLIN)) {
            uint8_t chunk[1024];
            while (read(pty_master, chunk, sizeof chunk) > 0)
                ;
            return;
        }
        if (pfd.revents & POLLHUP)
            usleep(2000);  /* no host has the port open yet */
    }
}

/* Lockstep: emulated time stands still until the host answered the sample frame. */
static void hold_for_host(double hold_s)
{
    double deadline = now_s() + hold_s;
    hold = 0;
    for (;;) {
        double left = deadline - now_s();
        if (left <= 0) {
            hold_timeouts++;
            return;
        }
        struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
        int r = poll(&pfd, 1, (int)(left * 1000.0) + 1);
        if (r > 0 && (pfd.revents & POLLIN)) {
            if (read_host() > 0)
                return;
        } else if (r > 0) {
            usleep(1000);  /* POLLHUP: no host has the port open yet */
        }
    }
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    unsigned long slice_us = 1000;
    double hold_ms = 2000.0;
    int boot_on_open = 0;
    static const struct option opts[] = {
        {"elf", required_argument, 0, 'e'}, {"link", required_argument, 0, 'l'},
        {"mode", required_argument, 0, 'm'}, {"slice-us", required_argument, 0, 's'},
        {"hold-ms", required_argument, 0, 'h'}, {"control-fd", required_argument, 0, 'c'},
        {"boot-on-open", no_argument, 0, 'b'},
        {0, 0, 0, 0}};
    int o;
    while ((o = getopt_long(argc, argv, "", opts, NULL)) != -1) {
        switch (o) {
        case 'e': elf = optarg; break;
        case 'l': link_path = optarg; break;
        case 'm':
            if (!strcmp(optarg, "lockstep")) mode = MODE_LOCKSTEP;
            else if (!strcmp(optarg, "realtime")) mode = MODE_REALTIME;
            else if (!strcmp(optarg, "free")) mode = MODE_FREE;
            else { fprintf(stderr, "scp_rig_emu: --mode must be lockstep, realtime or free\n"); return 2; }
            break;
        case 's': slice_us = strtoul(optarg, NULL, 10); break;
        case 'h': hold_ms = strtod(optarg, NULL); break;
        case 'c': control = atoi(optarg); break;
        case 'b': boot_on_open = 1; break;
        default: return 2;
        }
    }
    if (!elf || control < 0 || slice_us < 10 || slice_us > 1000000 || hold_ms <= 0) {
        fprintf(stderr, "usage: scp_rig_emu --elf FW.elf --control-fd N [--link PATH] "
                        "[--mode lockstep|realtime|free] [--slice-us 10..1000000] [--hold-ms MS] "
                        "[--boot-on-open]\n");
        return 2;
    }
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "scp_rig_emu: cannot read firmware %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr || avr_init(avr) != 0) {
        fprintf(stderr, "scp_rig_emu: simavr has no atmega328p\n");
        return 1;
    }
    fw.frequency = F_CPU;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->sleep = no_sleep;
    for (int i = 0; i < avr->interrupts.vector_count; ++i)
        if (avr->interrupts.vector[i]->vector == TWI_VECTOR)
            twi_vector = avr->interrupts.vector[i];
    if (!twi_vector) {
        fprintf(stderr, "scp_rig_emu: no TWI interrupt vector\n");
        return 1;
    }
    mcu_reset = avr->reset;
    avr->reset = on_reset;
    core_run = avr->run;
    loop_hist = calloc(LOOP_HIST, sizeof *loop_hist);
    if (!loop_hist)
        die("calloc");

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), xoff_hook, NULL);
    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_hook, NULL);
    enc_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
    enc_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3);
    open_pty();

    const avr_cycle_count_t slice = (avr_cycle_count_t)F_CPU / 1000000u * slice_us;
    if (!exchange())
        return 0;
    if (boot_on_open)
        wait_for_host();
    enc_pos = enc_target;  /* the encoder's phase at power-on follows the joint's angle */
    set_encoder_pins(enc_pos);
    const double wall0 = now_s();
    avr_cycle_count_t next = slice, last_gate = 0;
    unsigned long long gh[2] = {0, 0}, gp = 1;
    for (;;) {
        const uint8_t *f = avr->flash;
        if (!cpu_hung && (f[avr->pc] | (unsigned int)f[avr->pc + 1] << 8) == WDR_OPCODE) {
            if (have_wdr) {
                unsigned long long dt = avr->cycle - last_wdr;
                loop_hist[dt < LOOP_HIST ? dt : LOOP_HIST - 1]++;
                loop_passes++;
                if (dt > loop_max) loop_max = dt;
                if (dt < loop_min) loop_min = dt;
            }
            have_wdr = 1;
            last_wdr = avr->cycle;
        }
        avr_cycle_count_t before = avr->cycle;
        int state = cpu_Running;
        if (cpu_hung && avr->run == core_run) {
            avr->cycle += 16;  /* a microsecond without instructions; timers and the watchdog run */
            avr_cycle_timer_process(avr);
        } else {
            state = avr_run(avr);  /* an instruction, or the reset the watchdog scheduled */
        }
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "scp_rig_emu: the AVR %s at cycle %llu (pc 0x%x)\n",
                    state == cpu_Done ? "stopped" : "crashed", (unsigned long long)avr->cycle, avr->pc);
            return 1;
        }
        /* the gates' state over the cycles just run, sampled every 64 cycles (PWM fast) */
        if (avr->cycle - last_gate >= 64 || avr->cycle < before) {
            gate_fraction(0, &gh[0], &gp);
            gate_fraction(1, &gh[1], &gp);
            last_gate = avr->cycle;
        }
        unsigned long long dc = avr->cycle >= before ? avr->cycle - before : 0;
        high_acc[0] += dc * gh[0];
        high_acc[1] += dc * gh[1];
        period_acc += dc * gp;
        if (hold)
            hold_for_host(hold_ms / 1000.0);
        if (avr->cycle >= next) {
            read_host();
            if (mode == MODE_REALTIME) {
                double ahead = (double)avr->cycle / F_CPU - (now_s() - wall0);
                if (ahead > 0)
                    usleep((useconds_t)(ahead * 1e6));
            }
            if (!exchange())
                return 0;
            next += slice;
        }
    }
}
