"""The signal blocks that close the loop, FMI-free, and their FMUs: the reference trajectories and the TDE delay buffer."""
