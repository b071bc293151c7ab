std_msgs/Header header
float64 heading
float64 elevation
uint16 frequency
uint16 snr
