# How far one joint may be from its set point (control_msgs 5.x, Jazzy; same fields).
# 0: unspecified, the server's default applies. -1: no limit for this quantity.
string name
float64 position      # rad or m
float64 velocity      # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
