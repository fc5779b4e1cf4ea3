# The terrain as one closed gait cycle felt it, from the robot's own joint loads.
# Published once per gait cycle by `terrastride ros2` on /terrastride/characteristics.

# stamp: the cycle's end on the robot's clock (the clock of the JointState stamps).
std_msgs/Header header
# The reference cycle's index, counted from the first cycle the node found.
int64 cycle
# Whether the reference cycle was detected. Where false, the values come from legs whose
# sections fell in a neighbouring accepted cycle, and the three times below are NaN.
bool reference_detected
# The cycle's start on the robot's clock, s.
float64 cycle_start_s
# The cycle's period, s.
float64 period_s
# Distance walked over the cycle from the odometry, m; NaN without odometry.
float64 distance_m
# The robot's characteristics (leg = "robot").
LegCharacteristics robot
# Per leg, in the robot map's order.
LegCharacteristics[] legs
