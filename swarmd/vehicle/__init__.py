"""Vehicle drivers behind one interface: `sim` (in-process kinematics) and `mavlink` (ArduRover)."""
