bool is_mpc_alive
bool target_reached
bool is_trajectory_done
bool[] thrusters_status
int8 mpc_status
uint8 mpc_mode
MpcGains currentGains
