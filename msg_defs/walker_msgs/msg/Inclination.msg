# Inclinometer reading (US Digital X3M on leg 1 of the walker), zeroed to the ramp normal:
# a still leg 1 reads its angle from the ramp normal. Heel-strike vibration corrupts it.

std_msgs/Header header    # stamp: sample time (sim time in simulation); frame_id: "inclinometer"
float64 angle             # measured inclination of leg 1 from the ramp normal (rad)
float64 angle_variance    # variance of the measurement noise of angle (rad^2)
