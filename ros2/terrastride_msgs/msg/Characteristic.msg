# One terrain characteristic's estimate over one gait cycle.
# Units: sinkage and resistance N·m (mean |load| of a joint over its sections),
# slippage 1/(N·m) (the inverse of the coxa's mean |load| in support).

# Whether the cycle gave a value (enough samples in every section it needs).
# Where false, value and interval are NaN and samples says how many there were.
bool valid
float64 value
# The 95 % interval of the mean (Student t), same unit as value.
float64 ci95_low
float64 ci95_high
# Load samples behind the value.
uint64 samples
