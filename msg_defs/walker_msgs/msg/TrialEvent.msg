# Discrete event of a walking trial.

std_msgs/Header header   # stamp: time of the event (sim time in simulation); frame_id: "ramp"
string event             # event name (-), e.g. "started", "fell", "reset", "heel_strike", "finished"
string detail            # free-form human-readable detail (-), may be empty
uint32 step_index        # step counter at the time of the event (-)
