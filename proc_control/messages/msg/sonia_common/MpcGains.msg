float64[] OV
float64[] MV
float64[] MVR
float64 max_thrust
float64 min_thrust
