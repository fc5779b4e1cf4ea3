# The gait `terrastride ros2 --adapt torque|cot` recommends, for the robot's own locomotion
# controller to walk. Published once per gait cycle on /terrastride/gait.
# The values always lie inside the bounds given here.

# stamp: when it was computed, on the robot's clock.
std_msgs/Header header
# The gait cycle it was computed from.
int64 cycle
# What the adaptation minimises: "torque" (the sum of the characteristics) or "cot"
# (the measured cost of transport).
string objective
# Walk these next (the adapted gait plus the small excitation dither the filter needs).
float64 leg_height_m
float64 stride_length_m
# The step frequency, Hz: not adapted; the robot's own, from its measured cycle periods.
float64 step_frequency_hz
# The bounds the gait is kept in, m.
float64 leg_height_min_m
float64 leg_height_max_m
float64 stride_length_min_m
float64 stride_length_max_m
# The adapted gait without the dither, m: what to walk once adaptation is over.
float64 nominal_leg_height_m
float64 nominal_stride_length_m
# Whether the filter's convergence test holds (the nominal gait moved less than 0.5 % of
# its range for 3 cycles), and the cycle (as in TerrainCharacteristics.cycle) whose update
# first passed it (-1 before).
bool converged
int64 converged_at_cycle
# False while the node holds the gait: it is still measuring the gait first walked, or its
# joint states stopped arriving.
bool adapting
