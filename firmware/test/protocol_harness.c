/* Host-side harness for scp_protocol.c, driven by test/test_firmware.py.
 *   parse     stdin: raw bytes -> one line per valid frame ("D seq d1 d2" / "H version"),
 *             then "C frames bad_checksum malformed truncated duplicate out_of_order lost resyncs noise"
 *   encode    stdin lines "S seq t_ms counts ir1 ir2 flags" / "V name period_us timeout_ms pwm_bits"
 *             -> the encoded frames
 *   watchdog  stdin lines "F now d1 d2" (valid duty frame) / "O now" -> "d1 d2 expired"
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scp_protocol.h"

static int run_parse(void)
{
    scp_parser_t p;
    scp_command_t cmd;
    int c;
    scp_parser_init(&p);
    while ((c = getchar()) != EOF) {
        switch (scp_parser_feed(&p, (uint8_t)c, &cmd)) {
        case SCP_DUTY:
            printf("D %u %u %u\n", cmd.seq, cmd.d1, cmd.d2);
            break;
        case SCP_HELLO:
            printf("H %u\n", cmd.version);
            break;
        default:
            break;
        }
    }
    const scp_counters_t *k = &p.counters;
    printf("C %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32
           " %" PRIu32 " %" PRIu32 "\n", k->frames, k->bad_checksum, k->malformed, k->truncated,
           k->duplicate, k->out_of_order, k->lost, k->resyncs, k->noise_bytes);
    return 0;
}

static int run_encode(void)
{
    char line[256], out[SCP_MAX_FRAME + 8], name[64];
    while (fgets(line, sizeof line, stdin)) {
        unsigned seq, flags, timeout, bits;
        uint32_t t, period;
        int32_t counts, ir1, ir2;
        size_t n = 0;
        if (sscanf(line, "S %u %" SCNu32 " %" SCNd32 " %" SCNd32 " %" SCNd32 " %u", &seq, &t, &counts,
                   &ir1, &ir2, &flags) == 6)
            n = scp_encode_sample(out, sizeof out, (uint16_t)seq, t, counts, ir1, ir2, (uint8_t)flags);
        else if (sscanf(line, "V %63s %" SCNu32 " %u %u", name, &period, &timeout, &bits) == 4)
            n = scp_encode_version(out, sizeof out, name, period, (uint16_t)timeout, (uint8_t)bits);
        if (n == 0) {
            fprintf(stderr, "cannot encode: %s", line);
            return 1;
        }
        fputs(out, stdout);
    }
    return 0;
}

static int run_watchdog(uint16_t timeout_ms)
{
    char line[128];
    scp_watchdog_t w;
    scp_watchdog_init(&w, timeout_ms);
    while (fgets(line, sizeof line, stdin)) {
        uint32_t now;
        unsigned d1, d2;
        uint16_t o1, o2;
        if (sscanf(line, "F %" SCNu32 " %u %u", &now, &d1, &d2) == 3) {
            scp_watchdog_feed(&w, now, (uint16_t)d1, (uint16_t)d2);
        } else if (sscanf(line, "O %" SCNu32, &now) == 1) {
            uint8_t expired = scp_watchdog_outputs(&w, now, &o1, &o2);
            printf("%u %u %u\n", o1, o2, expired);
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "parse") == 0)
        return run_parse();
    if (argc >= 2 && strcmp(argv[1], "encode") == 0)
        return run_encode();
    if (argc >= 3 && strcmp(argv[1], "watchdog") == 0)
        return run_watchdog((uint16_t)atoi(argv[2]));
    fprintf(stderr, "usage: %s parse | encode | watchdog TIMEOUT_MS\n", argv[0]);
    return 2;
}
