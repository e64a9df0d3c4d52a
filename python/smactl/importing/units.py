"""The units a mapping may name, per channel and quantity, as factors to SI (seconds, amperes,
volts, watts, metres, a strain or a duty as a fraction) and the names of the input kinds.

Temperatures are the one offset unit: Celsius is smactl's, kelvin is converted by subtracting
273.15.
"""

from __future__ import annotations

#: Time columns.
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

#: The driver's command, per input kind: its units and the SI unit stored in the log.
INPUT_UNITS: dict[str, dict[str, float]] = {
    "current": {"A": 1.0, "mA": 1e-3},
    "voltage": {"V": 1.0, "mV": 1e-3},
    "pwm": {"fraction": 1.0, "%": 1e-2},
    "power": {"W": 1.0, "mW": 1e-3},
}
#: The unit of each input kind as the log records it (the core's names: a duty is a fraction).
INPUT_SI_UNIT: dict[str, str] = {"current": "A", "voltage": "V", "pwm": "duty", "power": "W"}
INPUT_KINDS: tuple[str, ...] = tuple(INPUT_UNITS)

#: The output, per quantity: a strain as logged, a position, or a position sensor's voltage.
OUTPUT_UNITS: dict[str, dict[str, float]] = {
    "strain": {"fraction": 1.0, "%": 1e-2},
    "position": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "voltage": {"V": 1.0, "mV": 1e-3},
}
OUTPUT_QUANTITIES: tuple[str, ...] = tuple(OUTPUT_UNITS)

#: The optional measured channels.
CURRENT_UNITS: dict[str, float] = {"A": 1.0, "mA": 1e-3}
VOLTAGE_UNITS: dict[str, float] = {"V": 1.0, "mV": 1e-3}
#: Temperature units: value in Celsius = value + offset.
TEMPERATURE_OFFSETS: dict[str, float] = {"C": 0.0, "K": -273.15}


def choices(units: dict[str, float]) -> str:
    """The unit names of a table as `"a", "b" or "c"` for an error message."""
    names = [repr(u) for u in units]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
