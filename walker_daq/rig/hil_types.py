"""The HIL C API's argument types at the Python boundary, for the emulated board.

Quanser's Python layer hands every scalar argument to the C function through cffi, so cffi's conversion
rules decide what a call accepts: an unsigned ``t_uint32`` refuses a negative number (``OverflowError``) and
a float (``TypeError``), a ``t_double`` takes an int. :func:`to_c` applies the same rules to the scalar
arguments of the emulated :class:`~walker_daq.rig.emulated_hil.EmulatedHIL`, so that whatever the real layer
rejects is rejected by the emulation too, with the same exception. Buffers and channel arrays are not
converted here: the layer passes them by pointer (``ffi.from_buffer``) and the emulation checks them more
strictly (numpy dtype and size).

The types are those of the HIL C API's prototypes (``hil_task_start(t_task, t_clock, t_double, t_uint32)``
and so on): ``t_uint32`` = ``unsigned int``, ``t_int32`` = ``int``, ``t_double`` = ``double``, the clock an
enum (int-sized, signed: the system clocks are negative).
"""

from __future__ import annotations

from typing import Any

import cffi

_ffi = cffi.FFI()
_ffi.cdef("""
    typedef unsigned int t_uint32;
    typedef int t_int32;
    typedef int t_clock;
    typedef double t_double;
""")

#: the scalar parameters of each HIL call the DAQ makes, in order, with their C types (the channel counts
#: are t_uint32; handles and array pointers are left out)
PROTOTYPES: dict[str, tuple[tuple[str, str], ...]] = {
    "set_encoder_counts": (("num_channels", "t_uint32"),),
    "set_encoder_quadrature_mode": (("num_channels", "t_uint32"),),
    "set_analog_input_ranges": (("num_channels", "t_uint32"),),
    "set_digital_directions": (("num_input_channels", "t_uint32"), ("num_output_channels", "t_uint32")),
    "read_encoder": (("num_channels", "t_uint32"),),
    "read_analog": (("num_channels", "t_uint32"),),
    "read_digital": (("num_channels", "t_uint32"),),
    "task_create_reader": (
        ("samples_in_task_buffer", "t_uint32"),
        ("num_analog_channels", "t_uint32"),
        ("num_encoder_channels", "t_uint32"),
        ("num_digital_channels", "t_uint32"),
        ("num_other_channels", "t_uint32"),
    ),
    "task_start": (("clock", "t_clock"), ("frequency", "t_double"), ("num_samples", "t_uint32")),
    "task_read": (("num_samples", "t_uint32"),),
}


def to_c(call: str, *values: Any) -> tuple[Any, ...]:
    """``values`` (the scalar arguments of ``call``, in :data:`PROTOTYPES` order) converted as cffi converts
    them for the C function: ints for the integer types, a float for ``t_double``. Raises what cffi raises:
    ``OverflowError`` for a negative or too large unsigned value, ``TypeError`` for a non-integer."""
    params = PROTOTYPES[call]
    if len(values) != len(params):
        raise TypeError(f"{call}: {len(params)} scalar arguments expected, got {len(values)}")
    return tuple(_ffi.new(f"{ctype} *", value)[0] for (_, ctype), value in zip(params, values))
