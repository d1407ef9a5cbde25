# HM2L rig on a Quanser Q8 data acquisition board (thesis 3.3-3.5, 3.4.1): the DAQ node's configuration.
# Every key is required (walker_daq.rig.config refuses a file with a missing or unknown key, naming it).
# Units are in the key names. "ASSUMED" marks numbers the thesis does not give: check them on the rig.
board:
  type: q8                    # HIL board type: q8 (PCI) or q8_usb
  identifier: "0"             # HIL board identifier
  hardware_clock: 0           # reader task runs on Clock.HARDWARE_CLOCK_0 (0) or _1 (1)
  # ASSUMED: the thesis gives no sample rate. The board samples at 40 kHz (hardware-timed, buffered task)
  # so that the X3M's PWM line can be decoded to better than 0.1 deg (see inclinometer below); the node
  # publishes at 1 kHz like the simulator: encoders = last sample of each 40-sample block, accelerometer
  # = block mean (the mean over the 1 ms interval, the simulator's convention), inclinometer = PWM decode
  # of the window ending at the block's last sample.
  sample_rate_hz: 40000.0
  publish_rate_hz: 1000.0     # must divide sample_rate_hz
  samples_in_buffer: 80000    # task buffer (2 s): an overflow means the reader fell 2 s behind
  read_chunk_samples: 400     # samples per task_read (10 ms); a multiple of sample_rate/publish_rate
  # optional (these defaults when left out): the reader thread only reads and stamps; a publisher thread
  # drains a queue of this many seconds of samples, so DDS never holds the board (a full queue is a counted
  # data_gap); a task_read that has not returned for read_timeout_s is reported ERROR (board gone)
  publish_queue_s: 10.0
  read_timeout_s: 1.0

encoders:                     # two optical encoders, each leg pair relative to the hip (thesis 3.4)
  channels: [0, 1]            # Q8 encoder inputs of leg 1 (accelerometer/inclinometer leg) and leg 2; ASSUMED wiring
  counts_per_rev: 7200        # thesis 3.4: 7200 counts/rev (1800 lines in X4 quadrature)
  quadrature: 4               # X4 decoding (counts_per_rev is the X4 count)
  signs: [1, 1]               # +1: counts increase with the leg angle (theta, positive forward); ASSUMED
  zero_at_start: true         # thesis 3.5 step 1/3: the DAQ starts with the feet locked together (alpha = 0)

accelerometer:                # Kistler PiezoBeam triaxial, +-50 g, through three power conditioners (thesis 3.4.1)
  channels: [0, 1, 2]         # Q8 analog inputs of the x (forward, normal to leg 1), y (up leg 1), z (lateral) axes; ASSUMED
  sensitivity_v_per_g: [0.1, 0.1, 0.1]   # ASSUMED 100 mV/g per axis (conditioner gain 1); use the calibration sheet
  offset_v: [0.0, 0.0, 0.0]   # output at zero specific force, per axis; ASSUMED
  input_range_v: [-10.0, 10.0]  # Q8 analog input range (14-bit ADC); set with set_analog_input_ranges
  adc_bits: 14                # Q8 ADC resolution
  range_g: 50.0               # sensor full scale, +-g (thesis 3.4)
  noise_std_mps2: 0.05        # noise per published (1 kHz) sample, m/s^2: the Imu covariance; ASSUMED
  mount_distance_m: 0.10      # distance from the hip along leg 1 (thesis Fig. 3.1 shows, but does not give, it); ASSUMED

inclinometer:                 # US Digital X3M, PWM output to a Q8 digital input (thesis 3.4.1)
  digital_channel: 0          # Q8 digital input; ASSUMED wiring
  # ASSUMED X3M PWM settings (the thesis gives none): frame of 24.414 ms (~41 Hz), duty 5 % .. 95 % for
  # -90 .. +90 deg (0.2 deg per 0.1 % duty). The Q8 has no PWM-capture input: the node samples the line at
  # the board rate and measures high/low run lengths of the complete PWM periods inside a sliding window.
  # Resolution: one sample in W * fs = 10000 samples of the window is 1e-4 duty = 0.02 deg; the edges'
  # sub-sample phase dithers because the period is not a whole number of samples (976.56 at 40 kHz), so the
  # quantisation errors of the ~10 periods in the window average out instead of adding up (measured on the
  # emulated board against the encoded angle: max 0.06-0.07 deg, RMS 0.02-0.03 deg, standing or walking,
  # X3M clock -80..+150 ppm off). A period that is a whole number of samples (e.g. exactly 25 ms at 40 kHz)
  # removes the dithering (worst case one sample per period = 0.2 deg): diagnostics warn then.
  pwm_period_s: 0.024414
  duty_min: 0.05              # duty cycle at angle_min_deg
  duty_max: 0.95              # duty cycle at angle_max_deg
  angle_min_deg: -90.0
  angle_max_deg: 90.0
  sign: 1                     # +1: the X3M angle increases with leg 1's angle
  zero_offset_deg: 0.0        # reading at the ramp normal, until calibrated (walker/calibrate_inclinometer)
  decode_window_s: 0.25       # sliding decode window (>= 2 PWM periods)
  noise_std_deg: 0.1          # X3M noise (standing), for Inclination.angle_variance; ASSUMED

calibration:                  # thesis 3.5
  encoder_zero_duration_s: 0.5      # feet locked together: average the counts over this long
  encoder_zero_max_spread_counts: 2 # ... and refuse if either encoder moved more than this
  stand_duration_s: 20.0            # standing walker: inclinometer vs alpha/2 over this long (thesis: 20 s)
  stand_max_alpha_spread_deg: 0.5   # refuse if the walker did not stand still (alpha range)

diagnostics:
  period_s: 1.0                     # /diagnostics publication period
  stale_encoder_window_s: 2.0       # an encoder that does not change for this long ...
  stale_encoder_min_counts: 20      # ... while the other moves by this many counts is stuck
  rail_margin_v: 0.05               # an analog input within this of its range limit is at a rail ...
  rail_hold_s: 0.05                 # ... and stuck when it stays there this long
  pwm_stale_periods: 3.0            # no PWM edge for this many periods: the inclinometer line is stuck
  heel_strike_threshold_g: 2.5      # accelerometer magnitude peak = heel strike (thesis 3.4) ...
  heel_strike_refractory_s: 0.2     # ... at most one per this long
  inclinometer_usable_noise_deg: 0.5  # per-step inclinometer noise above this: WARN (thesis 5.3: X3M unusable)
  fault_hold_s: 3.0                 # a fault stays ERROR in /diagnostics at least this long

reconnect:                          # board not found / lost: re-open with exponential back-off
  initial_backoff_s: 0.25
  max_backoff_s: 4.0
  max_attempts: 8                   # consecutive failed opens before the node stops (0 = never stop)
