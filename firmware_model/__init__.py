"""The flight controller: mixer, motor output mapping, SMC and PID controllers."""
