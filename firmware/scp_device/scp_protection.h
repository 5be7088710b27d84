/* The device's own protections, independent of the host: portable C99 (see docs/hardware.md).
 *
 * - Thermometer reads: an MLX90614 read is valid only with the right SMBus PEC, no error flag
 *   and an object temperature in range; anything else (or a NACK) is a sensor fault, and that
 *   bundle's output is 0 while it lasts. Until its first valid read a sensor counts as faulted.
 * - Over-temperature trip: a valid reading at or above the trip limit latches that bundle's
 *   trip, and while any trip is latched BOTH outputs are 0 (the host let a bundle pass its own,
 *   lower limits, so its other duty is not trusted either). A trip clears only on an R frame
 *   whose bundle reads valid and below trip - hysteresis, or on a power cycle.
 * - Duty ceiling: duties above the ceiling in force are clamped to it (SCP_FLAG_CLAMPED in the
 *   next sample). Each connection (a hello of this protocol version) starts at the compile-time
 *   default and may set it once with a C frame, never above the compile-time maximum.
 * Mirrored by scp_ros/device_protection.py and tested against it (test/test_firmware.py).
 */
#ifndef SCP_PROTECTION_H
#define SCP_PROTECTION_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SCP_IR_MIN_CENTI_C (-7000)  /* MLX90614 object range: -70.00 .. 380.00 degC (exclusive) */
#define SCP_IR_MAX_CENTI_C 38000

typedef struct {
    int32_t trip_centi_c, hysteresis_centi_c;
    uint16_t ceiling, ceiling_default, ceiling_max;  /* 0..SCP_DUTY_SCALE */
    int32_t reading[2];     /* newest valid reading per bundle, centi-degC */
    uint8_t fault;          /* bit i: sensor of bundle i+1 faulted on its newest read */
    uint8_t tripped;        /* bit i: latched over-temperature trip of bundle i+1 */
    uint8_t clamped;        /* a duty was clamped since the last sample's flags */
    uint8_t ceiling_set;    /* a C frame was accepted in this connection */
    uint32_t ceilings_ignored, resets_refused;
} scp_protection_t;

/* CRC-8 (poly 0x07, init 0) as the SMBus PEC. */
uint8_t scp_smbus_pec(const uint8_t *data, uint8_t len);

/* Decode an MLX90614 RAM read (address 7-bit, command, LSB, MSB, PEC as received) into
 * centi-degC (0.02 K per LSB); 1 if valid, 0 for a bad PEC, the error flag or out of range. */
uint8_t scp_mlx90614_decode(uint8_t address, uint8_t command, uint8_t lsb, uint8_t msb, uint8_t pec,
                            int32_t *centi_c);

/* ceiling_default is clamped to ceiling_max. */
void scp_protection_init(scp_protection_t *p, int32_t trip_centi_c, int32_t hysteresis_centi_c,
                         uint16_t ceiling_default, uint16_t ceiling_max);
/* One thermometer read of bundle (0 or 1): valid (reading in centi_c) or a fault. */
void scp_protection_observe(scp_protection_t *p, uint8_t bundle, uint8_t valid, int32_t centi_c);
/* A hello of this protocol version: a new connection, ceiling back to its default. */
void scp_protection_connect(scp_protection_t *p);
/* A C frame: 1 if accepted (ceiling now min(value, max): answer with a version frame), 0 if
 * ignored (one was already accepted in this connection; counted). */
uint8_t scp_protection_set_ceiling(scp_protection_t *p, uint16_t value);
/* An R frame: clear the trips in mask whose cause is gone; returns the trips still latched. */
uint8_t scp_protection_reset(scp_protection_t *p, uint8_t mask);
/* A duty received: clamped to the ceiling (noted for the flags). */
uint16_t scp_protection_clamp(scp_protection_t *p, uint16_t duty);
/* The duties to drive now from the host's (already clamped, watchdog-checked) duties. */
void scp_protection_outputs(const scp_protection_t *p, uint16_t d1, uint16_t d2, uint16_t *o1,
                            uint16_t *o2);
/* Sample flags of the protections (sensor faults, trips, clamp); clears the clamp note. */
uint8_t scp_protection_take_flags(scp_protection_t *p);

#ifdef __cplusplus
}
#endif
#endif
