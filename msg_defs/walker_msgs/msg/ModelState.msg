# Simulator ground truth of the compass-gait walker.
# Ramp frame: x points down the ramp, y along the ramp normal (away from the surface).
# Leg angles are measured from the ramp normal. Index 0 of the arrays is leg 1, index 1 is leg 2.

# Optional integer form of the support phase: SUPPORT_DOUBLE if double_support else SUPPORT_SINGLE.
uint8 SUPPORT_SINGLE=0         # one foot in contact with the ramp
uint8 SUPPORT_DOUBLE=1         # both feet in contact with the ramp

std_msgs/Header header         # stamp: simulation time of this state; frame_id: "ramp"
string model                   # contact model: "hunt_crossley" or "impact"
float64 x_hip                  # hip position along the ramp (m)
float64 y_hip                  # hip position along the ramp normal (m)
float64 theta1                 # leg 1 angle from the ramp normal (rad)
float64 theta2                 # leg 2 angle from the ramp normal (rad)
float64 x_hip_dot              # hip velocity along the ramp (m/s)
float64 y_hip_dot              # hip velocity along the ramp normal (m/s)
float64 theta1_dot             # leg 1 angular velocity (rad/s)
float64 theta2_dot             # leg 2 angular velocity (rad/s)
float64 z1                     # LuGre bristle deflection at foot 1 (m)
float64 z2                     # LuGre bristle deflection at foot 2 (m)
float64[2] normal_force        # ramp normal contact force on feet 1 and 2 (N)
float64[2] friction_force      # ramp tangential (friction) force on feet 1 and 2 (N)
uint8 stance_leg               # current stance leg (-, 1 or 2; 0 = no foot in contact)
bool double_support            # true while both feet are in contact with the ramp (-)
