std_msgs/Header header

float64 xVelBtm
float64 yVelBtm
float64 zVelBtm
float64 eVelBtm
float64 velocity1
float64 velocity2
float64 velocity3
float64 velocity4
