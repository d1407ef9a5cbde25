# ROS 2 parameters of the DAQ node walker_daq on the HM2L rig's Quanser Q8 board.
#   ros2 run walker_daq daq --ros-args --params-file $(ros2 pkg prefix walker_daq)/share/walker_daq/config/daq_hm2l_q8.yaml
#   walker-daq --ros-args --params-file .venv/share/walker_daq/config/daq_hm2l_q8.yaml
# Without the board (no Quanser HIL SDK): add -p source:=emulated (the emulated Q8 driven by the walker model).
# The rig itself (channels, sensitivities, PWM decoding) is described by `config`: empty = the bundled
# walker_daq/config/hm2l_q8.yaml.
/**/walker_daq:   # any namespace (-r __ns:=/rig1 too)
  ros__parameters:
    source: hardware                 # hardware (Quanser HIL API) | emulated | bag
    config: ""                       # rig configuration YAML ("" = bundled hm2l_q8.yaml)
    calibration_file: walker_daq_calibration.yaml   # written by the calibration services, read at start
    load_calibration: true
    fault_policy: recover            # board lost mid-trial: recover (re-open with back-off) | stop
    duration: 0.0                    # s of acquisition (0: until stopped)
