"""The subset of Quanser's HIL Python API (``quanser.hardware``) that the DAQ uses, and how to load it.

The real API ships with Quanser's HIL SDK / QUARC (it is not on PyPI), so it is imported lazily by
:func:`load_quanser_api`; the rest of the project works without it. :mod:`walker_daq.rig.emulated_hil`
implements the same subset for tests and for running the node without a board.

What the DAQ relies on (as documented by Quanser for ``quanser.hardware``; the parts marked ASSUMED are
this project's reading, not verified against a board):

* ``HIL(card_type, card_identifier)`` opens a board ("q8", "q8_usb", ... and "0"); ``close()``,
  ``is_valid()``.
* channel arguments: numpy ``uint32`` arrays with their lengths, e.g. ``read_encoder(channels, n, buffer)``;
  buffers are numpy arrays: ``int32`` for encoder counts, ``float64`` for analog volts and "other" channels,
  ``int8`` for digital levels (``t_boolean``).
* ``set_encoder_counts(channels, n, counts)``, ``set_encoder_quadrature_mode(channels, n, modes)``
  (``EncoderQuadratureMode``), ``set_analog_input_ranges(channels, n, minimums, maximums)``,
  ``set_digital_directions(input_channels, n_in, output_channels, n_out)``.
* ``task_create_reader(samples_in_task_buffer, analog_channels, n_analog, encoder_channels, n_encoder,
  digital_channels, n_digital, other_channels, n_other)`` returns a task handle;
  ``task_start(task, Clock.HARDWARE_CLOCK_0, frequency, num_samples)`` (``HIL.INFINITE`` = run until stopped);
  ``task_read(task, num_samples, analog_buffer, encoder_buffer, digital_buffer, other_buffer)`` blocks until
  ``num_samples`` samples are available and fills the buffers *interleaved by sample* (sample 0's channels,
  then sample 1's, ...), returning the number of samples read; ``task_stop``, ``task_delete``,
  ``task_get_buffer_overflows(task)``.
* errors raise ``HILError`` with ``error_code`` and ``get_error_message()``. ASSUMED: ``error_code`` is the
  negative QUARC error number (the C API's return value), e.g. -QERR_BUFFER_OVERFLOW = -111. The helpers
  below accept either sign.
* ASSUMED: in the default buffer-overflow mode (error on overflow) a task whose buffer overflowed makes every
  later ``task_read`` fail with QERR_BUFFER_OVERFLOW until it is stopped; the DAQ then stops, deletes and
  re-creates the task (the board stays open, so the encoder counters keep counting).
* ASSUMED: a board that disappears mid-trial (a Q8-USB unplugged) makes calls fail with some HILError other
  than an overflow; the DAQ treats every non-overflow error of a running task as "board lost".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# QUARC error numbers (quanser.common / QERR_* of the HIL C API) that the DAQ and the emulated board use.
QERR_CLOCK_FREQUENCY_NOT_POSITIVE = 149
QERR_CLOCK_FREQUENCY_TOO_HIGH = 150
QERR_BOARD_NOT_FOUND = 108
QERR_BOARD_IN_USE = 109
QERR_BUFFER_OVERFLOW = 111
QERR_INVALID_BOARD_HANDLE = 113
QERR_INVALID_TASK_HANDLE = 105
QERR_INVALID_ANALOG_INPUT_CHANNEL = 121
QERR_INVALID_ENCODER_INPUT_CHANNEL = 124
QERR_INVALID_DIGITAL_INPUT_CHANNEL = 127
QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED = 128
QERR_INVALID_DIGITAL_OUTPUT_CHANNEL = 139
QERR_CONFLICTING_DIGITAL_DIRECTIONS = 143
QERR_CLOCK_NOT_SUPPORTED = 144
QERR_HARDWARE_CLOCK_IN_USE = 145
QERR_TOO_MANY_SAMPLES_FOR_BUFFER = 159
QERR_MISSING_ANALOG_INPUT_BUFFER = 160
QERR_MISSING_ENCODER_INPUT_BUFFER = 161
QERR_MISSING_DIGITAL_INPUT_BUFFER = 162
QERR_UNRECOGNIZED_BOARD_TYPE = 179
QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER = 320
QERR_INVALID_NUMBER_OF_SAMPLES = 321
QERR_INVALID_ANALOG_INPUT_RANGE = 397
QERR_INVALID_ENCODER_QUADRATURE_MODE = 436
QERR_NO_SUCH_DEVICE = 670

ERROR_MESSAGES = {
    QERR_CLOCK_FREQUENCY_NOT_POSITIVE: "The clock frequency must be positive.",
    QERR_CLOCK_FREQUENCY_TOO_HIGH: "The clock frequency is too high for the specified clock.",
    QERR_BOARD_NOT_FOUND: "The specified board could not be found.",
    QERR_BOARD_IN_USE: "The board is in use by another process.",
    QERR_BUFFER_OVERFLOW: "For a read operation, the buffer has overflowed: the sampling frequency is too fast "
                          "for the rate at which data is being read from the buffer.",
    QERR_INVALID_BOARD_HANDLE: "An invalid board handle was used.",
    QERR_INVALID_TASK_HANDLE: "An invalid task handle was used.",
    QERR_INVALID_ANALOG_INPUT_CHANNEL: "One of the analog input channels is invalid.",
    QERR_INVALID_ENCODER_INPUT_CHANNEL: "One of the encoder input channels is invalid.",
    QERR_INVALID_DIGITAL_INPUT_CHANNEL: "One of the digital input channels is invalid.",
    QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED: "Other input channels are not supported by this board.",
    QERR_INVALID_DIGITAL_OUTPUT_CHANNEL: "One of the digital output channels is invalid.",
    QERR_CONFLICTING_DIGITAL_DIRECTIONS: "A digital channel was configured as both input and output.",
    QERR_CLOCK_NOT_SUPPORTED: "The specified clock is not supported by this board.",
    QERR_HARDWARE_CLOCK_IN_USE: "The hardware clock is already in use by another task.",
    QERR_TOO_MANY_SAMPLES_FOR_BUFFER: "More samples were requested than the task buffer holds.",
    QERR_MISSING_ANALOG_INPUT_BUFFER: "An analog input buffer is required.",
    QERR_MISSING_ENCODER_INPUT_BUFFER: "An encoder input buffer is required.",
    QERR_MISSING_DIGITAL_INPUT_BUFFER: "A digital input buffer is required.",
    QERR_UNRECOGNIZED_BOARD_TYPE: "The board type is not recognized.",
    QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER: "The number of samples in the task buffer is invalid.",
    QERR_INVALID_NUMBER_OF_SAMPLES: "The number of samples is invalid.",
    QERR_INVALID_ANALOG_INPUT_RANGE: "The analog input range is not supported.",
    QERR_INVALID_ENCODER_QUADRATURE_MODE: "The encoder quadrature mode is invalid.",
    QERR_NO_SUCH_DEVICE: "No such device: the board was removed or disconnected.",
}

#: error numbers that mean "this channel does not exist on the board" -> the config key to blame
CHANNEL_ERRORS = {
    QERR_INVALID_ANALOG_INPUT_CHANNEL: "accelerometer.channels",
    QERR_INVALID_ENCODER_INPUT_CHANNEL: "encoders.channels",
    QERR_INVALID_DIGITAL_INPUT_CHANNEL: "inclinometer.digital_channel",
    QERR_INVALID_ANALOG_INPUT_RANGE: "accelerometer.input_range_v",
    QERR_CLOCK_FREQUENCY_TOO_HIGH: "board.sample_rate_hz",
    QERR_CLOCK_NOT_SUPPORTED: "board.hardware_clock",
    QERR_UNRECOGNIZED_BOARD_TYPE: "board.type",
}

INSTALL_HINT = ("source 'hardware' needs Quanser's HIL Python API (`quanser.hardware`), which is not on PyPI: "
                "install the Quanser HIL SDK or QUARC and its Python API (see Quanser's documentation, "
                "e.g. `python -m pip install <QUARC>/python/quanser_api-*.whl`), or run with "
                "`-p source:=emulated` to use the emulated board")


def error_number(exc: BaseException) -> int:
    """The positive QERR_* number of a HILError (either sign of ``error_code`` accepted); 0 if none."""
    code = getattr(exc, "error_code", 0)
    try:
        return abs(int(code))
    except (TypeError, ValueError):
        return 0


def error_text(exc: BaseException) -> str:
    """``get_error_message()`` of a HILError with its number, for logs."""
    try:
        message = exc.get_error_message()  # type: ignore[attr-defined]
    except Exception:                      # noqa: BLE001 - any failure: fall back to str()
        message = str(exc)
    if isinstance(message, bytes):
        message = message.decode("utf-8", "replace")
    number = error_number(exc)
    return f"{message} (HIL error {number})" if number else str(message)


def is_overflow(exc: BaseException) -> bool:
    return error_number(exc) == QERR_BUFFER_OVERFLOW


class QuanserApiMissing(RuntimeError):
    """``quanser.hardware`` could not be imported."""


@dataclass(frozen=True)
class HilApi:
    """The names the DAQ takes from a HIL module: the real ``quanser.hardware`` or the emulated board."""

    HIL: Any                      # callable(card_type, card_identifier) -> board
    HILError: type                # exception class
    Clock: Any                    # .HARDWARE_CLOCK_0, .HARDWARE_CLOCK_1
    EncoderQuadratureMode: Any    # .X1, .X2, .X4
    INFINITE: int                 # num_samples of a task that runs until stopped
    name: str = "quanser.hardware"

    def clock(self, number: int) -> Any:
        return self.Clock.HARDWARE_CLOCK_1 if number == 1 else self.Clock.HARDWARE_CLOCK_0

    def quadrature(self, factor: int) -> Any:
        return {1: self.EncoderQuadratureMode.X1, 2: self.EncoderQuadratureMode.X2,
                4: self.EncoderQuadratureMode.X4}[factor]


def load_quanser_api() -> HilApi:
    """Import Quanser's ``quanser.hardware`` lazily; :class:`QuanserApiMissing` (with what to install) if absent."""
    try:
        from quanser.hardware import HIL, Clock, EncoderQuadratureMode, HILError  # type: ignore[import-not-found]
    except ImportError as exc:
        raise QuanserApiMissing(f"{INSTALL_HINT} (import failed: {exc})") from exc
    infinite = getattr(HIL, "INFINITE", -1)
    return HilApi(HIL=HIL, HILError=HILError, Clock=Clock, EncoderQuadratureMode=EncoderQuadratureMode,
                  INFINITE=infinite, name="quanser.hardware")
