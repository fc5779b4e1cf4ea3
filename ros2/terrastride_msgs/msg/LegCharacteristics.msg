# A leg's three terrain characteristics over one gait cycle, or the robot's (leg = "robot":
# per characteristic, the mean over the legs that have a value).

# The leg's name in the robot map, or "robot".
string leg
# Coxa load in the support section, inverted: high when the foot slips. 1/(N·m).
Characteristic slippage
# Femur load in the lower and support sections. N·m.
Characteristic sinkage
# Coxa load in the swing (lift and lower sections). N·m.
Characteristic resistance
