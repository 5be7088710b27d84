// scp_device: reference firmware for an SCP joint rig, Arduino Uno / Nano (ATmega328P, 16 MHz).
// Protocol v2 (docs/hardware.md); the protocol logic is scp_protocol.c and the protections are
// scp_protection.c, both portable C tested on the host against the Python implementation.
//
// Wiring (see docs/hardware.md):
//   D9  (OC1A) -> gate driver / logic-level N-MOSFET of bundle 1 (10 k pull-down on the gate)
//   D10 (OC1B) -> gate driver / logic-level N-MOSFET of bundle 2 (10 k pull-down on the gate)
//   D2, D3 (INT0, INT1) <- quadrature encoder A, B (2048 counts/rev after x4 decoding)
//   A4/A5 (SDA/SCL) <-> two MLX90614 IR thermometers at I2C addresses 0x5A (bundle 1), 0x5B (bundle 2)
//
// Safety on the device, independent of the host:
// - outputs are off from reset until the first valid duty frame, and go off again whenever no
//   valid duty frame arrived within WATCHDOG_MS;
// - every MLX90614 read is checked (SMBus PEC, NACK, error flag, range): a faulted sensor turns
//   its bundle's output off while the fault lasts;
// - a reading at or above TRIP_CENTI_C latches an over-temperature trip: both outputs off until
//   an R frame finds the bundle below TRIP_CENTI_C - HYSTERESIS_CENTI_C, or a power cycle;
// - duties are clamped to a ceiling (default and maximum CEILING_MAX, settable lower once per
//   connection with a C frame);
// - the loop cannot hang silently: every Wire wait ends after WIRE_TIMEOUT_US (Wire's timeout in
//   core 1.8.x, which also resets the TWI hardware), and the AVR hardware watchdog (250 ms) resets
//   the board (gates pulled low) if anything else blocks.
#include <Wire.h>
#include <avr/wdt.h>

extern "C" {
#include "scp_protection.h"
#include "scp_protocol.h"
}

static const char DEVICE_NAME[] = "scp-uno-1";
static const uint32_t PERIOD_US = 40000UL;   // 25 Hz sample rate
static const uint16_t WATCHDOG_MS = 250;     // host silent this long -> outputs off
static const uint8_t PWM_BITS = 10;
static const uint16_t PWM_TOP = (1u << PWM_BITS) - 1u;
static const uint8_t IR_ADDRESS[2] = {0x5A, 0x5B};
static const uint8_t IR_RAM_TOBJ1 = 0x07;
static const uint32_t WIRE_TIMEOUT_US = 5000;  // one SMBus read takes about 0.6 ms at 100 kHz
static const int32_t TRIP_CENTI_C = 8200;        // model.T_max 80 + 2 degC: above every host limit
static const int32_t HYSTERESIS_CENTI_C = 1000;  // a reset needs the bundle below 72 degC
static const uint16_t CEILING_MAX = 2833;        // 75 W at 30 V on 3.4 ohm: 75 * 3.4 / 900
static const uint8_t PIN_ENC_A = 2, PIN_ENC_B = 3, PIN_PWM_1 = 9, PIN_PWM_2 = 10;

static scp_parser_t parser;
static scp_watchdog_t watchdog;
static scp_protection_t protection;
static volatile int32_t encoder_counts = 0;
static volatile uint8_t encoder_state = 0;
static uint16_t sample_seq = 0;
static uint32_t next_sample_us;

// x4 quadrature decoding: index = previous AB << 2 | current AB
static const int8_t QUADRATURE[16] = {0, -1, 1, 0, 1, 0, 0, -1, -1, 0, 0, 1, 0, 1, -1, 0};

static void on_encoder_edge()
{
    uint8_t ab = (uint8_t)((digitalRead(PIN_ENC_A) << 1) | digitalRead(PIN_ENC_B));
    encoder_counts += QUADRATURE[(encoder_state << 2) | ab];
    encoder_state = ab;
}

// Fast PWM holds a gate high for OCR1x + 1 of the TOP + 1 timer clocks of a period (at OCR1x = 0
// still a one-clock spike), so duty d is OCR1x = round(d (TOP + 1)) - 1, and a duty of no clock
// at all disconnects the compare output: the pin's PORT bit (LOW) holds the gate off.
static void set_gate(volatile uint16_t *ocr, uint8_t com_bit, uint16_t duty)  // 0..SCP_DUTY_SCALE
{
    uint16_t clocks = (uint16_t)(((uint32_t)duty * (PWM_TOP + 1u) + SCP_DUTY_SCALE / 2) / SCP_DUTY_SCALE);
    if (clocks == 0) {
        TCCR1A &= (uint8_t)~_BV(com_bit);
    } else {
        *ocr = clocks - 1u;
        TCCR1A |= _BV(com_bit);
    }
}

static void set_outputs(uint16_t d1, uint16_t d2)  // duties 0..SCP_DUTY_SCALE
{
    set_gate(&OCR1A, COM1A1, d1);
    set_gate(&OCR1B, COM1B1, d2);
}

// MLX90614 object temperature (RAM 0x07) in centi-degC; false on a fault (NACK, Wire timeout,
// short read, bad PEC, the sensor's error flag, out of range).
static bool read_ir(uint8_t address, int32_t *centi_c)
{
    Wire.beginTransmission(address);
    Wire.write(IR_RAM_TOBJ1);
    if (Wire.endTransmission(false) != 0)
        return false;
    if (Wire.requestFrom(address, (uint8_t)3) != 3)
        return false;
    uint8_t lsb = (uint8_t)Wire.read();
    uint8_t msb = (uint8_t)Wire.read();
    uint8_t pec = (uint8_t)Wire.read();
    return scp_mlx90614_decode(address, IR_RAM_TOBJ1, lsb, msb, pec, centi_c) != 0;
}

static void send_version()
{
    char line[SCP_MAX_FRAME + 8];
    size_t n = scp_encode_version(line, sizeof line, DEVICE_NAME, PERIOD_US, WATCHDOG_MS, PWM_BITS,
                                  TRIP_CENTI_C, protection.ceiling, protection.ceiling_max);
    Serial.write((const uint8_t *)line, n);
}

// Read both thermometers into the protections, then send the sample with their flags.
static void send_sample(uint8_t flags)
{
    int32_t ir[2] = {0, 0};
    for (uint8_t i = 0; i < 2; ++i) {
        bool valid = read_ir(IR_ADDRESS[i], &ir[i]);
        if (!valid)
            ir[i] = 0;
        scp_protection_observe(&protection, i, valid ? 1 : 0, ir[i]);
    }
    flags |= scp_protection_take_flags(&protection);
    noInterrupts();
    int32_t counts = encoder_counts;
    interrupts();
    char line[SCP_MAX_FRAME + 8];
    size_t n = scp_encode_sample(line, sizeof line, sample_seq++, millis(), counts, ir[0], ir[1], flags);
    Serial.write((const uint8_t *)line, n);
}

void setup()
{
    digitalWrite(PIN_PWM_1, LOW);
    digitalWrite(PIN_PWM_2, LOW);
    pinMode(PIN_PWM_1, OUTPUT);
    pinMode(PIN_PWM_2, OUTPUT);
    // Timer1: fast PWM, TOP = ICR1 = 1023 (10 bit), no prescaler -> 15.6 kHz; compare outputs
    // disconnected (gates low) until set_outputs gives a gate a duty
    TCCR1A = _BV(WGM11);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS10);
    ICR1 = PWM_TOP;
    set_outputs(0, 0);
    wdt_enable(WDTO_250MS);

    pinMode(PIN_ENC_A, INPUT_PULLUP);
    pinMode(PIN_ENC_B, INPUT_PULLUP);
    encoder_state = (uint8_t)((digitalRead(PIN_ENC_A) << 1) | digitalRead(PIN_ENC_B));
    attachInterrupt(digitalPinToInterrupt(PIN_ENC_A), on_encoder_edge, CHANGE);
    attachInterrupt(digitalPinToInterrupt(PIN_ENC_B), on_encoder_edge, CHANGE);

    Wire.begin();
    Wire.setClock(100000);  // MLX90614 SMBus: at most 100 kHz
    Wire.setWireTimeout(WIRE_TIMEOUT_US, true);  // a stuck bus ends the read (a fault), TWI reset
    Serial.begin(115200);
    scp_parser_init(&parser);
    scp_watchdog_init(&watchdog, WATCHDOG_MS);
    scp_protection_init(&protection, TRIP_CENTI_C, HYSTERESIS_CENTI_C, CEILING_MAX, CEILING_MAX);
    send_version();  // unasked, so a host sees a reboot (it resets its sequence check)
    next_sample_us = micros() + PERIOD_US;
}

void loop()
{
    wdt_reset();
    scp_command_t cmd;
    while (Serial.available() > 0) {
        switch (scp_parser_feed(&parser, (uint8_t)Serial.read(), &cmd)) {
        case SCP_DUTY:
            scp_watchdog_feed(&watchdog, millis(), scp_protection_clamp(&protection, cmd.d1),
                              scp_protection_clamp(&protection, cmd.d2));
            break;
        case SCP_HELLO:
            if (cmd.version == SCP_PROTOCOL_VERSION)
                scp_protection_connect(&protection);  // a new connection: default ceiling
            send_version();  // another version: the host sees ours and refuses us
            break;
        case SCP_CEILING:
            if (scp_protection_set_ceiling(&protection, cmd.ceiling))
                send_version();  // the host confirms the ceiling in force
            break;
        case SCP_RESET:
            scp_protection_reset(&protection, cmd.mask);  // the sample flags show the result
            break;
        default:
            break;
        }
    }
    uint16_t d1, d2;
    uint8_t expired = scp_watchdog_outputs(&watchdog, millis(), &d1, &d2);
    if ((int32_t)(micros() - next_sample_us) >= 0) {
        next_sample_us += PERIOD_US;
        send_sample(expired ? SCP_FLAG_WATCHDOG : 0);
    }
    scp_protection_outputs(&protection, d1, d2, &d1, &d2);
    set_outputs(d1, d2);
}
