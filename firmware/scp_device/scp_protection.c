/* The device's own protections (see scp_protection.h). Mirrors scp_ros/device_protection.py. */
#include "scp_protection.h"

#include "scp_protocol.h"

uint8_t scp_smbus_pec(const uint8_t *data, uint8_t len)
{
    uint8_t crc = 0;
    for (uint8_t i = 0; i < len; ++i) {
        crc ^= data[i];
        for (uint8_t bit = 0; bit < 8; ++bit)
            crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x07u) : (uint8_t)(crc << 1);
    }
    return crc;
}

uint8_t scp_mlx90614_decode(uint8_t address, uint8_t command, uint8_t lsb, uint8_t msb, uint8_t pec,
                            int32_t *centi_c)
{
    const uint8_t bytes[5] = {(uint8_t)(address << 1), command, (uint8_t)((address << 1) | 1u), lsb, msb};
    if (scp_smbus_pec(bytes, 5) != pec)
        return 0;
    if (msb & 0x80u)
        return 0; /* the sensor's error flag */
    int32_t t = (int32_t)((uint16_t)lsb | (uint16_t)((uint16_t)msb << 8)) * 2 - 27315;
    if (t <= SCP_IR_MIN_CENTI_C || t >= SCP_IR_MAX_CENTI_C)
        return 0;
    *centi_c = t;
    return 1;
}

void scp_protection_init(scp_protection_t *p, int32_t trip_centi_c, int32_t hysteresis_centi_c,
                         uint16_t ceiling_default, uint16_t ceiling_max)
{
    p->trip_centi_c = trip_centi_c;
    p->hysteresis_centi_c = hysteresis_centi_c;
    p->ceiling_max = ceiling_max > SCP_DUTY_SCALE ? (uint16_t)SCP_DUTY_SCALE : ceiling_max;
    p->ceiling_default = ceiling_default > p->ceiling_max ? p->ceiling_max : ceiling_default;
    p->ceiling = p->ceiling_default;
    p->reading[0] = p->reading[1] = 0;
    p->fault = 3u; /* no valid read yet */
    p->tripped = 0;
    p->clamped = 0;
    p->ceiling_set = 0;
    p->ceilings_ignored = p->resets_refused = 0;
}

void scp_protection_observe(scp_protection_t *p, uint8_t bundle, uint8_t valid, int32_t centi_c)
{
    uint8_t bit = (uint8_t)(1u << (bundle & 1u));
    if (!valid) {
        p->fault |= bit;
        return;
    }
    p->fault &= (uint8_t)~bit;
    p->reading[bundle & 1u] = centi_c;
    if (centi_c >= p->trip_centi_c)
        p->tripped |= bit;
}

void scp_protection_connect(scp_protection_t *p)
{
    p->ceiling = p->ceiling_default;
    p->ceiling_set = 0;
}

uint8_t scp_protection_set_ceiling(scp_protection_t *p, uint16_t value)
{
    if (p->ceiling_set) {
        ++p->ceilings_ignored;
        return 0;
    }
    p->ceiling = value > p->ceiling_max ? p->ceiling_max : value;
    p->ceiling_set = 1;
    return 1;
}

uint8_t scp_protection_reset(scp_protection_t *p, uint8_t mask)
{
    for (uint8_t i = 0; i < 2; ++i) {
        uint8_t bit = (uint8_t)(1u << i);
        if (!(mask & bit) || !(p->tripped & bit))
            continue;
        if ((p->fault & bit) || p->reading[i] >= p->trip_centi_c - p->hysteresis_centi_c)
            ++p->resets_refused;
        else
            p->tripped &= (uint8_t)~bit;
    }
    return p->tripped;
}

uint16_t scp_protection_clamp(scp_protection_t *p, uint16_t duty)
{
    if (duty <= p->ceiling)
        return duty;
    p->clamped = 1;
    return p->ceiling;
}

void scp_protection_outputs(const scp_protection_t *p, uint16_t d1, uint16_t d2, uint16_t *o1,
                            uint16_t *o2)
{
    uint8_t off = p->tripped ? 3u : p->fault;
    *o1 = (off & 1u) ? 0 : (d1 > p->ceiling ? p->ceiling : d1);
    *o2 = (off & 2u) ? 0 : (d2 > p->ceiling ? p->ceiling : d2);
}

uint8_t scp_protection_take_flags(scp_protection_t *p)
{
    uint8_t flags = (uint8_t)((p->fault & 1u ? SCP_FLAG_SENSOR_1_FAULT : 0)
                              | (p->fault & 2u ? SCP_FLAG_SENSOR_2_FAULT : 0)
                              | (p->tripped & 1u ? SCP_FLAG_TRIP_1 : 0)
                              | (p->tripped & 2u ? SCP_FLAG_TRIP_2 : 0)
                              | (p->clamped ? SCP_FLAG_CLAMPED : 0));
    p->clamped = 0;
    return flags;
}
