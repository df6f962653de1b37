# Rear hub motors and pedals of the Biro, decoded from CAN at 50 Hz.
std_msgs/Header header              # stamp = bus time of the frame
float64 wheel_speed_left_radps      # rear hub motors, positive = forward
float64 wheel_speed_right_radps
float64 vehicle_speed_mps           # mean wheel speed x wheel radius, >= 0 forward
float64 motor_current_left_a        # DC into the inverter; positive driving, negative recuperating
float64 motor_current_right_a
float64 motor_torque_left_nm        # at the wheel; positive propelling, negative braking
float64 motor_torque_right_nm
float64 inverter_temp_left_k
float64 inverter_temp_right_k
float64 accel_pedal                 # 0..1
float64 brake_pedal                 # 0..1
