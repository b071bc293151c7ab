# interpolation_method: 0 pchip, 1 cubic spline, 2 fifth order
uint8 interpolation_method
AddPose[] pose
