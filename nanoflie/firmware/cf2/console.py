"""The boot text the current firmware prints on its console (CRTP port 0), abridged.

The real firmware prints a few dozen lines at boot, each as ``MODULE: text`` (``DEBUG_PRINT``
with the module's ``DEBUG_MODULE``). The simulator prints the lines a user looks for, with
the firmware's wording: the banner (device type, release, MCU id and flash size), the
configuration block, the estimator and controller in use, the decks found, the self test
and the stabilizer's wait for the sensor calibration. Hardware lines with no meaning in the
simulator (sensor chips, the radio's nRF51 version, heap sizes, deck drivers) are left out.
"""

from __future__ import annotations

RELEASE = "2026.08"  # the firmware tag this profile follows
MCU_ID = (0x4E414E4F, 0x464C4945, 0x53494D00)  # a fixed, recognisably simulated chip id
FLASH_KB = 1024


def banner(device: str) -> str:
    """``systemInit``'s banner, the configuration block and the deck scan."""
    a, b, c = MCU_ID
    return (
        "SYS: ----------------------------\n"
        f"SYS: {device} is up and running!\n"
        f"SYS: Production release {RELEASE}\n"
        f"SYS: I am 0x{a:08X}{b:08X}{c:08X} and I have {FLASH_KB}KB of flash!\n"
        "CFGBLK: v1, verification [OK]\n"
        "DECK_CORE: 0 deck(s) found\n"
    )


# After the estimator and controller announce themselves (stabilizerInit): the self test and
# the stabilizer task waiting for the IMU calibration.
AFTER_INIT = (
    "SYS: About to run tests in system.c.\n"
    "SYS: Self test passed!\n"
    "STAB: Wait for sensor calibration...\n"
)
