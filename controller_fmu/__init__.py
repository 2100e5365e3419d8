"""Control laws of the paper, FMI-free: the proposed PID-FONTSM and its comparisons."""
