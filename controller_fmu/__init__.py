"""Control laws of the paper, FMI-free, and their FMUs.

The paper: "Adaptive PID-fractional-order nonsingular terminal sliding mode
control for cable-driven manipulators using time-delay estimation". Equation
and table numbers in this package refer to it.

- :mod:`.pid_fontsm`: the proposed TDE-based adaptive PID-FONTSM control, eqs. (6)-(16);
- :mod:`.pid_nftsm`: Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22);
- :mod:`.tde_smc`: TDE-based sliding-mode control, eq. (33);
- :mod:`.pid`: the PID 1 and PID 2 controllers of Table 1;
- :mod:`.fractional`, :mod:`.adaptive`: the Grunwald-Letnikov operator and the adaptive law (12);
- :mod:`.kernels`: the laws' per-sample arithmetic, the fast form (compiled with numba where it fits);
- :mod:`.base`: the evaluate/commit contract the FMU wrappers (``*_fmu.py``) rely on.
"""
