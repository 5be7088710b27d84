// scp_device: reference firmware for an SCP joint rig, Arduino Uno / Nano (ATmega328P, 16 MHz).
// Protocol v1 (docs/hardware.md); the protocol logic is scp_protocol.c, tested on the host.
//
// Wiring (see docs/hardware.md):
//   D9  (OC1A) -> gate driver / logic-level N-MOSFET of bundle 1 (10 k pull-down on the gate)
//   D10 (OC1B) -> gate driver / logic-level N-MOSFET of bundle 2 (10 k pull-down on the gate)
//   D2, D3 (INT0, INT1) <- quadrature encoder A, B (2048 counts/rev after x4 decoding)
//   A4/A5 (SDA/SCL) <-> two MLX90614 IR thermometers at I2C addresses 0x5A (bundle 1), 0x5B (bundle 2)
//
// Safety on the device: outputs are off from reset until the first valid duty frame, and go off
// again whenever no valid duty frame arrived within WATCHDOG_MS; the AVR hardware watchdog resets
// the board (gates pulled low) if the loop ever hangs.
#include <Wire.h>
#include <avr/wdt.h>

extern "C" {
#include "scp_protocol.h"
}

static const char DEVICE_NAME[] = "scp-uno-1";
static const uint32_t PERIOD_US = 40000UL;   // 25 Hz sample rate
static const uint16_t WATCHDOG_MS = 250;     // host silent this long -> outputs off
static const uint8_t PWM_BITS = 10;
static const uint16_t PWM_TOP = (1u << PWM_BITS) - 1u;
static const uint8_t IR_ADDRESS[2] = {0x5A, 0x5B};
static const uint8_t PIN_ENC_A = 2, PIN_ENC_B = 3, PIN_PWM_1 = 9, PIN_PWM_2 = 10;

static scp_parser_t parser;
static scp_watchdog_t watchdog;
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

static void set_outputs(uint16_t d1, uint16_t d2)  // duties 0..SCP_DUTY_SCALE
{
    OCR1A = (uint16_t)(((uint32_t)d1 * PWM_TOP + SCP_DUTY_SCALE / 2) / SCP_DUTY_SCALE);
    OCR1B = (uint16_t)(((uint32_t)d2 * PWM_TOP + SCP_DUTY_SCALE / 2) / SCP_DUTY_SCALE);
}

// MLX90614 object temperature (RAM 0x07, 0.02 K per LSB) in centi-degC; false on a fault.
static bool read_ir(uint8_t address, int32_t *centi_c)
{
    Wire.beginTransmission(address);
    Wire.write(0x07);
    if (Wire.endTransmission(false) != 0)
        return false;
    if (Wire.requestFrom(address, (uint8_t)3) != 3)
        return false;
    uint16_t raw = (uint16_t)Wire.read();
    raw |= (uint16_t)Wire.read() << 8;
    Wire.read();  // PEC, not checked: the value range check below catches most bus errors
    if (raw & 0x8000u)
        return false;  // the sensor's error flag
    *centi_c = (int32_t)raw * 2 - 27315;
    return *centi_c > -7000 && *centi_c < 38000;
}

static void send_version()
{
    char line[SCP_MAX_FRAME + 8];
    size_t n = scp_encode_version(line, sizeof line, DEVICE_NAME, PERIOD_US, WATCHDOG_MS, PWM_BITS);
    Serial.write((const uint8_t *)line, n);
}

static void send_sample(uint8_t flags)
{
    int32_t ir[2] = {0, 0};
    for (uint8_t i = 0; i < 2; ++i)
        if (!read_ir(IR_ADDRESS[i], &ir[i]))
            flags |= (uint8_t)(i == 0 ? SCP_FLAG_SENSOR_1_FAULT : SCP_FLAG_SENSOR_2_FAULT);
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
    // Timer1: fast PWM, TOP = ICR1 = 1023 (10 bit), no prescaler -> 15.6 kHz, outputs start at 0
    TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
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
    Serial.begin(115200);
    scp_parser_init(&parser);
    scp_watchdog_init(&watchdog, WATCHDOG_MS);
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
            scp_watchdog_feed(&watchdog, millis(), cmd.d1, cmd.d2);
            break;
        case SCP_HELLO:
            send_version();
            break;
        default:
            break;
        }
    }
    uint16_t d1, d2;
    uint8_t expired = scp_watchdog_outputs(&watchdog, millis(), &d1, &d2);
    set_outputs(d1, d2);
    if ((int32_t)(micros() - next_sample_us) >= 0) {
        next_sample_us += PERIOD_US;
        send_sample(expired ? SCP_FLAG_WATCHDOG : 0);
    }
}
