/* SCP serial protocol v2, device side (see scp_protocol.h). Mirrors scp_ros/protocol.py. */
#include "scp_protocol.h"

#define SEQ_MODULUS 65536L

uint16_t scp_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (uint8_t bit = 0; bit < 8; ++bit)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

void scp_parser_init(scp_parser_t *p)
{
    uint8_t *raw = (uint8_t *)p;
    for (size_t i = 0; i < sizeof *p; ++i)
        raw[i] = 0;
}

/* Decimal integer in text[0..len) within [lo, hi]: optional leading '-', 1..10 digits. */
static int parse_int(const char *text, size_t len, int64_t lo, int64_t hi, int64_t *value)
{
    size_t i = 0;
    int negative = 0;
    int64_t v = 0;
    if (len > 0 && text[0] == '-') {
        negative = 1;
        i = 1;
    }
    if (len - i < 1 || len - i > 10)
        return 0;
    for (; i < len; ++i) {
        if (text[i] < '0' || text[i] > '9')
            return 0;
        v = v * 10 + (text[i] - '0');
    }
    if (negative)
        v = -v;
    if (v < lo || v > hi)
        return 0;
    *value = v;
    return 1;
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    return -1;
}

/* Split body into at most max_fields comma-separated fields; returns the count (max+1 if more). */
static size_t split(const char *body, size_t len, size_t starts[], size_t lens[], size_t max_fields)
{
    size_t n = 0, start = 0;
    for (size_t i = 0; i <= len; ++i) {
        if (i == len || body[i] == ',') {
            if (n == max_fields)
                return max_fields + 1;
            starts[n] = start;
            lens[n] = i - start;
            ++n;
            start = i + 1;
        }
    }
    return n;
}

static scp_kind_t decode(scp_parser_t *p, const char *body, size_t len, scp_command_t *out)
{
    size_t starts[5], lens[5];
    size_t n = split(body, len, starts, lens, 4);
    int64_t v[3];
    if (n == 4 && lens[0] == 1 && body[0] == 'D') {
        if (!parse_int(body + starts[1], lens[1], 0, 65535, &v[0])
            || !parse_int(body + starts[2], lens[2], 0, SCP_DUTY_SCALE, &v[1])
            || !parse_int(body + starts[3], lens[3], 0, SCP_DUTY_SCALE, &v[2]))
            return SCP_NONE;
        out->kind = SCP_DUTY;
        out->seq = (uint16_t)v[0];
        out->d1 = (uint16_t)v[1];
        out->d2 = (uint16_t)v[2];
        return SCP_DUTY;
    }
    if (n == 2 && lens[0] == 1 && body[0] == 'H') {
        if (!parse_int(body + starts[1], lens[1], 0, 65535, &v[0]))
            return SCP_NONE;
        out->kind = SCP_HELLO;
        out->version = (uint16_t)v[0];
        return SCP_HELLO;
    }
    if (n == 2 && lens[0] == 1 && body[0] == 'C') {
        if (!parse_int(body + starts[1], lens[1], 0, SCP_DUTY_SCALE, &v[0]))
            return SCP_NONE;
        out->kind = SCP_CEILING;
        out->ceiling = (uint16_t)v[0];
        return SCP_CEILING;
    }
    if (n == 2 && lens[0] == 1 && body[0] == 'R') {
        if (!parse_int(body + starts[1], lens[1], 1, 3, &v[0]))
            return SCP_NONE;
        out->kind = SCP_RESET;
        out->mask = (uint8_t)v[0];
        return SCP_RESET;
    }
    (void)p;
    return SCP_NONE; /* S and V frames are the device's own output: never valid input */
}

static scp_kind_t finish(scp_parser_t *p, scp_command_t *out)
{
    const char *line = p->buf;
    size_t len = p->len;
    size_t star = len;
    for (size_t i = len; i > 0; --i) {
        if (line[i - 1] == '*') {
            star = i - 1;
            break;
        }
    }
    if (star == len || len - star - 1 < 4) {
        ++p->counters.truncated;
        return SCP_NONE;
    }
    if (len - star - 1 != 4) {
        ++p->counters.bad_checksum;
        return SCP_NONE;
    }
    uint16_t crc = 0;
    for (size_t i = star + 1; i < len; ++i) {
        int d = hex_digit(line[i]);
        if (d < 0) {
            ++p->counters.bad_checksum;
            return SCP_NONE;
        }
        crc = (uint16_t)((crc << 4) | (uint16_t)d);
    }
    if (crc != scp_crc16((const uint8_t *)line, star)) {
        ++p->counters.bad_checksum;
        return SCP_NONE;
    }
    scp_kind_t kind = decode(p, line, star, out);
    if (kind == SCP_NONE) {
        ++p->counters.malformed;
        return SCP_NONE;
    }
    if (kind == SCP_HELLO) {
        p->have_seq = 0; /* the host (re)connected: its duty sequence starts afresh */
        p->behind = 0;
    } else if (kind == SCP_DUTY) {
        if (p->have_seq) {
            long ahead = ((long)out->seq - (long)p->last_seq + SEQ_MODULUS) % SEQ_MODULUS;
            if (ahead == 0) {
                ++p->counters.duplicate;
                return SCP_NONE;
            }
            if (ahead > SEQ_MODULUS / 2) {
                if (++p->behind < SCP_RESYNC_AFTER) {
                    ++p->counters.out_of_order;
                    return SCP_NONE;
                }
                ++p->counters.resyncs;
            } else {
                p->counters.lost += (uint32_t)(ahead - 1);
            }
        }
        p->behind = 0;
        p->have_seq = 1;
        p->last_seq = out->seq;
    }
    ++p->counters.frames;
    return kind;
}

scp_kind_t scp_parser_feed(scp_parser_t *p, uint8_t byte, scp_command_t *out)
{
    if (byte == '$') {
        if (p->in_frame)
            ++p->counters.truncated;
        p->len = 0;
        p->in_frame = 1;
    } else if (!p->in_frame) {
        if (byte != '\n' && byte != '\r')
            ++p->counters.noise_bytes;
    } else if (byte == '\n') {
        p->in_frame = 0;
        scp_kind_t kind = finish(p, out);
        p->len = 0;
        return kind;
    } else if (byte != '\r') {
        p->buf[p->len++] = (char)byte;
        if (p->len > SCP_MAX_FRAME) {
            ++p->counters.malformed;
            p->len = 0;
            p->in_frame = 0;
        }
    }
    return SCP_NONE;
}

/* -- encoding -------------------------------------------------------------------------- */

typedef struct {
    char *out;
    size_t cap, len;
    int ok;
} writer_t;

static void put(writer_t *w, char c)
{
    if (w->len + 1 < w->cap)
        w->out[w->len++] = c;
    else
        w->ok = 0;
}

static void put_str(writer_t *w, const char *s)
{
    while (*s)
        put(w, *s++);
}

static void put_int(writer_t *w, int64_t v)
{
    char digits[21];
    size_t n = 0;
    uint64_t u = v < 0 ? (uint64_t)(-(v + 1)) + 1u : (uint64_t)v;
    if (v < 0)
        put(w, '-');
    do {
        digits[n++] = (char)('0' + (u % 10u));
        u /= 10u;
    } while (u);
    while (n)
        put(w, digits[--n]);
}

static size_t close_frame(writer_t *w)
{
    static const char hex[] = "0123456789ABCDEF";
    uint16_t crc = scp_crc16((const uint8_t *)w->out + 1, w->len - 1);
    put(w, '*');
    for (int shift = 12; shift >= 0; shift -= 4)
        put(w, hex[(crc >> shift) & 0xFu]);
    put(w, '\n');
    if (!w->ok || w->cap == 0)
        return 0;
    w->out[w->len] = '\0';
    return w->len;
}

size_t scp_encode_sample(char *out, size_t cap, uint16_t seq, uint32_t t_ms, int32_t counts,
                         int32_t ir1_centi_c, int32_t ir2_centi_c, uint8_t flags)
{
    writer_t w = {out, cap, 0, 1};
    put_str(&w, "$S,");
    put_int(&w, seq);
    put(&w, ',');
    put_int(&w, t_ms);
    put(&w, ',');
    put_int(&w, counts);
    put(&w, ',');
    put_int(&w, ir1_centi_c);
    put(&w, ',');
    put_int(&w, ir2_centi_c);
    put(&w, ',');
    put_int(&w, flags);
    return close_frame(&w);
}

size_t scp_encode_version(char *out, size_t cap, const char *name, uint32_t period_us,
                          uint16_t timeout_ms, uint8_t pwm_bits, int32_t trip_centi_c,
                          uint16_t ceiling, uint16_t ceiling_max)
{
    writer_t w = {out, cap, 0, 1};
    put_str(&w, "$V,");
    put_int(&w, SCP_PROTOCOL_VERSION);
    put(&w, ',');
    put_str(&w, name);
    put(&w, ',');
    put_int(&w, period_us);
    put(&w, ',');
    put_int(&w, timeout_ms);
    put(&w, ',');
    put_int(&w, pwm_bits);
    put(&w, ',');
    put_int(&w, trip_centi_c);
    put(&w, ',');
    put_int(&w, ceiling);
    put(&w, ',');
    put_int(&w, ceiling_max);
    return close_frame(&w);
}

/* -- watchdog -------------------------------------------------------------------------- */

void scp_watchdog_init(scp_watchdog_t *w, uint16_t timeout_ms)
{
    w->last_ms = 0;
    w->timeout_ms = timeout_ms;
    w->d1 = w->d2 = 0;
    w->have = 0;
}

void scp_watchdog_feed(scp_watchdog_t *w, uint32_t now_ms, uint16_t d1, uint16_t d2)
{
    w->last_ms = now_ms;
    w->d1 = d1;
    w->d2 = d2;
    w->have = 1;
}

uint8_t scp_watchdog_outputs(const scp_watchdog_t *w, uint32_t now_ms, uint16_t *d1, uint16_t *d2)
{
    /* unsigned difference: correct across the 49-day wrap of a millisecond counter */
    uint8_t expired = !w->have || (uint32_t)(now_ms - w->last_ms) > w->timeout_ms;
    *d1 = expired ? 0 : w->d1;
    *d2 = expired ? 0 : w->d2;
    return expired;
}
