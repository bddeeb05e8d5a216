# Drive command of a car-like (Ackermann-steered) vehicle: the wire format of ackermann_msgs,
# which F1TENTH motor/servo stacks subscribe to. A zero velocity/acceleration/jerk field means
# "as fast as the vehicle can" for that quantity.
float32 steering_angle             # rad, positive to the left
float32 steering_angle_velocity    # rad/s
float32 speed                      # m/s, negative drives backwards
float32 acceleration               # m/s^2
float32 jerk                       # m/s^3
