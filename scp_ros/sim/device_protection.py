"""
The device's own protections, as the firmware implements them.

The firmware's code is firmware/scp_device/scp_protection.c, tested against this module step for
step in test/test_firmware.py.

Independent of the host's safety layer, on the device's own readings, in wire units (duty
0..10000, temperatures in centi-degC):

- thermometer reads: an MLX90614 read is valid only with the right SMBus PEC (CRC-8, poly 0x07,
  over ``address<<1, command, address<<1|1, LSB, MSB``), no error flag and a temperature inside
  the sensor's range; anything else (or no answer) is a sensor fault and that bundle's output is
  0 while it lasts. A sensor counts as faulted until its first valid read;
- over-temperature trip: a valid reading at or above the trip limit latches that bundle's trip;
  while any trip is latched both outputs are 0. :meth:`reset` clears a trip only if its bundle
  reads valid and below ``trip - hysteresis``;
- duty ceiling: duties above the ceiling in force are clamped (``FLAG_CLAMPED`` in the next
  sample); each connection starts at the default and may set it once, never above the maximum.
"""
from __future__ import annotations

from ..hardware import protocol

IR_MIN_CENTI_C = -7000  # MLX90614 object range -70.00 .. 380.00 degC, exclusive
IR_MAX_CENTI_C = 38000
MLX90614_TOBJ1 = 0x07  # RAM address of the object temperature

TRIP_CENTI_C = 8200  # the sketch's defaults: model.T_max 80 + 2 degC
HYSTERESIS_CENTI_C = 1000
CEILING_MAX = 2833  # 75 W at 30 V on 3.4 ohm: 75 * 3.4 / 900


def smbus_pec(data: bytes) -> int:
    """CRC-8 (poly 0x07, init 0, no reflection) as the SMBus packet error code."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def mlx90614_pec(address: int, command: int, lsb: int, msb: int) -> int:
    """
    Return the SMBus PEC an MLX90614 sends after answering ``command`` with LSB, MSB.

    ``address`` is the sensor's 7-bit address.
    """
    return smbus_pec(bytes([address << 1, command, (address << 1) | 1, lsb, msb]))


def mlx90614_decode(address: int, command: int, lsb: int, msb: int, pec: int) -> int | None:
    """
    Decode a read into centi-degC (0.02 K per LSB).

    Return None for a bad PEC, the error flag or a value out of range.
    """
    if mlx90614_pec(address, command, lsb, msb) != pec or msb & 0x80:
        return None
    centi_c = (lsb | msb << 8) * 2 - 27315
    return centi_c if IR_MIN_CENTI_C < centi_c < IR_MAX_CENTI_C else None


class DeviceProtection:
    """State of the device's protections; the methods are the firmware's, one for one."""

    def __init__(
        self,
        trip_centi_c: int = TRIP_CENTI_C,
        hysteresis_centi_c: int = HYSTERESIS_CENTI_C,
        ceiling_default: int = CEILING_MAX,
        ceiling_max: int = CEILING_MAX,
    ):
        self.trip_centi_c = trip_centi_c
        self.hysteresis_centi_c = hysteresis_centi_c
        self.ceiling_max = min(ceiling_max, protocol.DUTY_SCALE)
        self.ceiling_default = min(ceiling_default, self.ceiling_max)
        self.ceiling = self.ceiling_default
        self.reading = [0, 0]
        self.fault = 3  # bit i: sensor of bundle i+1 faulted on its newest read (none read yet)
        self.tripped = 0  # bit i: latched trip of bundle i+1
        self.clamped = False
        self.ceiling_set = False
        self.ceilings_ignored = 0
        self.resets_refused = 0

    def observe(self, bundle: int, centi_c: int | None) -> None:
        """One read of bundle 0 or 1: centi-degC, or None for a sensor fault."""
        bit = 1 << bundle
        if centi_c is None:
            self.fault |= bit
            return
        self.fault &= ~bit
        self.reading[bundle] = centi_c
        if centi_c >= self.trip_centi_c:
            self.tripped |= bit

    def connect(self) -> None:
        """Handle a hello of this version: a new connection, the ceiling back to its default."""
        self.ceiling = self.ceiling_default
        self.ceiling_set = False

    def set_ceiling(self, value: int) -> bool:
        """Handle a C frame: True if accepted (answer with a version frame), False if ignored."""
        if self.ceiling_set:
            self.ceilings_ignored += 1
            return False
        self.ceiling = min(value, self.ceiling_max)
        self.ceiling_set = True
        return True

    def reset(self, mask: int) -> int:
        """
        Handle an R frame: clear the trips in ``mask`` whose cause is gone.

        Return the trips still latched.
        """
        for i in range(2):
            bit = 1 << i
            if not mask & bit or not self.tripped & bit:
                continue
            if self.fault & bit or self.reading[i] >= self.trip_centi_c - self.hysteresis_centi_c:
                self.resets_refused += 1
            else:
                self.tripped &= ~bit
        return self.tripped

    def clamp(self, duty: int) -> int:
        """Clamp a received duty to the ceiling in force."""
        if duty <= self.ceiling:
            return duty
        self.clamped = True
        return self.ceiling

    def outputs(self, d1: int, d2: int) -> tuple[int, int]:
        """Return the duties to drive from the host's (clamped, watchdog-checked) ones."""
        off = 3 if self.tripped else self.fault
        return (0 if off & 1 else min(d1, self.ceiling), 0 if off & 2 else min(d2, self.ceiling))

    def take_flags(self) -> int:
        """Sample flags of the protections; clears the clamp note."""
        flags = ((protocol.FLAG_SENSOR_1_FAULT if self.fault & 1 else 0)
                 | (protocol.FLAG_SENSOR_2_FAULT if self.fault & 2 else 0)
                 | (protocol.FLAG_TRIP_1 if self.tripped & 1 else 0)
                 | (protocol.FLAG_TRIP_2 if self.tripped & 2 else 0)
                 | (protocol.FLAG_CLAMPED if self.clamped else 0))
        self.clamped = False
        return flags
