# SLAVE ID
uint8 SLAVE_ESC = 5
uint8 SLAVE_PWR_MANAGEMENT = 8

# CMD
uint8 CMD_MISSION = 0
uint8 CMD_KILL = 1
uint8 CMD_PWM = 17
uint8 CMD_KEEP_ALIVE = 30

uint8 slave
uint8 cmd
uint8[] data
