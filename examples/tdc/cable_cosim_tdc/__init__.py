"""Classic time-delay control (Youcef-Toumi and Ito) for cable-cosim: the law (:mod:`.tdc`) and its FMU wrapper."""
