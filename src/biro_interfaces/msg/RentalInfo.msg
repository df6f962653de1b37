# Carsharing rental state, 1 Hz (CAN_Comfort ID 0x44, 5 bytes).
std_msgs/Header header
uint32 rental_id
uint8 occupants
float64 crew_mass_kg
