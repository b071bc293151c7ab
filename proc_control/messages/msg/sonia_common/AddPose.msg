# One waypoint for proc_control / proc_planner.
# orientation: ZYX Euler angles in degrees (roll, pitch, yaw).
# frame: 0 absolute, 1 relative position and angle, 2 relative position + absolute angle,
#        3 absolute position + relative angle, 4 absolute z, the rest relative.
# speed: 0 normal, 1 fast, 2 slow.  fine: corner radius (m).  rotation: true = shortest rotation.
geometry_msgs/Point position
geometry_msgs/Vector3 orientation
uint8 frame
uint8 speed
float64 fine
bool rotation
