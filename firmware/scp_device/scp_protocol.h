/* SCP serial protocol v2, device side: portable C99, no heap, no printf (see docs/hardware.md).
 *
 * Frames are ASCII lines "$<type>,<fields>*<CRC>\n", CRC-16/CCITT-FALSE (poly 0x1021, init
 * 0xFFFF) over the bytes between '$' and '*', four upper-case hex digits. The device sends
 * S (sample) and V (version) frames and receives D (duty), H (hello), C (duty ceiling) and
 * R (reset over-temperature trips) frames. The device's protections are scp_protection.h. The same
 * logic is implemented in scp_ros/protocol.py and tested against it (test/test_firmware.py).
 */
#ifndef SCP_PROTOCOL_H
#define SCP_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SCP_PROTOCOL_VERSION 2u
#define SCP_MAX_FRAME 96u        /* bytes between '$' and '\n' */
#define SCP_DUTY_SCALE 10000u    /* duty 1.0 on the wire */
#define SCP_FLAG_WATCHDOG 1u     /* outputs off: no valid duty frame within the timeout */
#define SCP_FLAG_SENSOR_1_FAULT 2u
#define SCP_FLAG_SENSOR_2_FAULT 4u
#define SCP_FLAG_TRIP_1 8u        /* latched over-temperature trip of bundle 1 */
#define SCP_FLAG_TRIP_2 16u       /* latched over-temperature trip of bundle 2 */
#define SCP_FLAG_CLAMPED 32u      /* a duty above the ceiling was clamped since the last sample */
#define SCP_RESYNC_AFTER 3u      /* out-of-order duty frames in a row accepted as a restart */

typedef enum { SCP_NONE = 0, SCP_DUTY, SCP_HELLO, SCP_CEILING, SCP_RESET } scp_kind_t;

typedef struct {
    scp_kind_t kind;
    uint16_t seq;      /* duty frames */
    uint16_t d1, d2;   /* duty frames, 0..SCP_DUTY_SCALE */
    uint16_t version;  /* hello frames */
    uint16_t ceiling;  /* ceiling frames, 0..SCP_DUTY_SCALE */
    uint8_t mask;      /* reset frames: bit 0 bundle 1, bit 1 bundle 2 (1..3) */
} scp_command_t;

typedef struct {
    uint32_t frames, bad_checksum, malformed, truncated, duplicate, out_of_order, lost, resyncs,
        noise_bytes;
} scp_counters_t;

typedef struct {
    char buf[SCP_MAX_FRAME + 1];
    uint8_t len;
    uint8_t in_frame;
    uint8_t have_seq;
    uint8_t behind;
    uint16_t last_seq;
    scp_counters_t counters;
} scp_parser_t;

/* Device watchdog: outputs off when no valid duty frame arrived within timeout_ms. */
typedef struct {
    uint32_t last_ms;
    uint16_t timeout_ms;
    uint16_t d1, d2;
    uint8_t have;
} scp_watchdog_t;

uint16_t scp_crc16(const uint8_t *data, size_t len);

void scp_parser_init(scp_parser_t *p);
/* Feed one received byte; returns SCP_DUTY, SCP_HELLO, SCP_CEILING or SCP_RESET (and fills
 * *out) when it completed a valid frame, else SCP_NONE. Never fails; bad frames are counted in p->counters. */
scp_kind_t scp_parser_feed(scp_parser_t *p, uint8_t byte, scp_command_t *out);

/* Encoders write a complete line (with '\n', NUL-terminated) into out[cap]; return its length
 * without the NUL, or 0 if cap is too small. */
size_t scp_encode_sample(char *out, size_t cap, uint16_t seq, uint32_t t_ms, int32_t counts,
                         int32_t ir1_centi_c, int32_t ir2_centi_c, uint8_t flags);
/* trip_centi_c: the device's over-temperature trip; ceiling / ceiling_max: the duty ceiling in
 * force and its compile-time maximum (0..SCP_DUTY_SCALE). */
size_t scp_encode_version(char *out, size_t cap, const char *name, uint32_t period_us,
                          uint16_t timeout_ms, uint8_t pwm_bits, int32_t trip_centi_c,
                          uint16_t ceiling, uint16_t ceiling_max);

void scp_watchdog_init(scp_watchdog_t *w, uint16_t timeout_ms);
void scp_watchdog_feed(scp_watchdog_t *w, uint32_t now_ms, uint16_t d1, uint16_t d2);
/* Duties to drive now (both 0 when expired); returns 1 if expired (SCP_FLAG_WATCHDOG). */
uint8_t scp_watchdog_outputs(const scp_watchdog_t *w, uint32_t now_ms, uint16_t *d1, uint16_t *d2);

#ifdef __cplusplus
}
#endif
#endif
