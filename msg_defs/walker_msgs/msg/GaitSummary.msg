# Rolling statistics over the most recent steps of a trial. Units are SI.

std_msgs/Header header      # stamp: publication time; frame_id: "ramp"
uint32 steps_counted        # total number of steps counted since the trial started (-)
uint32 window_steps         # number of steps used for the statistics below (-)
float64 step_period_mean    # mean step period over the window (s)
float64 step_period_std     # standard deviation of the step period over the window (s)
float64 step_length_mean    # mean step length over the window (m)
float64 step_length_std     # standard deviation of the step length over the window (m)
float64 hip_velocity_mean   # mean hip velocity along the ramp over the window (m/s)
float64 hip_velocity_std    # standard deviation of the hip velocity over the window (m/s)
float64 cadence             # step rate over the window (steps per minute)
