# One completed step of the passive dynamic walker, published at each heel strike.
# Units are SI throughout; angles are measured from the ramp normal.

std_msgs/Header header                   # stamp: the heel-strike time below (sim time in simulation); frame_id: "ramp"
builtin_interfaces/Time heel_strike_time # time of the heel strike that ended this step (s, ns)
uint32 step_index                        # running step counter since the trial started (-, first step = 1; the first
                                         # heel strike only starts the count: a step needs a previous strike)
uint8 stance_leg                         # leg that becomes the stance leg at this heel strike (-, 1 or 2)
float64 step_period                      # time since the previous heel strike (s)
float64 step_length                      # distance between the two feet along the ramp at heel strike (m)
float64 hip_velocity                     # mean hip velocity along the ramp over the step (m/s)
float64 lead_angle                       # leading (new stance) leg angle at heel strike (rad)
float64 trail_angle                      # trailing (new swing) leg angle at heel strike (rad)
