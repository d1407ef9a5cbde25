"""The rig: the HM2L walker's sensors on a Quanser Q8, ROS-free.

* the real board: :mod:`.hil_api` (the subset of Quanser's HIL API the DAQ uses, loaded only for
  ``source:=hardware``);
* the emulated board, split by concern: :mod:`.q8` (the board's limits and HIL names), :mod:`.clocks`
  (real and virtual time), :mod:`.scenario` (what the walker does and what faults happen when),
  :mod:`.emulated_rig` (the rig physics: walker, sensors as wired, board state), :mod:`.emulated_hil`
  (the HIL handle over it);
* the acquisition: :mod:`.config` (the rig's YAML), :mod:`.acquisition` (the engine: open, configure,
  read, fault policy), :mod:`.converter` / :mod:`.conversions` / :mod:`.pwm` (raw board values to SI),
  :mod:`.calibration`, :mod:`.health` and :mod:`.monitors` (what /diagnostics reports).

The package namespace stays empty on purpose: importing one module (say, the configuration) does not load
the walker model behind the emulator.
"""
