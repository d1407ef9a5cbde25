"""The emulated Quanser Q8 as the HIL API shows it: the board's limits and the names of ``quanser.hardware``
that the DAQ uses (``HILError`` with the same error codes, ``Clock``, ``EncoderQuadratureMode``), plus the
buffer-overflow modes of the C API (``BufferOverflowMode``, which the Python layer defines but does not
export from ``quanser.hardware``). Shared by the rig physics (:mod:`walker_daq.rig.emulated_rig`, which raises HIL errors for an
unplugged board) and the HIL handle (:mod:`walker_daq.rig.emulated_hil`).

ASSUMED Q8 limits (not from the thesis): 8 analog inputs, 8 encoder inputs, 32 digital I/O, no "other"
input channels, input ranges +-10 V, +-5 V, 0..10 V, 0..5 V, hardware clocks 0 and 1 up to 100 kHz, one
reader task at a time (this emulation's simplification).
"""

from __future__ import annotations

from typing import NoReturn

from . import hil_api as q

BOARD_TYPES = ("q8", "q8_usb")
NUM_ANALOG_INPUTS = 8
NUM_ENCODER_INPUTS = 8
NUM_DIGITAL_CHANNELS = 32
MAX_CLOCK_FREQUENCY = 100_000.0  # Hz, ASSUMED
ANALOG_RANGES = ((-10.0, 10.0), (-5.0, 5.0), (0.0, 10.0), (0.0, 5.0))
DEFAULT_RANGE = (-10.0, 10.0)
UNCONNECTED_NOISE_V = 1e-3  # V rms on an analog input with nothing connected
GENERATE_CHUNK = 4096  # samples generated per step


# --- the HIL names -------------------------------------------------------------------------------
class HILError(Exception):
    """Same shape as quanser.hardware.HILError: ``error_code`` (negative QERR number), get_error_message()."""

    def __init__(self, error_code: int):
        self.error_code = int(error_code)
        super().__init__(self.get_error_message())

    def get_error_message(self) -> str:
        return q.ERROR_MESSAGES.get(abs(self.error_code), f"HIL error {self.error_code}")


def fail(number: int) -> NoReturn:
    """Raise the HILError of QERR ``number`` (the Q8's negative error code)."""
    raise HILError(-abs(number))


class Clock:
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0
    HARDWARE_CLOCK_1 = 1


class EncoderQuadratureMode:
    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


class BufferOverflowMode:
    ERROR_ON_OVERFLOW = 0
    OVERWRITE_ON_OVERFLOW = 1


#: the board's reading of ``num_samples``: (t_uint32) -1 runs until stopped, as in the C API; any other count is
#: finite. Bound once, apart from the value the DAQ passes (hil_api.TASK_RUN_UNTIL_STOPPED), so that a test can
#: give the DAQ a count the board takes as finite
RUN_UNTIL_STOPPED = q.TASK_RUN_UNTIL_STOPPED
