"""The subset of Quanser's HIL Python API (``quanser.hardware``) that the DAQ uses, and how to load it.

The real API ships with Quanser's HIL SDK / QUARC (it is not on PyPI): a pure-Python package over ``cffi``
that ``dlopen``s the SDK's shared libraries (``libhil``, ``libquanser_runtime``, ``libquanser_common``) when
it is imported. :func:`load_quanser_api` imports it lazily and turns every way that import can fail into
:class:`QuanserApiMissing` with an install hint; the rest of the project works without it.
:mod:`walker_daq.rig.emulated_hil` implements the same subset for tests and for running the node without a
board, with the C prototypes' argument types (:mod:`walker_daq.rig.hil_types`).

Checked against two public copies of the Python layer (a 2022 and a 2025 release) and Quanser's own
examples (``python/hardware/*_example.py``); ASSUMED marks this project's reading where neither says:

* ``HIL(card_type, card_identifier)`` opens a board ("q8", "q8_usb", ... and "0"); ``close()``,
  ``is_valid()``.
* channel arguments: numpy ``uint32`` arrays with their lengths, e.g. ``read_encoder(channels, n, buffer)``;
  buffers are numpy arrays: ``int32`` for encoder counts, ``float64`` for analog volts and "other" channels,
  ``int8`` for digital levels (``t_boolean``). The layer passes buffers through ``ffi.from_buffer`` (no
  dtype check: a wrong dtype is read as garbage) and scalars through the C prototypes: ``num_samples`` and
  ``samples_in_buffer`` are ``t_uint32``, so a negative count raises ``OverflowError``, not ``HILError``.
* ``set_encoder_counts(channels, n, counts)``, ``set_encoder_quadrature_mode(channels, n, modes)``
  (``EncoderQuadratureMode``), ``set_analog_input_ranges(channels, n, minimums, maximums)``,
  ``set_digital_directions(input_channels, n_in, output_channels, n_out)``.
* ``task_create_reader(samples_in_task_buffer, analog_channels, n_analog, encoder_channels, n_encoder,
  digital_channels, n_digital, other_channels, n_other)`` returns a task handle;
  ``task_start(task, Clock.HARDWARE_CLOCK_0, frequency, num_samples)``. A task that runs until stopped gets
  :data:`TASK_RUN_UNTIL_STOPPED`, never the layer's ``HIL.INFINITE``: the 2022 layer has none and the 2025
  layer's is ``0x7fffffff``, a finite 2^31 - 1 samples (14.9 h at 40 kHz).
* ``task_read(task, num_samples, analog_buffer, encoder_buffer, digital_buffer, other_buffer)`` blocks until
  ``num_samples`` samples are available *or the task stops*, fills the buffers *interleaved by sample*
  (sample 0's channels, then sample 1's, ...) and returns the number of samples read: fewer than asked,
  or 0, once a finite task has run out or the task was stopped. ``task_stop``, ``task_delete``,
  ``task_get_buffer_overflows(task)``.
* errors raise ``HILError(result)`` with the C function's negative return value as ``error_code`` and
  ``get_error_message()``; the helpers below accept either sign.
* ASSUMED: in the default buffer-overflow mode (error on overflow) a task whose buffer overflowed makes every
  later ``task_read`` fail with QERR_BUFFER_OVERFLOW until it is stopped; the DAQ then stops, deletes and
  re-creates the task (the board stays open, so the encoder counters keep counting).
* ASSUMED: a board that disappears mid-trial (a Q8-USB unplugged) makes calls fail with some HILError other
  than an overflow, or ``task_read`` return short with ``is_valid()`` false; the DAQ treats both as "board
  lost".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import WalkerDaqError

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
QERR_HIL_SET_ANALOG_INPUT_RANGES_NOT_SUPPORTED = 460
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
    QERR_HIL_SET_ANALOG_INPUT_RANGES_NOT_SUPPORTED: "The hil_set_analog_input_ranges function is not supported by "
    "this board.",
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

#: "not supported" errors of the calls the DAQ makes (QERR numbers): the board or its driver lacks the
#: feature, so retrying cannot help -- the start is refused at once, naming the configuration key.
NOT_SUPPORTED = frozenset(
    {
        6,  # QERR_NOT_SUPPORTED
        94,  # QERR_FUNCTION_NOT_SUPPORTED
        119,  # QERR_ANALOG_INPUT_CHANNELS_NOT_SUPPORTED
        122,  # QERR_ENCODER_INPUT_CHANNELS_NOT_SUPPORTED
        125,  # QERR_DIGITAL_INPUT_CHANNELS_NOT_SUPPORTED
        QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED,
        QERR_CLOCK_NOT_SUPPORTED,
        434,  # QERR_ENCODER_QUADRATURE_MODE_NOT_SUPPORTED
        QERR_HIL_SET_ANALOG_INPUT_RANGES_NOT_SUPPORTED,
        464,  # QERR_HIL_SET_DIGITAL_DIRECTIONS_NOT_SUPPORTED
        465,  # QERR_HIL_SET_ENCODER_COUNTS_NOT_SUPPORTED
        467,  # QERR_HIL_SET_ENCODER_QUADRATURE_MODE_NOT_SUPPORTED
        482,  # QERR_HIL_TASK_CREATE_READER_NOT_SUPPORTED
        487,  # QERR_HIL_TASK_READ_NOT_SUPPORTED
    }
)

#: ``num_samples`` of a reader task that runs until ``task_stop``: (t_uint32) -1, the C API's INFINITE. It is
#: valid for the ``t_uint32`` of every layer version (a negative value raises OverflowError in the layer).
#: Should a driver take it as a count instead, the task ends after 2^32 - 1 samples (29.8 h at 40 kHz): the
#: DAQ then reads short, restarts the task and reports the gap (never a crash).
TASK_RUN_UNTIL_STOPPED = 0xFFFF_FFFF

#: the shared libraries the Python layer loads (``ffi.dlopen``) at import, as Linux names them
SHARED_LIBRARIES = ("libhil.so", "libquanser_runtime.so", "libquanser_common.so")

INSTALL_HINT = (
    "source 'hardware' needs Quanser's HIL Python API (`quanser.hardware`), which is not on PyPI: "
    "install the Quanser HIL SDK or QUARC with its Python API (e.g. `python -m pip install "
    "<QUARC or SDK>/python/quanser_api-*.whl` into this environment), the `cffi` package it is built "
    "on (`python -m pip install cffi`), and make its shared libraries ("
    + ", ".join(SHARED_LIBRARIES)
    + ") loadable (the SDK's lib folder on LD_LIBRARY_PATH or in ldconfig); or run with "
    "`-p source:=emulated` to use the emulated board"
)

#: what the DAQ calls on a board handle; a layer without one of them is refused at load
BOARD_METHODS = (
    "close",
    "is_valid",
    "set_encoder_counts",
    "set_encoder_quadrature_mode",
    "set_analog_input_ranges",
    "set_digital_directions",
    "task_create_reader",
    "task_start",
    "task_read",
    "task_stop",
    "task_delete",
    "task_get_buffer_overflows",
)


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
        message = exc.get_error_message()  # type: ignore[attr-defined]  # a HILError's, else the fallback below
    except Exception:  # noqa: BLE001 - any failure: fall back to str()
        message = str(exc)
    if isinstance(message, bytes):
        message = message.decode("utf-8", "replace")
    number = error_number(exc)
    return f"{message} (HIL error {number})" if number else str(message)


def is_overflow(exc: BaseException) -> bool:
    return error_number(exc) == QERR_BUFFER_OVERFLOW


class QuanserApiMissing(WalkerDaqError, RuntimeError):
    """``quanser.hardware`` could not be imported or lacks what the DAQ calls."""


class HilCallFailed(WalkerDaqError, RuntimeError):
    """A HIL call raised something that is not a ``HILError`` (the layer's own argument check, a library that
    went away, an API that differs from the one documented above): ``call`` names the call."""

    def __init__(self, call: str, exc: BaseException):
        super().__init__(f"{call}: {type(exc).__name__}: {exc}")
        self.call = call
        self.cause = exc


@dataclass(frozen=True)
class HilApi:
    """The names the DAQ takes from a HIL module: the real ``quanser.hardware`` or the emulated board."""

    HIL: Any  # callable(card_type, card_identifier) -> board
    HILError: type[Exception]  # exception class
    Clock: Any  # .HARDWARE_CLOCK_0, .HARDWARE_CLOCK_1
    EncoderQuadratureMode: Any  # .X1, .X2, .X4
    name: str = "quanser.hardware"
    not_supported: frozenset[int] = NOT_SUPPORTED  # QERR numbers that refuse the start at once

    def clock(self, number: int) -> Any:
        return self.Clock.HARDWARE_CLOCK_1 if number == 1 else self.Clock.HARDWARE_CLOCK_0

    def quadrature(self, factor: int) -> Any:
        return {1: self.EncoderQuadratureMode.X1, 2: self.EncoderQuadratureMode.X2, 4: self.EncoderQuadratureMode.X4}[
            factor
        ]


def _not_supported_of_layer() -> frozenset[int]:
    """The layer's own "not supported" error numbers (``quanser.common.ErrorCode`` names ending in
    NOT_SUPPORTED), where it has that table."""
    try:
        from quanser.common import ErrorCode
    except Exception:  # noqa: BLE001 - optional: the built-in set stands
        return frozenset()
    numbers = set()
    for name in dir(ErrorCode):
        value = getattr(ErrorCode, name, None)
        if name.endswith("NOT_SUPPORTED") and isinstance(value, int):
            numbers.add(abs(value))
    return frozenset(numbers)


def load_quanser_api() -> HilApi:
    """Import Quanser's ``quanser.hardware`` lazily; :class:`QuanserApiMissing` (with what to install) when the
    package, ``cffi`` or a shared library is missing, or the layer lacks a name the DAQ calls."""
    try:
        from quanser.hardware import HIL, Clock, EncoderQuadratureMode, HILError
    except ImportError as exc:
        raise QuanserApiMissing(f"{INSTALL_HINT} (import failed: {exc})") from exc
    except OSError as exc:  # ffi.dlopen: a shared library not found or not loadable
        raise QuanserApiMissing(f"{INSTALL_HINT} (a shared library could not be loaded: {exc})") from exc
    except Exception as exc:  # noqa: BLE001 - a broken install (cffi errors, ...) is refused the same way
        raise QuanserApiMissing(f"{INSTALL_HINT} (import failed: {type(exc).__name__}: {exc})") from exc
    missing = [f"HIL.{m}" for m in BOARD_METHODS if not callable(getattr(HIL, m, None))]
    missing += [f"Clock.{c}" for c in ("HARDWARE_CLOCK_0", "HARDWARE_CLOCK_1") if not hasattr(Clock, c)]
    missing += [f"EncoderQuadratureMode.{m}" for m in ("X1", "X2", "X4") if not hasattr(EncoderQuadratureMode, m)]
    if missing:
        raise QuanserApiMissing(f"the installed quanser.hardware lacks {', '.join(missing)}: {INSTALL_HINT}")
    return HilApi(
        HIL=HIL,
        HILError=HILError,
        Clock=Clock,
        EncoderQuadratureMode=EncoderQuadratureMode,
        name="quanser.hardware",
        not_supported=NOT_SUPPORTED | _not_supported_of_layer(),
    )
