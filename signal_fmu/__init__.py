"""Signal blocks that close the loop, FMI-free, and their FMUs.

The reference trajectories qd, dqd, ddqd of the two simulations and the
time-delay-estimation buffer of eq. (15) of the paper "Adaptive
PID-fractional-order nonsingular terminal sliding mode control for
cable-driven manipulators using time-delay estimation".
"""
