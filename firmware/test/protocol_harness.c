/* Host-side harness for scp_protocol.c and scp_protection.c, driven by test/test_firmware.py.
 *   parse     stdin: raw bytes -> one line per valid frame ("D seq d1 d2" / "H version" /
 *             "C ceiling" / "R mask"), then
 *             "N frames bad_checksum malformed truncated duplicate out_of_order lost resyncs noise"
 *   encode    stdin lines "S seq t_ms counts ir1 ir2 flags" /
 *             "V name period_us timeout_ms pwm_bits trip ceiling ceiling_max" -> the encoded frames
 *   watchdog  stdin lines "F now d1 d2" (valid duty frame) / "O now" -> "d1 d2 expired"
 *   mlx       stdin lines "address command lsb msb pec" -> "1 centi_c" (valid) or "0"; "P bytes..."
 *             -> "pec" of the bytes
 *   protect TRIP HYST DEFAULT MAX   stdin lines, one step each:
 *             "O bundle valid centi_c" (a read, no output), "H" (connect, no output),
 *             "C value" -> "c accepted ceiling", "R mask" -> "r tripped refused",
 *             "D d1 d2" -> "d clamped1 clamped2", "U d1 d2" -> "u out1 out2", "F" -> "f flags"
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scp_protection.h"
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
        case SCP_CEILING:
            printf("C %u\n", cmd.ceiling);
            break;
        case SCP_RESET:
            printf("R %u\n", cmd.mask);
            break;
        default:
            break;
        }
    }
    const scp_counters_t *k = &p.counters;
    printf("N %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32 " %" PRIu32
           " %" PRIu32 " %" PRIu32 "\n", k->frames, k->bad_checksum, k->malformed, k->truncated,
           k->duplicate, k->out_of_order, k->lost, k->resyncs, k->noise_bytes);
    return 0;
}

static int run_encode(void)
{
    char line[256], out[SCP_MAX_FRAME + 8], name[64];
    while (fgets(line, sizeof line, stdin)) {
        unsigned seq, flags, timeout, bits, ceiling, ceiling_max;
        uint32_t t, period;
        int32_t counts, ir1, ir2, trip;
        size_t n = 0;
        if (sscanf(line, "S %u %" SCNu32 " %" SCNd32 " %" SCNd32 " %" SCNd32 " %u", &seq, &t, &counts,
                   &ir1, &ir2, &flags) == 6)
            n = scp_encode_sample(out, sizeof out, (uint16_t)seq, t, counts, ir1, ir2, (uint8_t)flags);
        else if (sscanf(line, "V %63s %" SCNu32 " %u %u %" SCNd32 " %u %u", name, &period, &timeout, &bits,
                        &trip, &ceiling, &ceiling_max) == 7)
            n = scp_encode_version(out, sizeof out, name, period, (uint16_t)timeout, (uint8_t)bits, trip,
                                   (uint16_t)ceiling, (uint16_t)ceiling_max);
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

static int run_mlx(void)
{
    char line[256];
    while (fgets(line, sizeof line, stdin)) {
        unsigned a, c, lsb, msb, pec;
        int32_t centi_c = 0;
        if (line[0] == 'P') {
            uint8_t bytes[32];
            uint8_t n = 0;
            int used = 0;
            const char *at = line + 1;
            unsigned b;
            while (n < sizeof bytes && sscanf(at, "%u%n", &b, &used) == 1) {
                bytes[n++] = (uint8_t)b;
                at += used;
            }
            printf("%u\n", scp_smbus_pec(bytes, n));
        } else if (sscanf(line, "%u %u %u %u %u", &a, &c, &lsb, &msb, &pec) == 5) {
            if (scp_mlx90614_decode((uint8_t)a, (uint8_t)c, (uint8_t)lsb, (uint8_t)msb, (uint8_t)pec, &centi_c))
                printf("1 %" PRId32 "\n", centi_c);
            else
                printf("0\n");
        }
    }
    return 0;
}

static int run_protect(char **argv)
{
    char line[128];
    scp_protection_t p;
    scp_protection_init(&p, (int32_t)atol(argv[0]), (int32_t)atol(argv[1]), (uint16_t)atoi(argv[2]),
                        (uint16_t)atoi(argv[3]));
    while (fgets(line, sizeof line, stdin)) {
        unsigned a, b, c;
        int32_t centi_c;
        uint16_t o1, o2;
        if (sscanf(line, "O %u %u %" SCNd32, &a, &b, &centi_c) == 3) {
            scp_protection_observe(&p, (uint8_t)a, (uint8_t)b, centi_c);
        } else if (line[0] == 'H') {
            scp_protection_connect(&p);
        } else if (sscanf(line, "C %u", &a) == 1) {
            c = scp_protection_set_ceiling(&p, (uint16_t)a);
            printf("c %u %u\n", c, p.ceiling);
        } else if (sscanf(line, "R %u", &a) == 1) {
            c = scp_protection_reset(&p, (uint8_t)a);
            printf("r %u %" PRIu32 "\n", c, p.resets_refused);
        } else if (sscanf(line, "D %u %u", &a, &b) == 2) {
            o1 = scp_protection_clamp(&p, (uint16_t)a);
            o2 = scp_protection_clamp(&p, (uint16_t)b);
            printf("d %u %u\n", o1, o2);
        } else if (sscanf(line, "U %u %u", &a, &b) == 2) {
            scp_protection_outputs(&p, (uint16_t)a, (uint16_t)b, &o1, &o2);
            printf("u %u %u\n", o1, o2);
        } else if (line[0] == 'F') {
            printf("f %u\n", scp_protection_take_flags(&p));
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
    if (argc >= 2 && strcmp(argv[1], "mlx") == 0)
        return run_mlx();
    if (argc >= 6 && strcmp(argv[1], "protect") == 0)
        return run_protect(argv + 2);
    fprintf(stderr, "usage: %s parse | encode | watchdog TIMEOUT_MS | mlx | protect TRIP HYST DEFAULT MAX\n",
            argv[0]);
    return 2;
}
